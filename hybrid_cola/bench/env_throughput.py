"""Throughput of the training env: `hybrid-cola bench-env --num-envs 2 8 16 --repeats 7` (or
`python -m hybrid_cola.bench.env_throughput` with the same options).

Steps `CollabVecEnv` with small random actions (normal, std `--action-std`, default 0.1 = the
initial action std of `hybrid-cola train teacher`) and prints policy steps per second over all envs
(worker start-up excluded; episode resets included). Every round measures each `--num-envs` layout
(envs spread over min(envs, cores) workers) on each `--backend` (local worker processes, Ray
actors: `--backend local ray` compares them in the same rounds) and steps one `CollabEnv` in this
process, interleaved, so that layouts and backends are compared and the parallel efficiency
(vector rate / (workers x single-env rate)) is read off one run on a shared, noisy machine (rates
here vary by 1.5x from minute to minute); the summary gives medians, ranges and per-round ratios,
and `--json OUT` writes it as JSON (`summarize`). A benchmark, not a test.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from hybrid_cola.atomic_io import write_json_atomic
from hybrid_cola.parallel import ray_backend
from hybrid_cola.validation import is_finite_nonnegative

__all__ = ["measure", "measure_single", "add_arguments", "check_arguments", "run", "summarize", "main"]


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
            num_workers: int | None = None, backend: str = "local", address: str | None = None) -> dict[str, float]:
    """Run `steps` vector steps on `num_envs` envs in `num_workers` workers (default: one per core) of
    `backend` ("local" processes or "ray" actors); returns start-up s, wall s and policy steps/s."""
    import torch

    from hybrid_cola.learning.env import CollabEnvConfig
    from hybrid_cola.learning.vec_env import CollabVecEnv

    t0 = time.perf_counter()
    env = CollabVecEnv(CollabEnvConfig(seed=seed), num_envs=num_envs, num_workers=num_workers, backend=backend,
                       address=address)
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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options (`hybrid-cola bench-env` and `python -m hybrid_cola.bench.env_throughput`)."""
    parser.add_argument("--num-envs", type=int, nargs="+", default=[2],
                        help="one or more env counts, measured interleaved in every round (default 2)")
    parser.add_argument("--num-workers", type=int, default=None, help="workers (default: min(envs, cores))")
    parser.add_argument("--policy-steps", type=int, default=1000,
                        help="policy steps per vector run, over all envs (vector steps = this / envs; default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--action-std", type=float, default=0.1, help="std of the random actions (default 0.1)")
    parser.add_argument("--no-single", action="store_true", help="skip the single-env reference run")
    parser.add_argument("--repeats", type=int, default=3,
                        help="rounds (each: every layout on every backend + one single-env run; default 3)")
    parser.add_argument("--backend", nargs="+", choices=ray_backend.BACKENDS, default=["local"],
                        help="where the env workers run: local processes and / or Ray actors, measured interleaved "
                             "in every round (default local)")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="Ray cluster address (HOST:PORT or 'auto'; default: a local Ray instance)")
    parser.add_argument("--json", default=None, metavar="OUT.json", help="write the summary (medians) as JSON")


def check_arguments(args: argparse.Namespace) -> str | None:
    """The first problem with the parsed options, as a one-line message naming the option, or None."""
    if not is_finite_nonnegative(args.action_std):
        return f"--action-std must be finite and >= 0, got {args.action_std}"
    if min(args.num_envs) < 1 or args.repeats < 1:
        return "--num-envs and --repeats must be >= 1"
    if len(set(args.num_envs)) != len(args.num_envs):
        return f"--num-envs: each count once, got {' '.join(map(str, args.num_envs))}"
    if len(set(args.backend)) != len(args.backend):
        return f"--backend: each backend once, got {' '.join(args.backend)}"
    if args.policy_steps < max(args.num_envs):
        return f"--policy-steps must be >= every --num-envs, got {args.policy_steps}"
    if args.num_workers is not None and not 1 <= args.num_workers <= min(args.num_envs):
        return f"--num-workers must be in [1, --num-envs], got {args.num_workers}"
    if args.seed < 0:
        return f"--seed must be >= 0, got {args.seed}"
    if args.address is not None and "ray" not in args.backend:
        return "--address: a Ray cluster address goes with --backend ray"
    if args.json is not None and (not args.json.strip() or args.json.endswith(("/", os.sep)) or os.path.isdir(args.json)):
        return f"--json must be a file path, got {args.json!r}"
    return None


