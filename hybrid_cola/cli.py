"""`hybrid-cola` command line: `run` one episode, `bench` a suite, `train` a policy, `export-onnx`.

Exit codes: 0 success (`run`: the robot did not fall), 1 the `run` episode fell, 2 bad input
(unknown name, bad number, unwritable output, missing robot description), 3 unexpected error,
130 interrupted. Errors are ONE line on stderr, `hybrid-cola: error: ...`; set
HYBRID_COLA_DEBUG=1 to get the traceback of an unexpected error instead.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

PROG = "hybrid-cola"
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
# Bounds of the numeric arguments (checked at parse time, one-line error naming the argument).
MAX_SEED = 2**31 - 1  # numpy / torch seeds; a suite adds cell offsets below MAX_SUITE_EPISODES
MIN_RUN_DURATION_S = 0.1  # `run`: a short smoke check (the metrics skip the first settle_s = 1 s)
# `bench`: metrics leave out EpisodeConfig.settle_s (1 s) and average velocities over a 0.96 s gait
# window, so a shorter episode has no metric
MIN_BENCH_DURATION_S = 2.0
MAX_DURATION_S = 3600.0
MAX_WORKERS = 256
MAX_EPISODES = 10_000  # bench --episodes: per cell (per controller for walk / heldout)
MAX_SUITE_EPISODES = 100_000  # bench: episodes of the whole suite, counted before any config is built
MAX_ITERATIONS = 10**7
MAX_NUM_ENVS = 4096
MAX_CHECKPOINT_EVERY_S = 86400.0


class UsageError(Exception):
    """Bad command-line input; the message says what is wrong."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and that never exits by itself."""

    def error(self, message: str):  # noqa: D102 - argparse hook
        raise UsageError(f"{message} (see `{self.prog} --help`)")

    def exit(self, status: int = 0, message: str | None = None):  # noqa: D102 - argparse hook (--help)
        if message:
            sys.stderr.write(message)
        raise _ParserExit(status)


class _ParserExit(Exception):
    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


