"""`hybrid-cola` command line: `run` one episode, `bench` a suite, `bench-env` the training env's
throughput, `train` a policy, `learning-curve` of a training run, `export-onnx`.

Exit codes: 0 success (`run`: the robot did not fall), 1 the `run` episode fell, 2 bad input
(unknown name, bad number, unwritable output, missing robot description), 3 unexpected error,
130 interrupted. Errors are ONE line on stderr, `hybrid-cola: error: ...`; set
HYBRID_COLA_DEBUG=1 to get the traceback of an unexpected error instead.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybrid_cola.cli_args import (
    ABLATE_HELP,
    MAX_DURATION_S,
    MAX_EPISODES,
    MAX_SEED,
    MAX_SUITE_EPISODES,
    MAX_WORKERS,
    MIN_BENCH_DURATION_S,
    MIN_RUN_DURATION_S,
    PROG,
    STATE_HELP,
    Parser,
    ParserExit,
    UsageError,
    add_backend_arguments,
    check_backend_args,
    check_policy_files,
    ensure_writable_dir,
    error_line,
    int_in,
    name_list,
    out_file,
    out_path,
    policy_pair,
    seconds_in,
    seed,
)
from hybrid_cola.cli_train import (
    add_learning_curve_parser,
    add_train_parsers,
    cmd_export_onnx,
    train_config_from_args,
    train_os_error,
)
from hybrid_cola.folder_lock import FolderBusyError
from hybrid_cola.types import RESIDUAL_ABLATIONS, STATE_MODES

__all__ = ["main", "build_parser", "UsageError", "train_config_from_args", "train_os_error", "MAX_SEED"]
DEBUG_ENV = "HYBRID_COLA_DEBUG"
EXIT_OK, EXIT_FELL, EXIT_USAGE, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
NO_OBJECT = "none"
DEFAULT_OBJECT = "box"
EPISODE_METRICS = (  # (key, unit) printed by `run`, in this order (the first 4 always, the rest when present); other metrics follow
    ("lin_vel_err_mps", "m/s"),
    ("yaw_rate_err_radps", "rad/s"),
    ("height_err_m", "m"),
    ("partner_force_N", "N"),
    ("lin_vel_err_inst_mps", "m/s"),
    ("yaw_rate_err_inst_radps", "rad/s"),
    ("steps", "lift-offs"),
)


def build_parser() -> argparse.ArgumentParser:
    """The `hybrid-cola` argument parser (subcommands `run`, `bench`, `bench-env`, `train`, `export-onnx`)."""
    parser = Parser(prog=PROG, description="Human-humanoid collaborative carrying with the Unitree G1 (MuJoCo).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{run,bench,bench-env,train,export-onnx}")

    run = sub.add_parser("run", help="run one episode and print its metrics")
    run.add_argument("--controller", default="wbc", help="controller name (default wbc)")
    run.add_argument("--policy", type=Path, default=None, metavar="POLICY.pt",
                     help="a learned controller's policy file (a run's policy.pt) instead of the shipped one")
    run.add_argument("--scenario", default="straight", help="scenario name (default straight)")
    run.add_argument("--object", default=None,
                     help=f"carried object, or {NO_OBJECT!r} (default {DEFAULT_OBJECT}; {NO_OBJECT} for the walk scenario)")
    run.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    run.add_argument("--duration", type=seconds_in(MIN_RUN_DURATION_S, MAX_DURATION_S), default=20.0,
                     help=f"episode length in s, {MIN_RUN_DURATION_S:g} to {MAX_DURATION_S:g} (default 20)")
    run.add_argument("--suite", default=None,
                     help="walk (goal commands) or carry (partner); default: the episode config's")
    run.add_argument("--state", choices=STATE_MODES, default="estimated", help=STATE_HELP)
    run.add_argument("--ablate", choices=RESIDUAL_ABLATIONS, default=None, help=ABLATE_HELP)
    run.add_argument("--viz", action="store_true", help="show the episode live in meshcat")
    run.add_argument("--record", type=out_file, default=None, metavar="OUT.html", help="record a meshcat HTML replay")
    run.set_defaults(handler=_cmd_run)

    bench = sub.add_parser("bench", help="run a benchmark suite and write metrics, table.md and plots")
    bench.add_argument("--suite", default="carry",
                       help="walk, walk-wide, carry, collab, collab-test (collab on seeds nothing is tuned on), lead "
                            "(the robot leads, the partner follows), force-ramp, vertical-force, push or heldout "
                            "(held-out training-distribution episodes of the learning env; default carry)")
    bench.add_argument("--controllers", type=name_list, default=None,
                       help="comma-separated controllers (default: wbc for walk and carry, all for the others)")
    bench.add_argument("--policy", type=policy_pair, action="append", default=[], metavar="CONTROLLER=POLICY.pt",
                       help="run a learned controller from this policy file instead of its shipped checkpoint "
                            "(repeatable), e.g. teacher=runs/teacher_f/policy.pt")
    bench.add_argument("--scenarios", type=name_list, default=None,
                       help="carry / collab: only these scenarios (comma-separated)")
    bench.add_argument("--objects", type=name_list, default=None, help="carry / collab: only these objects (comma-separated)")
    bench.add_argument("--episodes", type=int_in(1, MAX_EPISODES), default=None,
                       help="seeds per controller (walk) or per cell (default: 1 for walk and carry, 5 for the others; "
                            f"at most {MAX_SUITE_EPISODES} episodes in all)")
    bench.add_argument("--seed", type=seed, default=0, help="first seed (default 0)")
    bench.add_argument("--state", choices=STATE_MODES, default="estimated", help=STATE_HELP)
    bench.add_argument("--ablate", choices=RESIDUAL_ABLATIONS, default=None, help=ABLATE_HELP)
    bench.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output folder")
    bench.add_argument("--duration", type=seconds_in(MIN_BENCH_DURATION_S, MAX_DURATION_S), default=None,
                       help=f"episode length in s, {MIN_BENCH_DURATION_S:g} to {MAX_DURATION_S:g} "
                            "(default: the suite's, bench.suites.SUITE_DEFAULTS)")
    bench.add_argument("--workers", type=int_in(1, MAX_WORKERS), default=None,
                       help="episodes run at once: worker processes (default: CPU count); with --backend ray, Ray "
                            "tasks in flight (default: the cluster's CPUs)")
    add_backend_arguments(bench, "episodes", "tasks of one CPU each")
    again = bench.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the run in --out (same arguments): keep its finished episodes, run the rest")
    again.add_argument("--force", action="store_true", help="overwrite the results in --out")
    bench.add_argument("--no-progress", action="store_true", help="no progress bar")
    bench.set_defaults(handler=_cmd_bench)
    bench_env = sub.add_parser("bench-env", help="measure the training env's policy steps/s (medians of interleaved rounds)",
                               description="Policy steps per second of the training env (bench.env_throughput).")
    from hybrid_cola.bench import env_throughput

    env_throughput.add_arguments(bench_env)
    bench_env.set_defaults(handler=_cmd_bench_env)
    add_train_parsers(sub)
    add_learning_curve_parser(sub)

    export = sub.add_parser("export-onnx", help="write a policy file (e.g. a student) as ONNX")
    export.add_argument("--checkpoint", type=Path, required=True, metavar="POLICY.pt",
                        help="policy file: hybrid_cola/checkpoints/*.pt or a run folder's policy.pt")
    export.add_argument("--out", type=out_file, required=True, metavar="OUT.onnx", help="ONNX file to write")
    export.set_defaults(handler=cmd_export_onnx)
    return parser



def _parse_object(text: str | None, scenario: str) -> str | None:
    """'none' (any case) -> None; not given -> DEFAULT_OBJECT, or None for the walk scenario.

    Other names are checked by EpisodeConfig.
    """
    from hybrid_cola.bench.suites import WALK_SCENARIO, WALK_WIDE_SCENARIO

    if text is None:
        return None if scenario in (WALK_SCENARIO, WALK_WIDE_SCENARIO) else DEFAULT_OBJECT
    return None if text.lower() == NO_OBJECT else text


def format_episode(result: Any) -> str:
    """Aligned text: the episode, its metrics, fell / reason, sim and wall time, realtime factor."""
    cfg = result.config
    cell = f"{cfg.controller} / {cfg.scenario} / {cfg.object or NO_OBJECT}"
    lines = [f"episode   {cell}, seed {cfg.seed}, {cfg.duration_s:g} s"]
    units = dict(EPISODE_METRICS)
    names = [k for k, _ in EPISODE_METRICS[:4]] + [k for k, _ in EPISODE_METRICS[4:] if k in result.metrics]
    names += sorted(k for k in result.metrics if k not in units)
    width = max(len(n) for n in names)
    for name in names:
        value = result.metrics.get(name)
        text = "-" if value is None or not math.isfinite(value) else f"{value:10.4f} {units.get(name, '')}"
        lines.append(f"  {name:<{width}}  {text}".rstrip())
    lines.append(f"fell      {'yes: ' + (result.failure_reason or 'no reason given') if result.fell else 'no'}")
    rtf = result.sim_time_s / result.wall_time_s if result.wall_time_s > 0 else float("nan")
    lines.append(f"time      {result.sim_time_s:.2f} s simulated in {result.wall_time_s:.2f} s wall "
                 f"(realtime factor {rtf:.2f})")
    return "\n".join(lines)


def _cmd_run(args: argparse.Namespace) -> int:
    from hybrid_cola import registry
    from hybrid_cola.bench.suites import check_suite_name
    from hybrid_cola.sim import episode

    fields = dict(controller=args.controller, scenario=args.scenario, object=_parse_object(args.object, args.scenario),
                  seed=args.seed, duration_s=args.duration, state=args.state, ablate=args.ablate or "")
    if args.policy is not None:
        check_policy_files([(args.controller, str(args.policy))])
        fields["policy_file"] = str(args.policy)
    if args.suite is not None:
        fields["suite"] = args.suite
    try:  # the registry checks the controller, EpisodeConfig every other name and number
        registry.check_controller(args.controller)
        cfg = episode.EpisodeConfig(**fields)
        check_suite_name(cfg.suite)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.record is not None:
        ensure_writable_dir(args.record.parent, "--record folder")
    sim = episode.EpisodeSim(cfg, registry.make_controller(cfg.controller, cfg.policy_file or None, cfg.ablate))
    viewer = recorder = None
    callbacks = []
    try:
        if args.viz or args.record is not None:
            from hybrid_cola.viz import meshcat_viewer
            from hybrid_cola.viz.playback import LivePlayback

            if args.viz:  # a live view plays at real time, so that a person can follow it
                viewer = meshcat_viewer.MeshcatViewer(sim.scene.model)
                callbacks.append(LivePlayback(viewer, realtime=True))
            if args.record is not None:
                recorder = meshcat_viewer.Recorder(sim.scene.model)
                callbacks.append(recorder.add_frame)
        result = sim.run(callbacks)
        print(format_episode(result))
        if viewer is not None and sys.stdin.isatty():
            input(f"meshcat view at {viewer.url}: press Enter to close it ")
        if recorder is not None:
            if recorder.n_frames == 0:
                print("recording: no frame was recorded")
            else:
                print(f"recording {recorder.save_html(args.record)}")
    finally:
        for scene in (viewer, recorder):
            if scene is not None:
                scene.close()
    return EXIT_FELL if result.fell else EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    from hybrid_cola.bench import report, runner, suites

    try:  # SuiteSpec checks the suite name, numbers and controller names
        objects = None if args.objects is None else tuple(_parse_object(o, "") for o in args.objects)
        spec = suites.SuiteSpec(args.suite, args.controllers, args.episodes, args.seed, args.duration,
                                scenarios=args.scenarios, objects=objects, policy_files=tuple(args.policy),
                                state=args.state, ablate=args.ablate or "")
        total = spec.num_episodes()  # counted before the configs are built
        if total > MAX_SUITE_EPISODES:
            raise UsageError(f"--episodes: the suite would run {total} episodes (controllers x cells x episodes), "
                             f"more than {MAX_SUITE_EPISODES}")
        check_policy_files(spec.policy_files)
        configs = spec.episode_configs()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    check_backend_args(args.backend, args.address)
    ensure_writable_dir(args.out, "--out")
    try:
        metrics = runner.run_suite(configs, args.out, args.workers, spec=spec, progress=not args.no_progress,
                                   resume=args.resume, force=args.force, backend=args.backend, address=args.address)
    except (runner.BenchOutputError, runner.ray_backend.BackendError, FolderBusyError) as exc:
        raise UsageError(str(exc)) from None  # results there without --resume / --force, a --resume mismatch,
        # a Ray cluster that cannot be reached, another bench writing --out
    print(report.format_table_md(metrics), end="")
    print(f"results in {args.out}/ (metrics.json, episodes.jsonl, table.md, plots)")
    return EXIT_OK


def _cmd_bench_env(args: argparse.Namespace) -> int:
    from hybrid_cola.bench import env_throughput
    from hybrid_cola.parallel.ray_backend import BackendError

    problem = env_throughput.check_arguments(args)
    if problem is not None:
        raise UsageError(problem)
    check_backend_args("ray" if "ray" in args.backend else "local", args.address)
    if args.json is not None:
        parent = Path(args.json).parent
        ensure_writable_dir(parent if str(parent) else Path("."), "--json folder")
    try:
        env_throughput.run(args, emit=lambda line: print(line, flush=True))
    except BackendError as exc:  # a Ray cluster that cannot be reached
        raise UsageError(str(exc)) from None
    return EXIT_OK


def os_error_message(exc: OSError) -> str:
    """'FILE: reason' of an OSError (the reason alone when it names no file or already names it)."""
    reason = exc.strerror or str(exc)
    filename = exc.filename
    if filename is None or str(filename) in reason:
        return reason
    return f"{filename}: {reason}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `hybrid-cola`; returns the exit code (see the module docstring)."""
    from hybrid_cola.robots.g1 import RobotDescriptionError

    try:
        args = build_parser().parse_args(argv)
        return args.handler(args)
    except ParserExit as exc:
        return exc.status
    except UsageError as exc:
        error_line(str(exc))
        return EXIT_USAGE
    except RobotDescriptionError as exc:
        error_line(str(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:
        error_line("interrupted (a bench keeps the episodes that finished in --out; continue it with --resume)")
        return EXIT_INTERRUPTED
    except OSError as exc:  # a full disk, a read-only folder, a missing file: name the file
        error_line(os_error_message(exc))
        return EXIT_USAGE
    except Exception as exc:  # noqa: BLE001 - top level: one line, not a traceback
        if os.environ.get(DEBUG_ENV, "") not in ("", "0"):
            raise
        error_line(f"{type(exc).__name__}: {exc} (set {DEBUG_ENV}=1 for the traceback)")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