def summarize(args: argparse.Namespace, vector: dict[tuple[str, int], list[float]], workers: dict[tuple[str, int], int],
              single: list[float], ray_info: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON summary: per (backend, num_envs) layout the rounds' rates, their median and range,
    the median per-round ratio to the first layout of the same backend and the parallel efficiency;
    per num_envs the median per-round ratio ray / local (when both ran); the single-env rates."""
    first_n = args.num_envs[0]
    layouts = []
    for (backend, n), rates in vector.items():
        entry = {"backend": backend, "num_envs": n, "num_workers": workers[(backend, n)],
                 "median_policy_steps_per_s": float(np.median(rates)), "min_policy_steps_per_s": float(min(rates)),
                 "max_policy_steps_per_s": float(max(rates)), "rounds_policy_steps_per_s": [float(r) for r in rates]}
        if n != first_n:
            entry["median_ratio_to_first"] = float(np.median([a / b for a, b in zip(rates, vector[(backend, first_n)])]))
        if single:
            entry["parallel_efficiency"] = float(np.median([a / (workers[(backend, n)] * b) for a, b in zip(rates, single)]))
        layouts.append(entry)
    ratios = []
    if "local" in args.backend and "ray" in args.backend:
        for n in args.num_envs:
            per_round = [a / b for a, b in zip(vector[("ray", n)], vector[("local", n)])]
            ratios.append({"num_envs": n, "median_ray_over_local": float(np.median(per_round)),
                           "rounds_ray_over_local": [float(r) for r in per_round]})
    single_entry = None
    if single:
        single_entry = {"median_policy_steps_per_s": float(np.median(single)), "min_policy_steps_per_s": float(min(single)),
                        "max_policy_steps_per_s": float(max(single)), "rounds_policy_steps_per_s": [float(r) for r in single]}
    return {"policy_steps": args.policy_steps, "repeats": args.repeats, "seed": args.seed, "action_std": args.action_std,
            "num_envs": list(args.num_envs), "num_workers": args.num_workers, "backends": list(args.backend),
            "ray": ray_info, "cpu_count": os.cpu_count(), "layouts": layouts, "ray_over_local": ratios,
            "single_env": single_entry}


def run(args: argparse.Namespace, emit: Callable[[str], None] = print) -> dict[str, Any]:
    """Measure (checked `args`: `check_arguments`), `emit` one line per round and the medians; the summary."""
    import torch

    torch.set_num_threads(1)  # as the trainer's learner (TrainConfig.torch_threads): the workers use the cores
    vector: dict[tuple[str, int], list[float]] = {(b, n): [] for n in args.num_envs for b in args.backend}
    workers: dict[tuple[str, int], int] = {}
    single: list[float] = []
    ray_info = None
    labelled = args.backend != ["local"]
    with contextlib.ExitStack() as stack:
        if "ray" in args.backend:  # one Ray session for every round (its start-up is not measured either)
            cpus = args.num_workers or min(max(args.num_envs), os.cpu_count() or 1)
            ray_info = stack.enter_context(ray_backend.ray_session(args.address, num_cpus=cpus)).as_dict()
        for k in range(args.repeats):
            parts = []
            for n in args.num_envs:
                for backend in args.backend:
                    r = measure(n, max(1, args.policy_steps // n), args.seed, args.action_std, args.num_workers,
                                backend, args.address if backend == "ray" else None)
                    vector[(backend, n)].append(r["policy_steps_per_s"])
                    workers[(backend, n)] = r["num_workers"]
                    where = f"{r['num_workers']} {backend} workers" if labelled else f"{r['num_workers']} workers"
                    parts.append(f"{n} envs in {where}: {r['policy_steps_per_s']:.0f} policy steps/s "
                                 f"({r['vector_steps']} vector steps in {r['wall_s']:.2f} s, start-up {r['startup_s']:.2f} s, "
                                 f"{r['episodes_ended']} episodes ended)")
            if not args.no_single:
                s = measure_single(max(1, args.policy_steps // 2), args.seed, args.action_std)
                single.append(s["policy_steps_per_s"])
                parts.append(f"1 env in-process: {s['policy_steps_per_s']:.0f}")
            emit(f"round {k + 1}: " + "; ".join(parts))
    summary = summarize(args, vector, workers, single, ray_info)
    for entry in summary["layouts"]:
        where = f"{entry['num_workers']} {entry['backend']} workers" if labelled else f"{entry['num_workers']} workers"
        line = (f"median over {args.repeats} rounds: {entry['median_policy_steps_per_s']:.0f} policy steps/s on "
                f"{entry['num_envs']} envs in {where} (range {entry['min_policy_steps_per_s']:.0f}-"
                f"{entry['max_policy_steps_per_s']:.0f})")
        if "median_ratio_to_first" in entry:
            line += f"; {entry['median_ratio_to_first']:.2f} x {args.num_envs[0]} envs (median of the per-round ratios)"
        if "parallel_efficiency" in entry:
            line += f"; parallel efficiency {entry['parallel_efficiency']:.2f} (vector rate / (workers x 1-env rate))"
        emit(line)
    for ratio in summary["ray_over_local"]:
        emit(f"ray / local on {ratio['num_envs']} envs: {ratio['median_ray_over_local']:.3f} (median of the per-round ratios)")
    if summary["single_env"]:
        s = summary["single_env"]
        emit(f"1 env in-process: median {s['median_policy_steps_per_s']:.0f} policy steps/s "
             f"(range {s['min_policy_steps_per_s']:.0f}-{s['max_policy_steps_per_s']:.0f})")
    if args.json is not None:
        write_json_atomic(args.json, summary)
        emit(f"summary in {args.json}")
    return summary


def main(argv: list[str] | None = None) -> int:
    """`python -m hybrid_cola.bench.env_throughput`; prints the measurements."""
    parser = argparse.ArgumentParser(prog="python -m hybrid_cola.bench.env_throughput", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    problem = check_arguments(args)
    if problem is not None:
        parser.error(problem)
    try:
        ray_backend.check_backend("ray" if "ray" in args.backend else "local", args.address)
    except ray_backend.BackendError as exc:
        parser.error(str(exc))
    run(args, emit=lambda line: print(line, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
