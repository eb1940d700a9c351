"""Throughput of the training env: `python -m hybrid_cola.bench.env_throughput --num-envs 2 8 16 --repeats 7`.

Steps `CollabVecEnv` with small random actions (normal, std `--action-std`, default 0.1 = the
initial action std of `hybrid-cola train teacher`) and prints policy steps per second over all envs
(worker start-up excluded; episode resets included). Every round measures each `--num-envs` layout
(envs spread over min(envs, cores) workers) and steps one `CollabEnv` in this process, interleaved,
so that layouts are compared and the parallel efficiency (vector rate / (workers x single-env
rate)) is read off one run on a shared, noisy machine (rates here vary by 1.5x from minute to
minute); the summary gives medians, ranges and per-round ratios. A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from hybrid_cola.validation import is_finite_nonnegative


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


def measure(num_envs: int, steps: int, seed: int = 0, action_std: float = 0.1,
            num_workers: int | None = None) -> dict[str, float]:
    """Run `steps` vector steps on `num_envs` envs in `num_workers` processes (default: one per core);
    returns start-up s, wall s and policy steps/s."""
    from hybrid_cola.learning.env import CollabEnvConfig
    from hybrid_cola.learning.vec_env import CollabVecEnv

    t0 = time.perf_counter()
    env = CollabVecEnv(CollabEnvConfig(seed=seed), num_envs=num_envs, num_workers=num_workers)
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
    return {"num_envs": num_envs, "num_workers": env.num_workers, "vector_steps": steps, "startup_s": startup_s,
            "wall_s": wall_s, "policy_steps_per_s": num_envs * steps / wall_s, "episodes_ended": episodes}


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; prints the measurements."""
    parser = argparse.ArgumentParser(prog="python -m hybrid_cola.bench.env_throughput", description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[2],
                        help="one or more env counts, measured interleaved in every round (default 2)")
    parser.add_argument("--num-workers", type=int, default=None, help="worker processes (default: min(envs, cores))")
    parser.add_argument("--policy-steps", type=int, default=1000,
                        help="policy steps per vector run, over all envs (vector steps = this / envs)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--action-std", type=float, default=0.1, help="std of the random actions")
    parser.add_argument("--no-single", action="store_true", help="skip the single-env reference run")
    parser.add_argument("--repeats", type=int, default=3, help="rounds (each: every vector layout + one single-env run)")
    args = parser.parse_args(argv)
    if not is_finite_nonnegative(args.action_std):
        parser.error(f"--action-std must be finite and >= 0, got {args.action_std}")
    if min(args.num_envs) < 1 or args.repeats < 1:
        parser.error("--num-envs and --repeats must be >= 1")
    if args.policy_steps < max(args.num_envs):
        parser.error(f"--policy-steps must be >= every --num-envs, got {args.policy_steps}")
    if args.num_workers is not None and not 1 <= args.num_workers <= min(args.num_envs):
        parser.error(f"--num-workers must be in [1, --num-envs], got {args.num_workers}")
    torch.set_num_threads(1)  # as the trainer's learner (TrainConfig.torch_threads): the workers use the cores
    vector: dict[int, list[float]] = {n: [] for n in args.num_envs}
    workers: dict[int, int] = {}
    single: list[float] = []
    for k in range(args.repeats):
        parts = []
        for n in args.num_envs:
            r = measure(n, max(1, args.policy_steps // n), args.seed, args.action_std, args.num_workers)
            vector[n].append(r["policy_steps_per_s"])
            workers[n] = r["num_workers"]
            parts.append(f"{n} envs in {r['num_workers']} workers: {r['policy_steps_per_s']:.0f} policy steps/s "
                         f"({r['vector_steps']} vector steps in {r['wall_s']:.2f} s, start-up {r['startup_s']:.2f} s, "
                         f"{r['episodes_ended']} episodes ended)")
        if not args.no_single:
            s = measure_single(max(1, args.policy_steps // 2), args.seed, args.action_std)
            single.append(s["policy_steps_per_s"])
            parts.append(f"1 env in-process: {s['policy_steps_per_s']:.0f}")
        print(f"round {k + 1}: " + "; ".join(parts), flush=True)
    for n in args.num_envs:
        v = vector[n]
        line = (f"median over {args.repeats} rounds: {np.median(v):.0f} policy steps/s on {n} envs in {workers[n]} workers "
                f"(range {min(v):.0f}-{max(v):.0f})")
        if n != args.num_envs[0]:
            ratio = np.median([a / b for a, b in zip(v, vector[args.num_envs[0]])])
            line += f"; {ratio:.2f} x {args.num_envs[0]} envs (median of the per-round ratios)"
        if single:
            eff = np.median([a / (workers[n] * b) for a, b in zip(v, single)])
            line += f"; parallel efficiency {eff:.2f} (vector rate / (workers x 1-env rate))"
        print(line)
    if single:
        print(f"1 env in-process: median {np.median(single):.0f} policy steps/s (range {min(single):.0f}-{max(single):.0f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
