"""`hybrid-cola train teacher|student`, `learning-curve` and `export-onnx`: their arguments and handlers."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from hybrid_cola.cli_args import (
    MAX_CHECKPOINT_EVERY_S,
    MAX_EPISODES,
    MAX_HISTORY_FRAMES,
    MAX_ITERATIONS,
    MAX_NUM_ENVS,
    MAX_STEPS_PER_ENV,
    MAX_WORKERS,
    STATE_HELP,
    UsageError,
    add_backend_arguments,
    check_backend_args,
    check_policy_files,
    ensure_writable_dir,
    error_line,
    int_in,
    name_list,
    nonnegative_float,
    nonnegative_int,
    out_path,
    positive_float,
    seconds_in,
    seed,
    unit_float,
)
from hybrid_cola.types import ACTION_KINDS, NETWORK_KINDS, STATE_MODES, TRAINING_ROLES

EXIT_OK, EXIT_INTERRUPTED = 0, 130


def add_train_parsers(sub) -> None:
    """`train teacher` (PPO) and `train student` (distillation); options default to the typed configs."""
    train = sub.add_parser("train", help="train a residual teacher (PPO) or distil a student (see docs/learning.md)")
    kinds = train.add_subparsers(dest="kind", required=True, metavar="{teacher,student}")
    for kind, text in (("teacher", "PPO teacher on privileged observations"),
                       ("student", "proprioceptive student distilled from a teacher (DAgger)")):
        p = kinds.add_parser(kind, help=text)
        if kind == "student":
            p.add_argument("--teacher", type=Path, default=None, metavar="POLICY.pt",
                           help="teacher policy file (a teacher run's policy.pt); required unless --resume")
            p.add_argument("--network", choices=NETWORK_KINDS, default=None,
                           help="the student's network: mlp (256, 128, 64; the default) or transformer (a 2-layer "
                                "encoder over the history frames, docs/learning.md)")
            p.add_argument("--history", type=int_in(1, MAX_HISTORY_FRAMES), default=None, metavar="FRAMES",
                           help="frames of the student's observation history (default 25)")
        if kind == "teacher":
            p.add_argument("--bc-iterations", type=nonnegative_int, default=None,
                           help="first iterations that clone the privileged expert before PPO (default 500; 0: PPO only)")
            p.add_argument("--ppo-regularisation", type=nonnegative_float, default=None, metavar="COEF",
                           help="after each PPO update, BC steps towards the expert with this weight (default 0)")
            p.add_argument("--ppo-regularisation-decay", type=nonnegative_int, default=None, metavar="N",
                           help="decay the --ppo-regularisation weight linearly to 0 over the first N PPO updates "
                                "(default 0: constant)")
            p.add_argument("--curriculum", action="store_true", default=None,
                           help="a curriculum over the random (Table II) partner's speed and yaw-rate caps: from "
                                "0.3 m/s, 0.2 rad/s up to 1.0 m/s, 0.8 rad/s as the training success rises "
                                "(docs/learning.md)")
            p.add_argument("--curriculum-promote", type=unit_float, default=None, metavar="SUCCESS",
                           help="with --curriculum: widen the ranges after a segment whose success rate is above "
                                "this (default 0.8)")
            p.add_argument("--curriculum-demote", type=unit_float, default=None, metavar="SUCCESS",
                           help="with --curriculum: narrow them after one below this (default 0.5)")
            p.add_argument("--init-from", type=Path, default=None, metavar="CHECKPOINT.pt",
                           help="start from a teacher run's training checkpoint (actor, critic, DAgger dataset) or a "
                                "teacher policy file (its actor), e.g. PPO fine-tuning of a clone with --bc-iterations 0")
            p.add_argument("--critic-warmup-iterations", type=nonnegative_int, default=None, metavar="N",
                           help="first N PPO iterations fit only the critic (default 0)")
            p.add_argument("--joint-action-std", type=positive_float, default=None, metavar="STD",
                           help="initial action std of the 29 joint-target dims (small: PPO explores the command channel only)")
            p.add_argument("--replan-masked-exploration", action="store_true", default=None,
                           help="PPO: the vx / vy / wz correction counts in the likelihood only at the steps at which "
                                "the walk reference plans footsteps (docs/learning.md)")
            p.add_argument("--expert-hand-assist", type=nonnegative_float, default=None, metavar="FRACTION",
                           help="the expert's joint channel: the hands push the object with FRACTION x the "
                                "partner's horizontal force (default 0: joint correction zero; docs/learning.md)")
            p.add_argument("--expert-hand-assist-backward", type=nonnegative_float, default=None, metavar="FRACTION",
                           help="with --expert-hand-assist: the share for the force's backward component along the "
                                "robot's heading (default: the same share; 0: the hands never pull the object in)")
            p.add_argument("--ppo-learning-rate", type=positive_float, default=None, metavar="LR",
                           help="PPO's (fixed) learning rate (default 3e-5)")
            p.add_argument("--ppo-epochs", type=int_in(1, 100), default=None, metavar="N",
                           help="PPO's epochs over each rollout (default 3)")
            p.add_argument("--ppo-mini-batches", type=int_in(1, 1024), default=None, metavar="N",
                           help="PPO's mini-batches per epoch (default 4)")
            p.add_argument("--freeze-actor-normaliser", action="store_true", default=None,
                           help="with --init-from: the actor's observation normaliser keeps the loaded statistics")
            p.add_argument("--actor-group", choices=("teacher", "student"), default=None,
                           help="what the actor observes: teacher (privileged, default) or student (proprioceptive: "
                                "the Vanilla MLP baseline, PPO alone, needs --bc-iterations 0)")
            p.add_argument("--action", choices=ACTION_KINDS, default=None,
                           help="residual (joint targets + command correction, default) or goal (Explicit Goal "
                                "Estimation: the WBC command alone, cloned from the oracle command without the "
                                "expert's force term)")
        p.add_argument("--role", choices=TRAINING_ROLES, default=None,
                       help="COLA-F (zero goal command), COLA-L (goal command) or unified (one policy for both, "
                            "roles drawn per episode and switched within some); default follower (student: the "
                            "teacher's role)")
        p.add_argument("--iterations", type=int_in(1, MAX_ITERATIONS), default=None,
                       help="TOTAL learning iterations (a resumed run finishes the same total; default: teacher 500 = BC only, student 1500)")
        p.add_argument("--steps-per-env", type=int_in(1, MAX_STEPS_PER_ENV), default=None, metavar="N",
                       help="policy steps per env and iteration (default 48): a PPO batch is num-envs x N samples")
        p.add_argument("--num-envs", type=int_in(1, MAX_NUM_ENVS), default=None,
                       help="envs (default: CPU count), stepped in min(envs, CPU count) worker processes "
                            "(--backend ray: min(envs, the cluster's CPUs) actors)")
        add_backend_arguments(p, "env workers", "actors of one CPU each; the same training")
        p.add_argument("--reward-weight", action="append", default=[], metavar="TERM=VALUE",
                       help="override one field of RewardWeights, e.g. partner_force=0.004 (repeatable)")
        p.add_argument("--seed", type=seed, default=None, help="seed of the run and its episodes (default 0)")
        p.add_argument("--state", choices=STATE_MODES, default=None, help=STATE_HELP + "; default: the run's, else estimated")
        p.add_argument("--checkpoint-every", type=seconds_in(0.0, MAX_CHECKPOINT_EVERY_S, open_low=True),
                       default=None, metavar="SECONDS",
                       help="wall time after which the next segment boundary writes a checkpoint; it does not "
                            "change what is trained (default 300)")
        p.add_argument("--restart-every", type=int_in(1, MAX_ITERATIONS), default=None, metavar="ITERATIONS",
                       help="segment length: every env restarts at the multiples of it (and at the BC -> PPO "
                            "switch), checkpoints are written only there; fixed for a run (default 100)")
        p.add_argument("--run-dir", type=out_path, required=True, metavar="DIR",
                       help="run folder: checkpoints, policy.pt, config.json, TensorBoard logs")
        p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --run-dir")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        p.set_defaults(handler=cmd_train)


def train_config_from_args(args: argparse.Namespace):
    """The Teacher/StudentTrainConfig of `train` arguments (on --resume: the run's, with the given overrides)."""
    from dataclasses import replace

    from hybrid_cola.learning import checkpoints
    from hybrid_cola.learning import train_config as train

    cls = train.TeacherTrainConfig if args.kind == "teacher" else train.StudentTrainConfig
    top = {k: v for k, v in (("iterations", args.iterations), ("num_envs", args.num_envs), ("seed", args.seed),
                             ("checkpoint_every_s", args.checkpoint_every),
                             ("num_steps_per_env", args.steps_per_env)) if v is not None}
    env_fields = {k: v for k, v in (("role", args.role), ("seed", args.seed), ("state", args.state),
                                    ("student_history", getattr(args, "history", None))) if v is not None}
    network = getattr(args, "network", None)
    reward_overrides = parse_reward_weights(getattr(args, "reward_weight", []))
    if getattr(args, "bc_iterations", None) is not None:
        top["bc_iterations"] = args.bc_iterations
    if getattr(args, "critic_warmup_iterations", None) is not None:
        top["critic_warmup_iterations"] = args.critic_warmup_iterations
    if getattr(args, "joint_action_std", None) is not None:
        top["joint_action_std"] = args.joint_action_std
    if getattr(args, "replan_masked_exploration", None):
        top["replan_masked_exploration"] = True
    if getattr(args, "freeze_actor_normaliser", None):
        top["freeze_actor_normaliser"] = True
    if getattr(args, "actor_group", None) is not None:
        top["actor_group"] = args.actor_group
    if getattr(args, "init_from", None) is not None:
        if args.resume:
            raise UsageError("train teacher: --init-from starts a new run; it cannot be combined with --resume")
        if not args.init_from.is_file():
            raise UsageError(f"--init-from: training checkpoint or policy file {str(args.init_from)!r} not found")
        top["init_from"] = str(args.init_from)
    bc_fields = {k: v for k, v in (("ppo_regularisation", getattr(args, "ppo_regularisation", None)),
                                   ("ppo_regularisation_decay_iterations",
                                    getattr(args, "ppo_regularisation_decay", None))) if v is not None}
    ppo_fields = {k: v for k, v in (("learning_rate", getattr(args, "ppo_learning_rate", None)),
                                    ("num_learning_epochs", getattr(args, "ppo_epochs", None)),
                                    ("num_mini_batches", getattr(args, "ppo_mini_batches", None))) if v is not None}
    thresholds = {k: v for k, v in (("promote_above", getattr(args, "curriculum_promote", None)),
                                    ("demote_below", getattr(args, "curriculum_demote", None))) if v is not None}
    if thresholds and not getattr(args, "curriculum", None):
        raise UsageError("--curriculum-promote / --curriculum-demote need --curriculum")
    if getattr(args, "curriculum", None):
        from hybrid_cola.learning.curriculum import CurriculumConfig

        env_fields["curriculum"] = CurriculumConfig(enabled=True, **thresholds)
    teacher = getattr(args, "teacher", None)
    if teacher is not None:
        top["teacher"] = str(teacher)
    if getattr(args, "restart_every", None) is not None:
        top["restart_every_iterations"] = args.restart_every
    from hybrid_cola.learning.expert import ExpertConfig

    assist = getattr(args, "expert_hand_assist", None)
    assist_backward = getattr(args, "expert_hand_assist_backward", None)
    if assist_backward is not None and assist is None:
        raise UsageError("--expert-hand-assist-backward needs --expert-hand-assist")
    if getattr(args, "action", None) == "goal":  # Explicit Goal Estimation: clone the oracle command alone
        from hybrid_cola.learning.residual import goal_action_config

        if assist:
            raise UsageError("--expert-hand-assist: the goal action (--action goal) has no joint channel")
        env_fields.update(action=goal_action_config(), expert=ExpertConfig(force_gain=0.0))
    elif assist is not None and not args.resume:
        env_fields["expert"] = ExpertConfig(hand_assist_fraction=assist, hand_assist_backward_fraction=assist_backward)
    if args.resume:  # the newest intact checkpoint (train() warns about skipped ones); CheckpointError otherwise
        path, ckpt = checkpoints.resume_checkpoint(args.run_dir, warn=False)
        if ckpt.get("kind") != args.kind:
            raise UsageError(f"--resume: {args.run_dir} holds a {ckpt.get('kind')} run, not a {args.kind} run "
                             f"(newest checkpoint {path})")
        try:
            base = train.config_from_dict(cls, ckpt["config"])
        except (ValueError, TypeError, KeyError) as exc:
            raise UsageError(f"--resume: training checkpoint {path}: bad config: {exc}") from None
        if bc_fields:
            top["bc"] = replace(base.bc, **bc_fields)
        if ppo_fields:
            top["ppo"] = replace(base.ppo, **ppo_fields)
        if network is not None:  # a changed kind is refused by train()'s resume check, naming student.kind
            top["student"] = replace(base.student, kind=network)
        if reward_overrides:
            env_fields["rewards"] = replace(base.env.rewards, **reward_overrides)
        if assist is not None:  # a changed value is refused by train()'s resume check
            env_fields["expert"] = replace(base.env.expert, hand_assist_fraction=assist,
                                           hand_assist_backward_fraction=assist_backward)
        return replace(base, **top, env=replace(base.env, **env_fields))
    if bc_fields:
        top["bc"] = train.BCConfig(**bc_fields)
    if ppo_fields:
        top["ppo"] = replace(train.TeacherTrainConfig().ppo, **ppo_fields)
    if args.kind == "student":
        if teacher is None:
            raise UsageError("train student: --teacher is required (unless --resume)")
        if network is not None:
            top["student"] = replace(train.STUDENT_NETWORK, kind=network)
        from hybrid_cola.learning.policy import load_policy_file

        try:
            teacher_meta = load_policy_file(teacher).meta
        except ValueError as exc:  # CheckpointError: missing, corrupt or refused, naming the file
            raise UsageError(f"--teacher: {exc}") from None
        env_fields.setdefault("role", teacher_meta.role)
        env_fields.setdefault("action", teacher_meta.action)  # the student acts in its teacher's action space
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


def cmd_train(args: argparse.Namespace) -> int:
    from hybrid_cola.learning import train
    from hybrid_cola.robots.g1 import load_g1

    try:  # the typed configs check every number and name; a bad teacher file is a CheckpointError
        cfg = train_config_from_args(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    check_backend_args(args.backend, args.address)
    load_g1()  # a bad robot description: RobotDescriptionError (exit 2) here, not a failed env worker
    ensure_writable_dir(args.run_dir, "--run-dir")
    try:
        summary = train.train(cfg, args.run_dir, resume=args.resume, progress=not args.no_progress,
                              backend=args.backend, address=args.address)
    except ValueError as exc:  # resume mismatch or --iterations below the run's, bad checkpoint, Ray unreachable
        raise UsageError(str(exc)) from None
    except OSError as exc:  # a full disk, a read-only run folder: name the file
        raise UsageError(train_os_error(exc)) from None
    except KeyboardInterrupt:
        from hybrid_cola.learning.checkpoints import latest_checkpoint

        last = latest_checkpoint(args.run_dir)
        error_line(f"interrupted; continue with --resume (newest checkpoint: {last or 'none yet'})")
        return EXIT_INTERRUPTED
    if summary.start_iteration == summary.end_iteration:
        print(f"nothing to do: {args.run_dir} is at iteration {summary.end_iteration} = --iterations "
              f"(a larger --iterations continues it)")
        return EXIT_OK
    print(f"trained {args.kind} iterations {summary.start_iteration} -> {summary.end_iteration} in {args.run_dir}/; "
          f"policy file {summary.policy_path}")
    return EXIT_OK


def train_os_error(exc: OSError) -> str:
    """One line of an OSError of `train` / `export-onnx`: 'cannot write FILE: reason' (or its text)."""
    reason = exc.strerror or str(exc)
    return f"cannot write {exc.filename}: {reason}" if exc.filename else reason


def cmd_export_onnx(args: argparse.Namespace) -> int:
    from hybrid_cola.learning.policy import export_onnx

    ensure_writable_dir(args.out.parent if str(args.out.parent) else Path("."), "--out folder")
    try:
        out = export_onnx(args.checkpoint, args.out)
    except ValueError as exc:  # CheckpointError names the file
        raise UsageError(str(exc)) from None
    except OSError as exc:  # a full disk, a read-only folder: name the file
        raise UsageError(train_os_error(exc)) from None
    print(f"ONNX policy {out}")
    return EXIT_OK


def add_learning_curve_parser(sub) -> None:
    """`learning-curve`: score a run's kept policy files on one evaluation set, write CSV + PNG."""
    p = sub.add_parser("learning-curve", help="score a training run's kept policies (policies/policy_<it>.pt) on "
                                              "a fixed evaluation set and plot its learning curves")
    p.add_argument("--run-dir", type=Path, required=True, metavar="DIR", help="a training run folder")
    p.add_argument("--controller", default="teacher",
                   help="the learned controller that runs the policy files (default teacher)")
    p.add_argument("--suite", default="heldout", help="the evaluation set: a bench suite (default heldout)")
    p.add_argument("--episodes", type=int_in(1, MAX_EPISODES), default=None,
                   help="episodes per controller (heldout) or per cell (default: the suite's)")
    p.add_argument("--scenarios", type=name_list, default=None, help="collab / carry: only these scenarios")
    p.add_argument("--seed", type=seed, default=0, help="first seed (default 0)")
    p.add_argument("--state", choices=STATE_MODES, default="estimated", help=STATE_HELP)
    p.add_argument("--workers", type=int_in(1, MAX_WORKERS), default=None, help="episodes run at once (default: CPU count)")
    p.add_argument("--out", type=out_path, required=True, metavar="DIR",
                   help="output folder: one bench folder per policy, learning_curve.csv and .png")
    p.add_argument("--resume", action="store_true", help="continue a scoring that was killed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=cmd_learning_curve)


def cmd_learning_curve(args: argparse.Namespace) -> int:
    from hybrid_cola import registry
    from hybrid_cola.bench import learning_curve, suites
    from hybrid_cola.bench.records import BenchOutputError

    try:  # a known controller that runs policy files
        registry.check_controller(args.controller, policy_file=str(args.run_dir / "policies"))
    except ValueError as exc:
        raise UsageError(f"--controller: {exc}") from None
    try:  # the suite and its numbers; every file must load as the controller
        spec = suites.SuiteSpec(args.suite, (args.controller,), args.episodes, args.seed, scenarios=args.scenarios,
                                state=args.state)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if not args.run_dir.is_dir():
        raise UsageError(f"--run-dir: {str(args.run_dir)!r} is not a folder")
    files = learning_curve.policy_files(args.run_dir)
    if not files:
        raise UsageError(f"--run-dir: {args.run_dir / 'policies'} holds no policy_<iteration>.pt")
    check_policy_files((args.controller, str(path)) for _, path in files)
    ensure_writable_dir(args.out, "--out")
    try:
        scores = learning_curve.score_policies(args.run_dir, args.out, spec, workers=args.workers,
                                               resume=args.resume, progress=not args.no_progress)
    except (ValueError, BenchOutputError) as exc:
        raise UsageError(str(exc)) from None
    paths = learning_curve.write_learning_curves(args.run_dir, scores, args.out)
    for iteration, s in sorted(scores.items()):
        print(f"iteration {iteration}: success {s['success_rate']:.2f} of {s['episodes']}, "
              f"partner force {s['partner_force_N'] or float('nan'):.2f} N")
    print(f"learning curves {paths['csv']}, {paths['png']}")
    return EXIT_OK