def _int_arg(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _nonnegative_int(text: str) -> int:
    value = _int_arg(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _positive_int(text: str) -> int:
    value = _int_arg(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = _nonnegative_float(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _int_in(low: int, high: int):
    """argparse type: an integer in [low, high]."""
    def parse(text: str) -> int:
        value = _int_arg(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        if value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high}, got {value}")
        return value

    parse.__name__ = f"integer in [{low}, {high}]"
    return parse


def _seconds_in(low_s: float, high_s: float, open_low: bool = False):
    """argparse type: a finite number of seconds in [low_s, high_s] ((low_s, high_s] if open_low)."""
    interval = f"{'(' if open_low else '['}{low_s:g}, {high_s:g}]"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
        too_low = value <= low_s if open_low else value < low_s
        if not math.isfinite(value) or too_low or value > high_s:
            raise argparse.ArgumentTypeError(f"must be a finite number of seconds in {interval}, got {text}")
        return value

    parse.__name__ = f"seconds in {interval}"
    return parse


_seed = _int_in(0, MAX_SEED)


def _out_path(text: str) -> Path:
    """argparse type: a non-empty output path (an empty one would write into the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a non-empty path, got {text!r}")
    return Path(text)


def _out_file(text: str) -> Path:
    """argparse type: a non-empty output FILE path: not an existing folder, not ending in '/'."""
    path = _out_path(text)
    if text.endswith(("/", os.sep)) or path.is_dir():
        raise argparse.ArgumentTypeError(f"must be a file path, got the folder {text!r}")
    return path


def _name_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return names


def _policy_pair(text: str) -> tuple[str, str]:
    """`--policy CONTROLLER=FILE` -> (controller, file)."""
    name, sep, path = text.partition("=")
    if not sep or not name.strip() or not path.strip():
        raise argparse.ArgumentTypeError(f"expected CONTROLLER=POLICY.pt, got {text!r}")
    return name.strip(), path.strip()


def _check_policy_files(pairs) -> None:
    """Build each (controller, policy file) once, so that a missing, corrupt or mismatched file (a
    student's file for `teacher`, say) is a usage error naming it before any episode runs."""
    from hybrid_cola.controllers.base import make_controller

    for name, path in pairs:
        if not Path(path).is_file():
            raise UsageError(f"--policy {name}: policy file {path!r} not found")
        try:
            make_controller(name, path)
        except ValueError as exc:  # CheckpointError included
            raise UsageError(f"--policy {name}: {exc}") from None


def build_parser() -> argparse.ArgumentParser:
    """The `hybrid-cola` argument parser (subcommands `run`, `bench`, `train`, `export-onnx`)."""
    parser = _Parser(prog=PROG, description="Human-humanoid collaborative carrying with the Unitree G1 (MuJoCo).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{run,bench,train,export-onnx}")

    run = sub.add_parser("run", help="run one episode and print its metrics")
    run.add_argument("--controller", default="wbc", help="controller name (default wbc)")
    run.add_argument("--policy", type=Path, default=None, metavar="POLICY.pt",
                     help="a learned controller's policy file (a run's policy.pt) instead of the shipped one")
    run.add_argument("--scenario", default="straight", help="scenario name (default straight)")
    run.add_argument("--object", default=None,
                     help=f"carried object, or {NO_OBJECT!r} (default {DEFAULT_OBJECT}; {NO_OBJECT} for the walk scenario)")
    run.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    run.add_argument("--duration", type=_seconds_in(MIN_RUN_DURATION_S, MAX_DURATION_S), default=20.0,
                     help=f"episode length in s, {MIN_RUN_DURATION_S:g} to {MAX_DURATION_S:g} (default 20)")
    run.add_argument("--suite", default=None,
                     help="walk (goal commands) or carry (partner); default: the episode config's")
    run.add_argument("--viz", action="store_true", help="show the episode live in meshcat")
    run.add_argument("--record", type=_out_file, default=None, metavar="OUT.html", help="record a meshcat HTML replay")
    run.set_defaults(handler=_cmd_run)

    bench = sub.add_parser("bench", help="run a benchmark suite and write metrics, table.md and plots")
    bench.add_argument("--suite", default="carry",
                       help="walk, walk-wide, carry, collab, force-ramp, vertical-force, push or heldout (held-out "
                            "training-distribution episodes of the learning env; default carry)")
    bench.add_argument("--controllers", type=_name_list, default=None,
                       help="comma-separated controllers (default: wbc for walk and carry, all for the others)")
    bench.add_argument("--policy", type=_policy_pair, action="append", default=[], metavar="CONTROLLER=POLICY.pt",
                       help="run a learned controller from this policy file instead of its shipped checkpoint "
                            "(repeatable), e.g. teacher=runs/teacher_f/policy.pt")
    bench.add_argument("--scenarios", type=_name_list, default=None,
                       help="carry / collab: only these scenarios (comma-separated)")
    bench.add_argument("--objects", type=_name_list, default=None, help="carry / collab: only these objects (comma-separated)")
    bench.add_argument("--episodes", type=_int_in(1, MAX_EPISODES), default=None,
                       help="seeds per controller (walk) or per cell (default: 1 for walk and carry, 5 for the others; "
                            f"at most {MAX_SUITE_EPISODES} episodes in all)")
    bench.add_argument("--seed", type=_seed, default=0, help="first seed (default 0)")
    bench.add_argument("--out", type=_out_path, required=True, metavar="DIR", help="output folder")
    bench.add_argument("--duration", type=_seconds_in(MIN_BENCH_DURATION_S, MAX_DURATION_S), default=None,
                       help=f"episode length in s, {MIN_BENCH_DURATION_S:g} to {MAX_DURATION_S:g} "
                            "(default: the suite's, bench.runner.SUITE_DEFAULTS)")
    bench.add_argument("--workers", type=_int_in(1, MAX_WORKERS), default=None,
                       help="worker processes (default: CPU count)")
    again = bench.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the run in --out (same arguments): keep its finished episodes, run the rest")
    again.add_argument("--force", action="store_true", help="overwrite the results in --out")
    bench.add_argument("--no-progress", action="store_true", help="no progress bar")
    bench.set_defaults(handler=_cmd_bench)
    _add_train_parsers(sub)

    export = sub.add_parser("export-onnx", help="write a policy file (e.g. a student) as ONNX")
    export.add_argument("--checkpoint", type=Path, required=True, metavar="POLICY.pt",
                        help="policy file: hybrid_cola/checkpoints/*.pt or a run folder's policy.pt")
    export.add_argument("--out", type=_out_file, required=True, metavar="OUT.onnx", help="ONNX file to write")
    export.set_defaults(handler=_cmd_export_onnx)
    return parser


def _add_train_parsers(sub) -> None:
    """`train teacher` (PPO) and `train student` (distillation); options default to the typed configs."""
    train = sub.add_parser("train", help="train a residual teacher (PPO) or distil a student (see docs/learning.md)")
    kinds = train.add_subparsers(dest="kind", required=True, metavar="{teacher,student}")
    for kind, text in (("teacher", "PPO teacher on privileged observations"),
                       ("student", "proprioceptive student distilled from a teacher (DAgger)")):
        p = kinds.add_parser(kind, help=text)
        if kind == "student":
            p.add_argument("--teacher", type=Path, default=None, metavar="POLICY.pt",
                           help="teacher policy file (a teacher run's policy.pt); required unless --resume")
        if kind == "teacher":
            p.add_argument("--bc-iterations", type=_nonnegative_int, default=None,
                           help="first iterations that clone the privileged expert before PPO (default 500; 0: PPO only)")
            p.add_argument("--ppo-regularisation", type=_nonnegative_float, default=None, metavar="COEF",
                           help="after each PPO update, BC steps towards the expert with this weight (default 0)")
            p.add_argument("--init-from", type=Path, default=None, metavar="CHECKPOINT.pt",
                           help="start from a teacher run's training checkpoint (actor, critic, DAgger dataset), "
                                "e.g. PPO fine-tuning of a clone with --bc-iterations 0")
            p.add_argument("--critic-warmup-iterations", type=_nonnegative_int, default=None, metavar="N",
                           help="first N PPO iterations fit only the critic (default 0)")
            p.add_argument("--joint-action-std", type=_positive_float, default=None, metavar="STD",
                           help="initial action std of the 29 joint-target dims (small: PPO explores the command channel only)")
        p.add_argument("--role", choices=("follower", "leader"), default=None,
                       help="COLA-F (zero goal command) or COLA-L (goal command); default follower "
                            "(student: the teacher's role)")
        p.add_argument("--iterations", type=_int_in(1, MAX_ITERATIONS), default=None,
                       help="TOTAL learning iterations (a resumed run finishes the same total; default: teacher 500 = BC only, student 1500)")
        p.add_argument("--num-envs", type=_int_in(1, MAX_NUM_ENVS), default=None,
                       help="envs (default: CPU count), stepped in min(envs, CPU count) worker processes")
        p.add_argument("--reward-weight", action="append", default=[], metavar="TERM=VALUE",
                       help="override one field of RewardWeights, e.g. partner_force=0.004 (repeatable)")
        p.add_argument("--seed", type=_seed, default=None, help="seed of the run and its episodes (default 0)")
        p.add_argument("--checkpoint-every", type=_seconds_in(0.0, MAX_CHECKPOINT_EVERY_S, open_low=True),
                       default=None, metavar="SECONDS",
                       help="wall time after which the next segment boundary writes a checkpoint; it does not "
                            "change what is trained (default 300)")
        p.add_argument("--restart-every", type=_int_in(1, MAX_ITERATIONS), default=None, metavar="ITERATIONS",
                       help="segment length: every env restarts at the multiples of it (and at the BC -> PPO "
                            "switch), checkpoints are written only there; fixed for a run (default 100)")
        p.add_argument("--run-dir", type=_out_path, required=True, metavar="DIR",
                       help="run folder: checkpoints, policy.pt, config.json, TensorBoard logs")
        p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --run-dir")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        p.set_defaults(handler=_cmd_train)


def _parse_object(text: str | None, scenario: str) -> str | None:
    """'none' (any case) -> None; not given -> DEFAULT_OBJECT, or None for the walk scenario.

    Other names are checked by EpisodeConfig.
    """
    from hybrid_cola.bench.runner import WALK_SCENARIO, WALK_WIDE_SCENARIO

    if text is None:
        return None if scenario in (WALK_SCENARIO, WALK_WIDE_SCENARIO) else DEFAULT_OBJECT
    return None if text.lower() == NO_OBJECT else text


def ensure_writable_dir(path: Path, what: str) -> Path:
    """Create folder `path` and write and delete a probe file there; UsageError if impossible."""
    probe = path / f".{PROG}-write-probe-{os.getpid()}"
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"{what} {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path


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


class DeferredScene:
    """A meshcat viewer or recorder that is built from the episode's model on first use.

    The episode loop builds the MuJoCo scene, so the CLI cannot construct `MeshcatViewer(model)` /
    `Recorder(model)` up front; it hands run_episode this stand-in with the same calls,
    `update(data, arrows)` and `add_frame(data, t_s, arrows)`, and the first call builds the real
    object with `factory(data.model)`. Other attributes are those of the built object.
    """

    def __init__(self, factory):
        self.factory = factory
        self.built = None

    def _build(self, data):
        if self.built is None:
            self.built = self.factory(data.model)
        return self.built

    def update(self, data, arrows=None):
        """MeshcatViewer.update on the (built on first use) viewer."""
        return self._build(data).update(data, arrows)

    def add_frame(self, data, t_s: float, arrows=None):
        """Recorder.add_frame on the (built on first use) recorder."""
        return self._build(data).add_frame(data, t_s, arrows)

    def close(self) -> None:
        """Close the built object, if any."""
        if self.built is not None:
            self.built.close()

    def __getattr__(self, name: str):
        built = self.__dict__.get("built")
        if built is None:
            what = getattr(self.factory, "__name__", "scene")
            raise AttributeError(f"{name!r}: the {what} is built on the first update / add_frame")
        return getattr(built, name)


def _cmd_run(args: argparse.Namespace) -> int:
    episode = _import_episode()
    fields = dict(controller=args.controller, scenario=args.scenario, object=_parse_object(args.object, args.scenario),
                  seed=args.seed, duration_s=args.duration)
    if args.policy is not None:
        _check_policy_files([(args.controller, str(args.policy))])
        fields["policy_file"] = str(args.policy)
    if args.suite is not None:
        fields["suite"] = args.suite
    try:  # EpisodeConfig checks every name and number, with a message naming the bad one
        cfg = episode.EpisodeConfig(**fields)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.record is not None:
        ensure_writable_dir(args.record.parent, "--record folder")
    viewer = recorder = None
    if args.viz or args.record is not None:
        meshcat_viewer = importlib.import_module("hybrid_cola.viz.meshcat_viewer")
        viewer = DeferredScene(meshcat_viewer.MeshcatViewer) if args.viz else None
        recorder = DeferredScene(meshcat_viewer.Recorder) if args.record is not None else None
    try:
        # a live view plays at real time, so that a person can follow it
        result = episode.run_episode(cfg, viewer=viewer, recorder=recorder, realtime=bool(args.viz))
        print(format_episode(result))
        if args.viz and viewer is not None and viewer.built is not None and sys.stdin.isatty():
            input(f"meshcat view at {viewer.built.url}: press Enter to close it ")
        if recorder is not None:
            if recorder.built is None:
                print("recording: no frame was recorded")
            else:
                print(f"recording {recorder.built.save_html(args.record)}")
    finally:
        for scene in (viewer, recorder):
            if scene is not None:
                scene.close()
    return EXIT_FELL if result.fell else EXIT_OK


def _cmd_bench(args: argparse.Namespace) -> int:
    from hybrid_cola.bench import report, runner

    try:  # SuiteSpec checks the suite name and numbers, EpisodeConfig the controller names
        objects = None if args.objects is None else tuple(_parse_object(o, "") for o in args.objects)
        spec = runner.SuiteSpec(args.suite, args.controllers, args.episodes, args.seed, args.duration,
                                scenarios=args.scenarios, objects=objects, policy_files=tuple(args.policy))
        total = spec.num_episodes()  # counted before the configs are built
        if total > MAX_SUITE_EPISODES:
            raise UsageError(f"--episodes: the suite would run {total} episodes (controllers x cells x episodes), "
                             f"more than {MAX_SUITE_EPISODES}")
        _check_policy_files(spec.policy_files)
        configs = spec.episode_configs()
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    ensure_writable_dir(args.out, "--out")
    try:
        metrics = runner.run_suite(configs, args.out, args.workers, spec=spec, progress=not args.no_progress,
                                   resume=args.resume, force=args.force)
    except runner.BenchOutputError as exc:  # results there without --resume / --force, a --resume mismatch
        raise UsageError(str(exc)) from None
    print(report.format_table_md(metrics), end="")
    print(f"results in {args.out}/ (metrics.json, episodes.jsonl, table.md, plots)")
    return EXIT_OK


def train_config_from_args(args: argparse.Namespace):
    """The Teacher/StudentTrainConfig of `train` arguments (on --resume: the run's, with the given overrides)."""
    from dataclasses import replace

    from hybrid_cola.learning import train

    cls = train.TeacherTrainConfig if args.kind == "teacher" else train.StudentTrainConfig
    top = {k: v for k, v in (("iterations", args.iterations), ("num_envs", args.num_envs), ("seed", args.seed),
                             ("checkpoint_every_s", args.checkpoint_every)) if v is not None}
    env_fields = {k: v for k, v in (("role", args.role), ("seed", args.seed)) if v is not None}
    reward_overrides = parse_reward_weights(getattr(args, "reward_weight", []))
    if getattr(args, "bc_iterations", None) is not None:
        top["bc_iterations"] = args.bc_iterations
    if getattr(args, "critic_warmup_iterations", None) is not None:
        top["critic_warmup_iterations"] = args.critic_warmup_iterations
    if getattr(args, "joint_action_std", None) is not None:
        top["joint_action_std"] = args.joint_action_std
    if getattr(args, "init_from", None) is not None:
        if args.resume:
            raise UsageError("train teacher: --init-from starts a new run; it cannot be combined with --resume")
        if not args.init_from.is_file():
            raise UsageError(f"--init-from: training checkpoint {str(args.init_from)!r} not found")
        top["init_from"] = str(args.init_from)
    regularisation = getattr(args, "ppo_regularisation", None)
    teacher = getattr(args, "teacher", None)
    if teacher is not None:
        top["teacher"] = str(teacher)
    if getattr(args, "restart_every", None) is not None:
        top["restart_every_iterations"] = args.restart_every
    if args.resume:  # the newest intact checkpoint (train() warns about skipped ones); CheckpointError otherwise
        path, ckpt = train.resume_checkpoint(args.run_dir, warn=False)
        if ckpt.get("kind") != args.kind:
            raise UsageError(f"--resume: {args.run_dir} holds a {ckpt.get('kind')} run, not a {args.kind} run "
                             f"(newest checkpoint {path})")
        try:
            base = train.config_from_dict(cls, ckpt["config"])
        except (ValueError, TypeError, KeyError) as exc:
            raise UsageError(f"--resume: training checkpoint {path}: bad config: {exc}") from None
        if regularisation is not None:
            top["bc"] = replace(base.bc, ppo_regularisation=regularisation)
        if reward_overrides:
            env_fields["rewards"] = replace(base.env.rewards, **reward_overrides)
        return replace(base, **top, env=replace(base.env, **env_fields))
    if regularisation is not None:
        top["bc"] = train.BCConfig(ppo_regularisation=regularisation)
    if args.kind == "student":
        if teacher is None:
            raise UsageError("train student: --teacher is required (unless --resume)")
        from hybrid_cola.learning.policy import load_policy_file

        try:
            env_fields.setdefault("role", load_policy_file(teacher).meta.role)
        except ValueError as exc:  # CheckpointError: missing, corrupt or refused, naming the file
            raise UsageError(f"--teacher: {exc}") from None
    from hybrid_cola.learning.env import CollabEnvConfig
    from hybrid_cola.learning.rewards import RewardWeights

    if reward_overrides:
        env_fields["rewards"] = RewardWeights(**reward_overrides)
    return cls(**top, env=CollabEnvConfig(**env_fields))


def parse_reward_weights(items: list[str]) -> dict[str, float]:
    """`--reward-weight TERM=VALUE` items -> {field: value} of `RewardWeights`; UsageError naming a bad item."""
    from dataclasses import fields

    from hybrid_cola.learning.rewards import RewardWeights

    names = [f.name for f in fields(RewardWeights)]
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in names:
            raise UsageError(f"--reward-weight {item!r}: expected TERM=VALUE with TERM one of {', '.join(names)}")
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"--reward-weight {item!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise UsageError(f"--reward-weight {item!r}: the value must be finite")
        out[name] = value
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    from hybrid_cola.learning import train
    from hybrid_cola.robots.g1 import load_g1

    try:  # the typed configs check every number and name; a bad teacher file is a CheckpointError
        cfg = train_config_from_args(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    load_g1()  # a bad robot description: RobotDescriptionError (exit 2) here, not a failed env worker
    ensure_writable_dir(args.run_dir, "--run-dir")
    try:
        summary = train.train(cfg, args.run_dir, resume=args.resume, progress=not args.no_progress)
    except ValueError as exc:  # resume mismatch or --iterations below the run's, bad checkpoint
        raise UsageError(str(exc)) from None
    except OSError as exc:  # a full disk, a read-only run folder: name the file
        raise UsageError(_train_os_error(exc)) from None
    except KeyboardInterrupt:
        last = train.latest_checkpoint(args.run_dir)
        _error(f"interrupted; continue with --resume (newest checkpoint: {last or 'none yet'})")
        return EXIT_INTERRUPTED
    if summary.start_iteration == summary.end_iteration:
        print(f"nothing to do: {args.run_dir} is at iteration {summary.end_iteration} = --iterations "
              f"(a larger --iterations continues it)")
        return EXIT_OK
    print(f"trained {args.kind} iterations {summary.start_iteration} -> {summary.end_iteration} in {args.run_dir}/; "
          f"policy file {summary.policy_path}")
    return EXIT_OK


def _train_os_error(exc: OSError) -> str:
    """One line of an OSError of `train` / `export-onnx`: 'cannot write FILE: reason' (or its text)."""
    reason = exc.strerror or str(exc)
    return f"cannot write {exc.filename}: {reason}" if exc.filename else reason


def _cmd_export_onnx(args: argparse.Namespace) -> int:
    from hybrid_cola.learning.policy import export_onnx

    ensure_writable_dir(args.out.parent if str(args.out.parent) else Path("."), "--out folder")
    try:
        out = export_onnx(args.checkpoint, args.out)
    except ValueError as exc:  # CheckpointError names the file
        raise UsageError(str(exc)) from None
    except OSError as exc:  # a full disk, a read-only folder: name the file
        raise UsageError(_train_os_error(exc)) from None
    print(f"ONNX policy {out}")
    return EXIT_OK


def _import_episode():
    """`hybrid_cola.sim.episode`, imported on first use (through sys.modules, so tests can fake it)."""
    return importlib.import_module("hybrid_cola.sim.episode")


def os_error_message(exc: OSError) -> str:
    """'FILE: reason' of an OSError (the reason alone when it names no file or already names it)."""
    reason = exc.strerror or str(exc)
    filename = exc.filename
    if filename is None or str(filename) in reason:
        return reason
    return f"{filename}: {reason}"


def _error(message: str) -> None:
    one_line = " ".join(str(message).split())
    sys.stderr.write(f"{PROG}: error: {one_line}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `hybrid-cola`; returns the exit code (see the module docstring)."""
    from hybrid_cola.robots.g1 import RobotDescriptionError

    try:
        args = build_parser().parse_args(argv)
        return args.handler(args)
    except _ParserExit as exc:
        return exc.status
    except UsageError as exc:
        _error(str(exc))
        return EXIT_USAGE
    except RobotDescriptionError as exc:
        _error(str(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:
        _error("interrupted (a bench keeps the episodes that finished in --out; continue it with --resume)")
        return EXIT_INTERRUPTED
    except OSError as exc:  # a full disk, a read-only folder, a missing file: name the file
        _error(os_error_message(exc))
        return EXIT_USAGE
    except Exception as exc:  # noqa: BLE001 - top level: one line, not a traceback
        if os.environ.get(DEBUG_ENV, "") not in ("", "0"):
            raise
        _error(f"{type(exc).__name__}: {exc} (set {DEBUG_ENV}=1 for the traceback)")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
