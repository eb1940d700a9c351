"""Throughput of the training env: `python -m hybrid_cola.learning.bench_env --num-envs 2 --steps 500`.

Steps `CollabVecEnv` with small random actions (normal, std `--action-std`, default 0.1 = the
initial action std of `hybrid-cola train teacher`) and prints policy steps per second over all envs
(worker start-up excluded; episode resets included). Each of `--repeats` rounds also steps one
`CollabEnv` in this process for the same number of steps, interleaved with the vector runs, so that
the parallel efficiency (vector rate / (N x single-env rate)) is read off one run on a shared,
noisy machine (rates here vary by 1.5x from minute to minute); the summary gives the median and
the range over the rounds. A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def measure_single(steps: int, seed: int = 0, action_std: float = 0.1) -> dict[str, float]:
    """Step one `CollabEnv` in this process (single-threaded BLAS); policy steps/s and episodes ended."""
    from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig
    from hybrid_cola.learning.residual import ACTION_DIM
    from hybrid_cola.procenv import single_threaded_env

    with single_threaded_env():
        env = CollabEnv(CollabEnvConfig(seed=seed))
        env.reset(0)
        rng = np.random.default_rng(seed)
        episodes = 0
        t0 = time.perf_counter()
        for _ in range(steps):
            episodes += env.step(action_std * rng.standard_normal(ACTION_DIM)).episode is not None
        wall_s = time.perf_counter() - t0
    return {"vector_steps": steps, "wall_s": wall_s, "policy_steps_per_s": steps / wall_s, "episodes_ended": episodes}


def measure(num_envs: int, steps: int, seed: int = 0, action_std: float = 0.1) -> dict[str, float]:
    """Run `steps` vector steps on `num_envs` envs; returns start-up s, wall s and policy steps/s."""
    import torch

    from hybrid_cola.learning.env import CollabEnvConfig
    from hybrid_cola.learning.vec_env import CollabVecEnv

    t0 = time.perf_counter()
    env = CollabVecEnv(CollabEnvConfig(seed=seed), num_envs=num_envs)
    startup_s = time.perf_counter() - t0
    gen = torch.Generator().manual_seed(seed)
    episodes = 0
    try:
        t1 = time.perf_counter()
        for _ in range(steps):
            actions = action_std * torch.randn(num_envs, env.num_actions, generator=gen)
            _, _, dones, _ = env.step(actions)
            episodes += int(dones.sum())
        wall_s = time.perf_counter() - t1
    finally:
        env.close()
    return {"num_envs": num_envs, "vector_steps": steps, "startup_s": startup_s, "wall_s": wall_s,
            "policy_steps_per_s": num_envs * steps / wall_s, "episodes_ended": episodes}


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; prints the measurements."""
    parser = argparse.ArgumentParser(prog="python -m hybrid_cola.learning.bench_env", description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=500, help="vector steps (each steps every env once)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--action-std", type=float, default=0.1, help="std of the random actions")
    parser.add_argument("--no-single", action="store_true", help="skip the single-env reference run")
    parser.add_argument("--repeats", type=int, default=3, help="rounds (vector run + single-env run each)")
    args = parser.parse_args(argv)
    if not (np.isfinite(args.action_std) and args.action_std >= 0):
        parser.error(f"--action-std must be finite and >= 0, got {args.action_std}")
    if args.num_envs < 1 or args.steps < 1 or args.repeats < 1:
        parser.error("--num-envs, --steps and --repeats must be >= 1")
    vector, single = [], []
    for k in range(args.repeats):
        r = measure(args.num_envs, args.steps, args.seed, args.action_std)
        vector.append(r["policy_steps_per_s"])
        line = (f"round {k + 1}: {r['num_envs']} envs x {r['vector_steps']} steps in {r['wall_s']:.2f} s "
                f"(start-up {r['startup_s']:.2f} s, {r['episodes_ended']} episodes ended): "
                f"{r['policy_steps_per_s']:.0f} policy steps/s")
        if not args.no_single:
            s = measure_single(args.steps, args.seed, args.action_std)
            single.append(s["policy_steps_per_s"])
            line += (f"; 1 env in-process: {s['policy_steps_per_s']:.0f} policy steps/s, parallel efficiency "
                     f"{r['policy_steps_per_s'] / (r['num_envs'] * s['policy_steps_per_s']):.2f}")
        print(line, flush=True)
    summary = (f"median over {args.repeats} rounds: {np.median(vector):.0f} policy steps/s on {args.num_envs} envs "
               f"(range {min(vector):.0f}-{max(vector):.0f})")
    if single:
        eff = np.median([v / (args.num_envs * s) for v, s in zip(vector, single)])
        summary += f"; 1 env in-process {np.median(single):.0f}; parallel efficiency {eff:.2f}"
    print(summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
