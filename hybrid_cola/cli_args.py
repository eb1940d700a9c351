"""Argument types and checks of the `hybrid-cola` command line (one-line errors naming the argument).

argparse `type=` callables raise `argparse.ArgumentTypeError`; the other checks raise `UsageError`,
which `cli.main` prints as one line with exit code 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from hybrid_cola.validation import is_finite_nonnegative

PROG = "hybrid-cola"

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
MAX_STEPS_PER_ENV = 100_000  # train --steps-per-env (100 episodes of 20 s at 50 Hz)
MAX_CHECKPOINT_EVERY_S = 86400.0
MAX_HISTORY_FRAMES = 1000  # train student --history (20 s of 50 Hz frames)


class UsageError(Exception):
    """Bad command-line input; the message says what is wrong."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and that never exits by itself."""

    def error(self, message: str):  # noqa: D102 - argparse hook
        raise UsageError(f"{message} (see `{self.prog} --help`)")

    def exit(self, status: int = 0, message: str | None = None):  # noqa: D102 - argparse hook (--help)
        if message:
            sys.stderr.write(message)
        raise ParserExit(status)


class ParserExit(Exception):
    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


STATE_HELP = ("what the controllers act on: 'estimated' (the state estimator on noisy IMU and encoder readings, "
              "the default) or 'true' (the simulator's state)")
ABLATE_HELP = ("zero one channel of the learned controllers' residual where it is applied: 'joint-residual' (the "
               "29 joint-target corrections) or 'command-residual' (the WBC command correction); others run as they are")

def int_arg(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def nonnegative_int(text: str) -> int:
    value = int_arg(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    value = int_arg(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not is_finite_nonnegative(value):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text}")
    return value


def unit_float(text: str) -> float:
    """A number in [0, 1] (a rate or a share)."""
    value = nonnegative_float(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text}")
    return value


def positive_float(text: str) -> float:
    value = nonnegative_float(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def int_in(low: int, high: int):
    """argparse type: an integer in [low, high]."""
    def parse(text: str) -> int:
        value = int_arg(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        if value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high}, got {value}")
        return value

    parse.__name__ = f"integer in [{low}, {high}]"
    return parse


def seconds_in(low_s: float, high_s: float, open_low: bool = False):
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


seed = int_in(0, MAX_SEED)


def out_path(text: str) -> Path:
    """argparse type: a non-empty output path (an empty one would write into the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a non-empty path, got {text!r}")
    return Path(text)


def out_file(text: str) -> Path:
    """argparse type: a non-empty output FILE path: not an existing folder, not ending in '/'."""
    path = out_path(text)
    if text.endswith(("/", os.sep)) or path.is_dir():
        raise argparse.ArgumentTypeError(f"must be a file path, got the folder {text!r}")
    return path


def name_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return names


def policy_pair(text: str) -> tuple[str, str]:
    """`--policy CONTROLLER=FILE` -> (controller, file)."""
    name, sep, path = text.partition("=")
    if not sep or not name.strip() or not path.strip():
        raise argparse.ArgumentTypeError(f"expected CONTROLLER=POLICY.pt, got {text!r}")
    return name.strip(), path.strip()


def check_policy_files(pairs) -> None:
    """Build each (controller, policy file) once, so that a missing, corrupt or mismatched file (a
    student's file for `teacher`, say) is a usage error naming it before any episode runs."""
    from hybrid_cola.registry import make_controller

    for name, path in pairs:
        if not Path(path).is_file():
            raise UsageError(f"--policy {name}: policy file {path!r} not found")
        try:
            make_controller(name, path)
        except ValueError as exc:  # CheckpointError included
            raise UsageError(f"--policy {name}: {exc}") from None


BACKEND_HELP = ("where the {what} run: local (worker processes on this machine, the default) or ray "
                "(Ray {unit}: a local Ray instance, or the cluster at --address)")


def add_backend_arguments(parser: argparse.ArgumentParser, what: str, unit: str) -> None:
    """`--backend {local,ray}` and `--address ADDR` (checked by `check_backend_args`)."""
    from hybrid_cola.parallel.ray_backend import BACKENDS

    parser.add_argument("--backend", choices=BACKENDS, default="local", help=BACKEND_HELP.format(what=what, unit=unit))
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="with --backend ray: the Ray cluster to run on, HEAD_IP:6379 or 'auto' (the cluster "
                             "`ray start` made on this machine); default: a new local Ray instance")


def check_backend_args(backend: str, address: str | None) -> None:
    """UsageError if --address comes without --backend ray or ray is not installed."""
    from hybrid_cola.parallel.ray_backend import BackendError, check_backend

    try:
        check_backend(backend, address)
    except BackendError as exc:
        raise UsageError(str(exc)) from None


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


def error_line(message: str) -> None:
    """Write `hybrid-cola: error: MESSAGE` as one line on stderr."""
    one_line = " ".join(str(message).split())
    sys.stderr.write(f"{PROG}: error: {one_line}\n")
