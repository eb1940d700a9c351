"""Throughput of the training env: `python -m hybrid_cola.learning.bench_env --num-envs 2 --steps 500`.

Steps `CollabVecEnv` with small random actions (what a fresh policy sends) and prints policy steps
per second over all envs (worker start-up excluded; episode resets included). A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import time


def measure(num_envs: int, steps: int, seed: int = 0) -> dict[str, float]:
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
            actions = 0.3 * torch.randn(num_envs, env.num_actions, generator=gen)
            _, _, dones, _ = env.step(actions)
            episodes += int(dones.sum())
        wall_s = time.perf_counter() - t1
    finally:
        env.close()
    return {"num_envs": num_envs, "vector_steps": steps, "startup_s": startup_s, "wall_s": wall_s,
            "policy_steps_per_s": num_envs * steps / wall_s, "episodes_ended": episodes}


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; prints the measurement."""
    parser = argparse.ArgumentParser(prog="python -m hybrid_cola.learning.bench_env", description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=500, help="vector steps (each steps every env once)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    r = measure(args.num_envs, args.steps, args.seed)
    print(f"{r['num_envs']} envs x {r['vector_steps']} steps in {r['wall_s']:.2f} s "
          f"(start-up {r['startup_s']:.2f} s, {r['episodes_ended']} episodes ended): "
          f"{r['policy_steps_per_s']:.0f} policy steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
