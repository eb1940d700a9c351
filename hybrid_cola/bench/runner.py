"""Benchmark suites and their runner (orchestration only).

`make_suite` expands a suite name into `EpisodeConfig`s; `run_suite` runs them in worker
processes and keeps `out_dir` up to date after EVERY finished episode, so that a killed run
keeps what finished:

- `config.json`    written at the start: resolved suite config, every episode config, versions
                   (and, after a resume, "resumes": when, at which commit, how many were done).
- `episodes.jsonl` one record per finished episode (appended, flushed and fsync'ed).
- `metrics.json`   rows + per-controller summary (`hybrid_cola.bench.report.build_metrics`).
- `plot_logs/<index>.npz` the part of the first episode of each cell's log that a plot draws
                   (`report.plot_log`), written before that episode's record.
- `table.md`, `metrics_bars.png`, ... at the end (`hybrid_cola.bench.report`).

Every file but episodes.jsonl is written atomically (`hybrid_cola.atomic_io`: tmp file, fsync,
os.replace). `run_suite(..., resume=True)` continues a killed run: it keeps the finished records
(a truncated last line is dropped), runs the rest and rebuilds metrics.json, table.md and the
plots from all records and the stored plot logs; the result equals an uninterrupted run's but
for the timing fields (wall_time_s, realtime_factor, started_utc, resumes).

The episode loop (`hybrid_cola.sim.episode`) is imported lazily, only when a suite is built or
run with the default episode function.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import multiprocessing
import os
import platform
import shutil
import subprocess
import sys
import time
import traceback
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_cola.atomic_io import atomic_open, write_json_atomic, write_text_atomic
from hybrid_cola.bench import report
from hybrid_cola.robots.g1 import RobotDescriptionError
from hybrid_cola.procenv import THREAD_ENV_VARS, single_threaded_env
from hybrid_cola.sim.disturbance import ForceDisturbance

SUITES = ("walk", "walk-wide", "carry", "collab", "force-ramp", "vertical-force", "push", "heldout")
# The walk suite's scenario: no object, the seeded random goal-command schedule
# (`hybrid_cola.sim.scenarios.make_command_schedule`), accepted by EpisodeConfig besides SCENARIOS.
WALK_SCENARIO = "walk"
WALK_WIDE_SCENARIO = "walk-wide"  # the same with the paper's WBC command ranges (sim.scenarios.WALK_COMMAND_RANGES)
CARRY_OBJECTS = ("box", "rod")
CARRY_SCENARIOS = ("straight", "turn", "backward", "squat")
CARRY_SPEEDS_MPS = (0.2, 0.3, 0.4)  # partner speed of episode k of a cell: CARRY_SPEEDS_MPS[k % 3]
# Desk-holding drift check of the carry suite: one `stand` episode per controller.
DESK_OBJECT = "desk"
DESK_SCENARIO = "stand"
DESK_DURATION_S = 60.0
# collab: the partner leads, every controller must follow it (see docs/suites.md for the budget).
COLLAB_SCENARIOS = ("straight", "turn", "backward", "lateral", "squat", "slope")
COLLAB_OBJECTS = ("box", "rod", "stretcher", "desk")
COLLAB_SPEEDS_MPS = (0.3, 0.4, 0.5)  # partner speed of episode k of a cell: COLLAB_SPEEDS_MPS[k % 3]
# heldout: episodes drawn exactly as the training env draws them (`learning.env.episode_config` of
# the default `CollabEnvConfig`: Table II `random` partner half the time, every object, domain
# randomisation, 20 s), at a reset epoch that training runs do not reach (their reset epochs are
# the checkpoint iterations), env index k // HELDOUT_EPISODES_PER_ENV, episode k % that.
HELDOUT_EPOCH = 9999
HELDOUT_EPISODES_PER_ENV = 5
# Disturbance suites: the robot stands alone (no partner, no object) and a force acts on it.
DISTURBANCE_SCENARIO = "stand"
DISTURBANCE_SETTLE_S = 2.0  # the force starts here: the start-up sway (~0.05 m/s) has died out by then
FORCE_RAMP_END_N = 40.0  # force-ramp (Fig. 5a): forward on the palms, 0 -> 40 N over 10 s
FORCE_RAMP_DURATION_S = 10.0
VERTICAL_FORCES_PER_PALM_N = (10.0, 20.0)  # vertical-force (Fig. 5b): downward on each palm
PUSH_FORCE_N = 20.0  # push (Fig. 6): forward, on the torso vs on the palms, ramped in 1 s, held 5 s
PUSH_TORSO_FORCES_N = (20.0, 40.0)  # push: torso forces, ramped in 1 s and held, in each PUSH_DIRECTIONS
PUSH_DIRECTIONS = ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0))  # forward, backward, left
PUSH_IMPULSE_N, PUSH_IMPULSE_S = 100.0, 0.1  # push: a 100 N x 0.1 s step on the torso, each direction
STEP_RAMP_S = 1.0  # ramp of the vertical-force and push forces
MOVE_SPEED_MPS = report.MOVE_SPEED_MPS  # move_threshold_N: gait-averaged base speed that counts as moving
ROOT_HEIGHT_WINDOW_S = 2.0  # root_height_drop_m: mean over the last 2 s minus the mean before the force
# Default (controllers, episodes per cell, episode length s) of each suite; None = every controller.
SUITE_DEFAULTS: dict[str, tuple[tuple[str, ...] | None, int, float]] = {
    "walk": (("wbc",), 1, 20.0),
    "walk-wide": (("wbc",), 40, 20.0),
    "carry": (("wbc",), 1, 20.0),
    "collab": (None, 5, 8.0),  # 480 episodes with 4 controllers: ~8-11 min on 2 cores (docs/suites.md)
    "force-ramp": (None, 5, DISTURBANCE_SETTLE_S + FORCE_RAMP_DURATION_S + 1.0),
    "vertical-force": (None, 5, DISTURBANCE_SETTLE_S + STEP_RAMP_S + 5.0),
    "push": (None, 5, DISTURBANCE_SETTLE_S + STEP_RAMP_S + 5.0),
    "heldout": (None, 40, 20.0),  # 40 episodes per controller: ~1 min per learned controller on 2 cores
}
# Root height drift: windows of DRIFT_WINDOW_S, the first one starting DRIFT_SETTLE_S after t = 0
# (as EpisodeResult.extras["root_height_drift_m"] of hybrid_cola.sim.episode).
DRIFT_SETTLE_S = 1.0
DRIFT_WINDOW_S = 1.0
# Logs sent back from workers for the plots are decimated to at most this many samples.
MAX_LOG_SAMPLES = 2000
# Exceptions that abort the whole suite instead of being recorded as a failed episode.
FATAL_EXCEPTIONS: tuple[type[BaseException], ...] = (RobotDescriptionError,)
EpisodeFn = Callable[[Any], Any]
# The files and folder `run_suite` writes into out_dir (`force=True` removes them first).
PLOT_LOG_DIR = "plot_logs"
RESULT_FILES: tuple[str, ...] = ("config.json", "episodes.jsonl", "metrics.json", "table.md") + report.PLOT_FILES


class BenchOutputError(ValueError):
    """An output folder that cannot be used as asked (results there without resume / force, a
    resume whose episodes differ from the saved ones); the message names the folder or file."""


@dataclass(frozen=True)
class Cell:
    """One (scenario, object, disturbance) cell of a suite; every controller runs every cell.

    speeds_mps: partner speed of the cell's episode k is speeds_mps[k % len] (None: EpisodeConfig's).
    randomize: EpisodeConfig.randomize (seeded domain randomisation).
    episodes: episodes of this cell (None: the suite's `episodes`).
    """

    scenario: str
    object: str | None
    duration_s: float
    disturbance: ForceDisturbance | None = None
    speeds_mps: tuple[float, ...] | None = None
    randomize: bool = False
    episodes: int | None = None


def disturbance_cells(name: str, duration_s: float) -> list[Cell]:
    """The cells of a disturbance suite (force-ramp, vertical-force, push): robot alone, standing."""
    forward, down = (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)
    t0 = DISTURBANCE_SETTLE_S
    if name == "force-ramp":
        forces = [ForceDisturbance("hands", forward, 0.0, FORCE_RAMP_END_N, t0, FORCE_RAMP_DURATION_S)]
    elif name == "vertical-force":  # the disturbance is the TOTAL force: per palm x 2
        forces = [ForceDisturbance("hands", down, 0.0, 2.0 * f, t0, STEP_RAMP_S) for f in VERTICAL_FORCES_PER_PALM_N]
    elif name == "push":
        forces = [ForceDisturbance("torso", d, 0.0, f, t0, STEP_RAMP_S) for f in PUSH_TORSO_FORCES_N for d in PUSH_DIRECTIONS]
        forces += [ForceDisturbance("torso", d, 0.0, PUSH_IMPULSE_N, t0, 0.0, hold_s=PUSH_IMPULSE_S) for d in PUSH_DIRECTIONS]
        forces.append(ForceDisturbance("hands", forward, 0.0, PUSH_FORCE_N, t0, STEP_RAMP_S))
    else:
        raise ValueError(f"suite: {name!r} is not a disturbance suite")
    return [Cell(DISTURBANCE_SCENARIO, None, duration_s, disturbance=f, randomize=True) for f in forces]


@dataclass(frozen=True)
class SuiteSpec:
    """A benchmark suite: which episodes to run.

    name: one of SUITES:
        "walk" / "walk-wide": no object, the scenario of that name (random goal commands in the
            walk or the paper's wider ranges), seeds seed, seed + 1, ... per controller;
        "carry": objects `CARRY_OBJECTS` x scenarios `CARRY_SCENARIOS` (partner speed cycling
            `CARRY_SPEEDS_MPS`, randomised), plus one `DESK_SCENARIO` episode with the `DESK_OBJECT`
            of `desk_duration_s`;
        "collab": objects `COLLAB_OBJECTS` x scenarios `COLLAB_SCENARIOS`, the partner leads at
            `COLLAB_SPEEDS_MPS` (cycled over a cell's episodes), randomised;
        "force-ramp" / "vertical-force" / "push": the robot stands alone and an external force
            acts on its palms or torso (`disturbance_cells`), randomised (friction);
        "heldout": held-out episodes of the learning env's training distribution
            (`heldout_episode_configs`): how a policy does on what it was trained for.
    controllers: controller names, each gets every episode (same seeds: paired comparison);
        None = the suite default (`SUITE_DEFAULTS`: wbc for walk / carry, every registered
        controller, `controllers.base.available_controllers()` (those that can be built here: the
        learned ones need their checkpoint) for the others).
    episodes: episodes (seeds) per controller (walk, heldout) or per cell, >= 1; None = suite default.
    seed: first seed.
    duration_s: episode length (s), > 0; None = suite default. The disturbance suites keep their
        force schedule (force on at DISTURBANCE_SETTLE_S) and cut or extend the hold.
    desk_duration_s: length of the carry suite's desk-holding episode (s), > 0.
    scenarios, objects: narrow collab / carry to these (None = all of the suite's).
    policy_files: (controller, policy file) pairs: these learned controllers run the given file
        instead of their shipped checkpoint (EpisodeConfig.policy_file).
    """

    name: str
    controllers: tuple[str, ...] | None = None
    episodes: int | None = None
    seed: int = 0
    duration_s: float | None = None
    desk_duration_s: float = DESK_DURATION_S
    scenarios: tuple[str, ...] | None = None
    objects: tuple[str | None, ...] | None = None
    policy_files: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if self.name not in SUITES:
            raise ValueError(f"suite: unknown suite {self.name!r}; choose from {', '.join(SUITES)}")
        default_controllers, default_episodes, default_duration_s = SUITE_DEFAULTS[self.name]
        if self.controllers is None:
            if not default_controllers:
                from hybrid_cola.controllers.base import available_controllers

                buildable = available_controllers()
                default_controllers = tuple(c for c in _episode_module().CONTROLLERS if c in buildable)
            object.__setattr__(self, "controllers", tuple(default_controllers))
        if self.episodes is None:
            object.__setattr__(self, "episodes", default_episodes)
        if self.duration_s is None:
            object.__setattr__(self, "duration_s", default_duration_s)
        if isinstance(self.controllers, str) or not self.controllers:
            raise ValueError(f"controllers: need a non-empty tuple of names, got {self.controllers!r}")
        object.__setattr__(self, "controllers", tuple(self.controllers))
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers: duplicate names in {self.controllers!r}")
        if not _is_int(self.episodes) or self.episodes < 1:
            raise ValueError(f"episodes: must be an integer >= 1, got {self.episodes!r}")
        if not _is_int(self.seed) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        for field in ("duration_s", "desk_duration_s"):
            value = getattr(self, field)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{field}: must be a finite number > 0 s, got {value!r}")
        for field in ("scenarios", "objects"):
            value = getattr(self, field)
            if value is None:
                continue
            if isinstance(value, str) or not value:
                raise ValueError(f"{field}: need a non-empty tuple of names, got {value!r}")
            if self.name not in ("carry", "collab"):
                raise ValueError(f"{field}: only the carry and collab suites can be narrowed, not {self.name!r}")
            object.__setattr__(self, field, tuple(value))
        pairs = tuple((str(c), str(p)) for c, p in self.policy_files)
        for controller, _ in pairs:
            if controller not in self.controllers:
                raise ValueError(f"policy_files: {controller!r} is not among the controllers {', '.join(self.controllers)}")
        if len({c for c, _ in pairs}) != len(pairs):
            raise ValueError(f"policy_files: one file per controller, got {pairs!r}")
        object.__setattr__(self, "policy_files", pairs)

    def num_episodes(self) -> int:
        """The number of episode configs `episode_configs` builds, without building them."""
        if self.name == "heldout":
            return len(self.controllers) * self.episodes
        return len(self.controllers) * sum(cell.episodes or self.episodes for cell in self.episode_cells())

    def episode_cells(self) -> list[Cell]:
        """The suite's cells, in suite order (the same for every controller)."""
        if self.name in (WALK_SCENARIO, WALK_WIDE_SCENARIO):
            return [Cell(self.name, None, self.duration_s)]
        if self.name in ("carry", "collab"):
            carry = self.name == "carry"
            objects = self.objects or (CARRY_OBJECTS if carry else COLLAB_OBJECTS)
            scenarios = self.scenarios or (CARRY_SCENARIOS if carry else COLLAB_SCENARIOS)
            speeds = CARRY_SPEEDS_MPS if carry else COLLAB_SPEEDS_MPS
            cells = [Cell(s, o, self.duration_s, speeds_mps=speeds, randomize=True) for o in objects for s in scenarios]
            if carry:
                cells.append(Cell(DESK_SCENARIO, DESK_OBJECT, self.desk_duration_s, episodes=1))
            return cells
        return disturbance_cells(self.name, self.duration_s)

    def episode_configs(self, config_cls: type | None = None) -> list[Any]:
        """All episode configs, controller by controller, cell by cell, seed by seed.

        Seeds: cell c (suite order), episode k -> seed + c * episodes + k, so every cell has its
        own seeds and all controllers share them (the carry suite's single desk episode, last,
        gets the next unused seed). Cells with partner speeds cycle them over their episodes;
        disturbance cells pass their `ForceDisturbance` as EpisodeConfig.disturbance.
        """
        config_cls = config_cls or _episode_module().EpisodeConfig
        configs, policy_files = [], dict(self.policy_files)
        if self.name == "heldout":
            draws = heldout_episode_configs(self.episodes, self.seed, self.duration_s)
            for controller in self.controllers:
                extra = {"policy_file": policy_files[controller]} if controller in policy_files else {}
                configs += [config_cls(**{**{f.name: getattr(c, f.name) for f in dataclasses.fields(c)},
                                          "controller": controller, "suite": self.name, **extra}) for c in draws]
            return configs
        for controller in self.controllers:
            for c, cell in enumerate(self.episode_cells()):
                for k in range(cell.episodes or self.episodes):
                    extra: dict[str, Any] = {}
                    if cell.speeds_mps:
                        extra["speed_mps"] = cell.speeds_mps[k % len(cell.speeds_mps)]
                    if cell.randomize:
                        extra["randomize"] = True
                    if cell.disturbance is not None:
                        extra["disturbance"] = cell.disturbance
                    if controller in policy_files:
                        extra["policy_file"] = policy_files[controller]
                    configs.append(config_cls(
                        controller=controller, scenario=cell.scenario, object=cell.object,
                        seed=self.seed + c * self.episodes + k, duration_s=cell.duration_s, suite=self.name, **extra,
                    ))
        return configs


def heldout_episode_configs(episodes: int, seed: int = 0, duration_s: float = 20.0) -> list[Any]:
    """The `heldout` suite's episodes (controller placeholder "wbc"): episode k is the training env's
    draw `learning.env.episode_config(CollabEnvConfig(seed=seed, duration_s=duration_s), k //
    HELDOUT_EPISODES_PER_ENV, HELDOUT_EPOCH, k % HELDOUT_EPISODES_PER_ENV)`."""
    from hybrid_cola.learning.env import CollabEnvConfig, episode_config

    cfg = CollabEnvConfig(seed=seed, duration_s=duration_s)
    return [episode_config(cfg, k // HELDOUT_EPISODES_PER_ENV, HELDOUT_EPOCH, k % HELDOUT_EPISODES_PER_ENV)
            for k in range(episodes)]


def make_suite(name: str, controllers: Sequence[str] | None = None, episodes: int | None = None, seed: int = 0,
               duration_s: float | None = None, **narrow: Any) -> list[Any]:
    """The `EpisodeConfig`s of suite `name` (see `SuiteSpec`; None = the suite default).

    narrow: `scenarios=` / `objects=` of SuiteSpec. Raises ValueError on bad input.
    """
    controllers = None if controllers is None else tuple(controllers)
    return SuiteSpec(name, controllers, episodes, seed, duration_s, **narrow).episode_configs()


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _episode_module():
    """`hybrid_cola.sim.episode`, imported on first use (through sys.modules, so tests can fake it)."""
    return importlib.import_module("hybrid_cola.sim.episode")


def root_height_drift_m(
    t_s: np.ndarray, root_height_m: np.ndarray, settle_s: float = DRIFT_SETTLE_S, window_s: float = DRIFT_WINDOW_S
) -> float | None:
    """|mean root height over the last `window_s` - mean over [settle_s, settle_s + window_s)| (m).

    Args:
        t_s: sample times, shape (T,), s, increasing.
        root_height_m: pelvis height, shape (T,), m.

    Returns:
        The drift, or None when the log is shorter than settle_s + 2 window_s.
    """
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    h_m = np.asarray(root_height_m, dtype=float).reshape(-1)
    if t_s.size == 0 or t_s.shape != h_m.shape or t_s[-1] - t_s[0] < settle_s + 2.0 * window_s:
        return None
    t0 = t_s[0] + settle_s
    first = (t_s >= t0) & (t_s < t0 + window_s)
    last = t_s >= t_s[-1] - window_s
    return float(abs(h_m[last].mean() - h_m[first].mean()))


def _log_drift_m(log: Mapping[str, Any]) -> float | None:
    if "t_s" in log and "root_height_m" in log:
        return root_height_drift_m(log["t_s"], log["root_height_m"])
    return None


def _force_magnitude_N(force_world_N: Any) -> np.ndarray:
    force = np.asarray(force_world_N, dtype=float)
    return np.linalg.norm(force.reshape(len(force), -1), axis=1)


def move_threshold_N(force_world_N: np.ndarray, base_speed_mps: np.ndarray,
                     speed_threshold_mps: float = MOVE_SPEED_MPS) -> float | None:
    """The disturbance force (N) at which the base first moves.

    Args:
        force_world_N: applied disturbance force, shape (T, 3), N.
        base_speed_mps: gait-averaged horizontal pelvis speed, shape (T,), m/s.
        speed_threshold_mps: speed that counts as moving.

    Returns:
        |force| at the first sample with a non-zero force and a speed above the threshold, or None
        if there is no such sample (the robot never moved while pushed).
    """
    magnitude_N = _force_magnitude_N(force_world_N)
    speed_mps = np.asarray(base_speed_mps, dtype=float).reshape(-1)
    if magnitude_N.shape != speed_mps.shape:
        raise ValueError(f"force_world_N and base_speed_mps have different lengths: {magnitude_N.shape} vs {speed_mps.shape}")
    moving = (magnitude_N > 0.0) & (speed_mps > speed_threshold_mps)
    return float(magnitude_N[np.argmax(moving)]) if moving.any() else None


def root_height_drop_m(t_s: np.ndarray, root_height_m: np.ndarray, force_world_N: np.ndarray,
                       window_s: float = ROOT_HEIGHT_WINDOW_S, settle_s: float = DRIFT_SETTLE_S) -> float | None:
    """Mean root height over the last `window_s` minus its mean before the force (m; < 0: it went down).

    Args:
        t_s: sample times, shape (T,), s, increasing.
        root_height_m: pelvis height, shape (T,), m.
        force_world_N: applied disturbance force, shape (T, 3), N; "before" = samples in
            [settle_s, first non-zero force) (all samples before the force if that is empty).
        window_s: length of the final window, s.

    Returns:
        The change, or None without a force, without a sample before it, or when the log ends less
        than `window_s` after the force came on (the last window would include unforced samples).
    """
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    h_m = np.asarray(root_height_m, dtype=float).reshape(-1)
    on = _force_magnitude_N(force_world_N) > 0.0
    if not on.any() or not (t_s.shape == h_m.shape == on.shape):
        return None
    t_on_s = t_s[np.argmax(on)]
    before = t_s < t_on_s
    if not before.any() or t_s[-1] - window_s < t_on_s:
        return None
    settled = before & (t_s >= t_s[0] + settle_s)
    before = settled if settled.any() else before
    last = t_s >= t_s[-1] - window_s
    return float(h_m[last].mean() - h_m[before].mean())


def displacement_along_force_m(base_pos_world_m: np.ndarray, force_world_N: np.ndarray) -> float | None:
    """Horizontal pelvis displacement along the horizontal force direction (m), force onset -> end.

    Args:
        base_pos_world_m: pelvis position, shape (T, 3), m.
        force_world_N: applied disturbance force, shape (T, 3), N; its direction is that of the sum
            of its horizontal parts over the samples where it is on.

    Returns:
        (p_xy[-1] - p_xy[first sample with force]) . u_xy, or None without a horizontal force.
    """
    force = np.asarray(force_world_N, dtype=float).reshape(-1, 3)
    pos = np.asarray(base_pos_world_m, dtype=float).reshape(-1, 3)
    on = np.linalg.norm(force, axis=1) > 0.0
    if not on.any() or len(pos) != len(force):
        return None
    direction = force[on, :2].sum(axis=0)
    norm = float(np.linalg.norm(direction))
    if norm < 1e-9:
        return None
    return float((pos[-1, :2] - pos[np.argmax(on), :2]) @ (direction / norm))


def mean_speed_under_force_mps(base_speed_mps: np.ndarray, force_world_N: np.ndarray) -> float | None:
    """Mean gait-averaged horizontal pelvis speed (m/s) over the samples where the force is on."""
    on = _force_magnitude_N(force_world_N) > 0.0
    speed_mps = np.asarray(base_speed_mps, dtype=float).reshape(-1)
    if not on.any() or speed_mps.shape != on.shape:
        return None
    return float(speed_mps[on].mean())


def rms_N(t_s: np.ndarray, error_N: np.ndarray, settle_s: float = DRIFT_SETTLE_S) -> float | None:
    """sqrt(mean ||error||^2) over the samples at t >= t_s[0] + settle_s; error (T,) or (T, k), N."""
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    error = np.asarray(error_N, dtype=float)
    error = error.reshape(len(error), -1)
    if len(error) != len(t_s):
        return None
    keep = (t_s >= t_s[0] + settle_s) & np.all(np.isfinite(error), axis=1) if len(t_s) else np.zeros(0, bool)
    if not keep.any():
        return None
    return float(np.sqrt(np.mean(np.sum(error[keep] ** 2, axis=1))))


def suite_episode_metrics(log: Mapping[str, Any]) -> dict[str, float | None]:
    """The log-derived metrics of one episode besides Table III (keys only where they apply).

    - with a non-zero `force_disturbance_world_N` (T, 3): move_threshold_N (needs base_speed_mps),
      root_height_drop_m (needs t_s, root_height_m), displacement_m (needs base_pos_world_m),
      mean_speed_mps (needs base_speed_mps);
    - with `force_estimate_error_N` (and t_s): force_estimation_rms_N.
    """
    out: dict[str, float | None] = {}
    force = log.get("force_disturbance_world_N")
    if force is not None and len(force) and bool(np.any(_force_magnitude_N(force) > 0.0)):
        if "base_speed_mps" in log:
            out["move_threshold_N"] = move_threshold_N(force, log["base_speed_mps"])
            out["mean_speed_mps"] = mean_speed_under_force_mps(log["base_speed_mps"], force)
        if "t_s" in log and "root_height_m" in log:
            out["root_height_drop_m"] = root_height_drop_m(log["t_s"], log["root_height_m"], force)
        if "base_pos_world_m" in log:
            out["displacement_m"] = displacement_along_force_m(log["base_pos_world_m"], force)
    if "force_estimate_error_N" in log and "t_s" in log:
        out["force_estimation_rms_N"] = rms_N(log["t_s"], log["force_estimate_error_N"])
    return out


def condition_label(cfg: Any) -> str | None:
    """The row label of an episode's disturbance (`ForceDisturbance.label`), None without one."""
    disturbance = getattr(cfg, "disturbance", None)
    return None if disturbance is None else disturbance.label


def cell_key(cfg: Any) -> report.RowKey:
    """The (controller, scenario, object, condition) row an episode config belongs to."""
    return (cfg.controller, cfg.scenario, cfg.object, condition_label(cfg))


def _jsonable(value: Any) -> Any:
    """Plain JSON types; NaN / inf -> None; numpy scalars and arrays -> numbers and lists."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if _is_int(value):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def _config_dict(cfg: Any) -> dict[str, Any]:
    return _jsonable(dataclasses.asdict(cfg))


def episode_record(index: int, cfg: Any, result: Any = None, error: str | None = None,
                   error_traceback: str | None = None) -> dict[str, Any]:
    """The JSON-safe `episodes.jsonl` record of one episode (result, or the error it raised).

    `DESK_SCENARIO` episodes with an object get metrics["root_height_drift_m"]: the result's
    extras["root_height_drift_m"] when it has one, else `root_height_drift_m` of its log.
    Every episode gets the `suite_episode_metrics` of its log (disturbance responses, force
    estimation RMS) where they apply. "condition" is the disturbance label (None without one).
    """
    record = {
        "index": int(index),
        "controller": cfg.controller,
        "scenario": cfg.scenario,
        "object": cfg.object,
        "condition": condition_label(cfg),
        "seed": int(cfg.seed),
        "config": _config_dict(cfg),
    }
    if result is None:
        record.update(fell=True, failure_reason=f"episode raised {error}", error=error,
                      error_traceback=error_traceback, sim_time_s=0.0, wall_time_s=0.0, metrics={}, extras={})
        return record
    metrics = dict(result.metrics)
    extras = dict(getattr(result, "extras", None) or {})
    if cfg.scenario == DESK_SCENARIO and cfg.object is not None:
        drift_m = extras.get("root_height_drift_m")
        metrics["root_height_drift_m"] = drift_m if drift_m is not None else _log_drift_m(result.log or {})
    metrics.update(suite_episode_metrics(result.log or {}))
    record.update(
        fell=bool(result.fell), failure_reason=result.failure_reason, error=None,
        sim_time_s=float(result.sim_time_s), wall_time_s=float(result.wall_time_s),
        metrics=_jsonable(metrics), extras=_jsonable(extras),
    )
    return record


def decimate_log(log: Mapping[str, Any], max_samples: int = MAX_LOG_SAMPLES) -> dict[str, np.ndarray]:
    """Every k-th sample of the arrays that share `t_s`'s length, so that T <= max_samples."""
    arrays = {k: np.asarray(v) for k, v in log.items()}
    n = len(arrays["t_s"]) if "t_s" in arrays else 0
    stride = max(1, math.ceil(n / max_samples))
    return {k: (a[::stride] if a.ndim >= 1 and len(a) == n else a) for k, a in arrays.items()}


def _run_task(task: tuple[int, Any, bool, EpisodeFn]) -> tuple[int, dict[str, Any], dict[str, np.ndarray] | None]:
    """Worker: run one episode -> (index, record, decimated log or None). Never raises, except FATAL."""
    index, cfg, keep_log, episode_fn = task
    try:
        result = episode_fn(cfg)
    except FATAL_EXCEPTIONS:
        raise
    except Exception as exc:  # noqa: BLE001 - an episode's crash is a recorded failure
        error = f"{type(exc).__name__}: {exc}"
        return index, episode_record(index, cfg, error=error, error_traceback=traceback.format_exc()), None
    record = episode_record(index, cfg, result)
    log = decimate_log(result.log) if keep_log and result.log else None
    return index, record, log


def _init_worker() -> None:
    for var in THREAD_ENV_VARS:
        os.environ[var] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _iter_results(tasks: list[tuple], workers: int) -> Iterator[tuple[int, dict[str, Any], dict | None]]:
    """Results in completion order: in-process for workers == 1, else a spawn pool."""
    if workers == 1:
        for task in tasks:
            yield _run_task(task)
        return
    with single_threaded_env():
        pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_init_worker)
    try:
        yield from pool.imap_unordered(_run_task, tasks, chunksize=1)
    except BaseException:  # a fatal episode error, Ctrl-C, or the consumer stopped early
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()


def _package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("hybrid-cola", "mujoco", "placo", "pin", "numpy"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def spec_dict(spec: SuiteSpec) -> dict[str, Any]:
    """The JSON form of a suite spec, as config.json / metrics.json["config"]["spec"] hold it."""
    return _jsonable(dataclasses.asdict(spec))


def resolved_config(configs: Sequence[Any], workers: int, spec: SuiteSpec | None = None) -> dict[str, Any]:
    """What `config.json` holds (without the episode list, this is metrics.json's "config")."""
    return {
        "suite": spec.name if spec else configs[0].suite,
        "spec": spec_dict(spec) if spec else None,
        "seed": spec.seed if spec else min(int(c.seed) for c in configs),
        "episodes_total": len(configs),
        "workers": workers,
        "versions": _package_versions(),
        "git_commit": _git_commit(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def resolve_workers(workers: int | None, n_episodes: int) -> int:
    """`workers` (default os.cpu_count()), capped at the number of episodes; >= 1."""
    if workers is None:
        workers = os.cpu_count() or 1
    if not _is_int(workers) or workers < 1:
        raise ValueError(f"workers: must be an integer >= 1, got {workers!r}")
    return max(1, min(int(workers), n_episodes))


def _first_difference(old: Any, new: Any, path: str = "") -> str | None:
    """The dotted path of the first leaf where two JSON documents differ ("" at the top), or None."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in list(old) + [k for k in new if k not in old]:
            if key not in old or key not in new:
                return f"{path}{key}"
            found = _first_difference(old[key], new[key], f"{path}{key}.")
            if found is not None:
                return found
        return None
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        for i, (a, b) in enumerate(zip(old, new)):
            found = _first_difference(a, b, f"{path}{i}.")
            if found is not None:
                return found
        return None
    return None if old == new else path.rstrip(".")


def _lookup(document: Any, dotted: str) -> Any:
    for part in dotted.split(".") if dotted else ():
        document = document[int(part)] if isinstance(document, list) else document.get(part)
    return document


def check_resume_episodes(config_path: Path, saved: Sequence[Any], episodes: Sequence[Any]) -> None:
    """BenchOutputError naming the first episode field where `episodes` (the JSON episode configs
    of this invocation) differ from `saved` (config.json["episodes"] of the run to resume)."""
    if len(saved) != len(episodes):
        raise BenchOutputError(f"--resume: {config_path} holds {len(saved)} episodes, this invocation "
                               f"has {len(episodes)}; resume with the arguments of the original run")
    for i, (old, new) in enumerate(zip(saved, episodes)):
        field = _first_difference(old, new)
        if field is not None:
            raise BenchOutputError(
                f"--resume: episode {i} differs from {config_path} in field {field!r} "
                f"({_lookup(old, field)!r} there, {_lookup(new, field)!r} now); "
                "resume with the arguments of the original run")


def _remove_results(out_dir: Path) -> None:
    """Remove the files `run_suite` writes (RESULT_FILES, PLOT_LOG_DIR) from out_dir; others stay."""
    for name in RESULT_FILES:
        (out_dir / name).unlink(missing_ok=True)
    if (out_dir / PLOT_LOG_DIR).is_dir():
        shutil.rmtree(out_dir / PLOT_LOG_DIR)


def _finished_records(out_dir: Path, episodes: Sequence[Any], resume: bool,
                      force: bool) -> tuple[dict[str, Any] | None, dict[int, dict[str, Any]]]:
    """(the saved config.json or None, {index: record} of the finished episodes to keep).

    Without resume: {} (BenchOutputError if episodes.jsonl holds a record and not force), after
    removing the old result files (`_remove_results`). With resume: the records whose config equals the
    episode config of their index, after `check_resume_episodes`.
    """
    records = load_records(out_dir) if (out_dir / "episodes.jsonl").is_file() else []
    if not resume:
        if records and not force:
            raise BenchOutputError(f"output folder {out_dir} already holds {len(records)} finished episodes "
                                   "(episodes.jsonl): continue them with --resume or overwrite them with --force")
        _remove_results(out_dir)  # nothing finished there, or force: start afresh
        return None, {}
    config_path = out_dir / "config.json"
    if not config_path.is_file():
        if records:
            raise BenchOutputError(f"--resume: {out_dir} has episodes.jsonl but no config.json")
        _remove_results(out_dir)
        return None, {}
    try:
        saved = json.loads(config_path.read_text(encoding="utf-8"))
        saved_episodes = saved["episodes"]
    except (ValueError, KeyError, TypeError) as exc:  # ValueError: JSONDecodeError, UnicodeDecodeError
        raise BenchOutputError(f"--resume: {config_path} is not a bench config.json ({exc})") from None
    check_resume_episodes(config_path, saved_episodes, episodes)
    done: dict[int, dict[str, Any]] = {}
    for record in records:
        index = record.get("index")
        if _is_int(index) and 0 <= index < len(episodes) and record.get("config") == episodes[index]:
            done.setdefault(int(index), record)
    return saved, done


def _write_plot_log(path: Path, log: Mapping[str, np.ndarray]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as f:
        np.savez(f, **log)


def load_plot_log(path: str | Path) -> dict[str, np.ndarray] | None:
    """A `plot_logs/<index>.npz` file as {name: array}; None if it is missing or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile):
        return None


def _append_record(jsonl: Any, path: Path, record: Mapping[str, Any]) -> None:
    """Append one JSON line to the open episodes.jsonl, flushed and fsync'ed (OSError names `path`)."""
    try:
        jsonl.write(json.dumps(record, allow_nan=False) + "\n")
        jsonl.flush()
        os.fsync(jsonl.fileno())
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc


def run_suite(
    configs: Sequence[Any],
    out_dir: str | Path,
    workers: int | None = None,
    episode_fn: EpisodeFn | None = None,
    *,
    spec: SuiteSpec | None = None,
    progress: bool = True,
    write_report: bool = True,
    resume: bool = False,
    force: bool = False,
) -> dict[str, Any]:
    """Run every episode config and write the results to `out_dir` (see the module docstring).

    Args:
        configs: episode configs (`make_suite`); dataclasses with controller, scenario, object,
            seed, suite fields.
        out_dir: output folder (created).
        workers: processes (default os.cpu_count()); 1 runs in this process, more use a
            `spawn` multiprocessing pool with single-threaded BLAS/OpenMP and imap_unordered.
        episode_fn: cfg -> EpisodeResult, picklable (module level) when workers > 1; default
            `hybrid_cola.sim.episode.run_episode`. An episode that raises is recorded as a
            failure with its exception text and the suite goes on, except for
            `FATAL_EXCEPTIONS` (missing robot description), which abort it.
        spec: the suite spec, recorded in config.json.
        progress: show a tqdm progress bar on stderr.
        write_report: write table.md and the plots at the end.
        resume: continue the run in out_dir: its config.json must hold the same episode configs
            (else BenchOutputError naming the first differing field); the episodes recorded in
            episodes.jsonl are kept (an episode that raised counts as finished), the others run.
            Without config.json and records it starts afresh.
        force: remove the results in out_dir (RESULT_FILES, plot_logs/) first. Without resume
            or force, an episodes.jsonl with a finished episode is a BenchOutputError.

    Returns:
        The metrics.json document ({"suite", "rows", "summary", "config", "progress"}), over all
        finished episodes (kept and new).
    """
    configs = list(configs)
    if not configs:
        raise ValueError("configs: no episodes to run")
    if resume and force:
        raise ValueError("resume and force exclude each other (--resume continues a run, --force overwrites it)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    episodes = json.loads(json.dumps([_config_dict(c) for c in configs], allow_nan=False))
    saved, done = _finished_records(out_dir, episodes, resume, force)
    episode_fn = episode_fn or _episode_module().run_episode
    remaining = [i for i in range(len(configs)) if i not in done]
    workers = resolve_workers(workers, len(remaining))
    if saved is None:
        config = resolved_config(configs, workers, spec)
    else:
        config = {k: v for k, v in saved.items() if k != "episodes"}
        config["resumes"] = list(config.get("resumes") or []) + [{
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "episodes_done": len(done),
            "workers": workers, "git_commit": _git_commit()}]
    write_json_atomic(out_dir / "config.json", {**config, "episodes": episodes})
    suite = config["suite"]

    first_of_cell: dict[report.RowKey, int] = {}
    for i, cfg in enumerate(configs):
        first_of_cell.setdefault(cell_key(cfg), i)
    keep = set(first_of_cell.values())
    logs: dict[report.RowKey, dict[str, np.ndarray]] = {}
    for key, i in first_of_cell.items():
        if i in done and (log := load_plot_log(out_dir / PLOT_LOG_DIR / f"{i}.npz")) is not None:
            logs[key] = log
    tasks = [(i, configs[i], i in keep, episode_fn) for i in remaining]

    from tqdm import tqdm

    records: list[dict[str, Any]] = sorted(done.values(), key=lambda r: r["index"])
    jsonl_path = out_dir / "episodes.jsonl"
    write_text_atomic(jsonl_path, "".join(json.dumps(r, allow_nan=False) + "\n" for r in records))
    metrics = report.build_metrics(suite, records, config, len(configs))
    write_json_atomic(out_dir / "metrics.json", metrics)
    bar = tqdm(total=len(configs), initial=len(records), desc=f"{suite} suite", unit="ep", disable=not progress)
    try:
        jsonl = open(jsonl_path, "a", encoding="utf-8")
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(jsonl_path)) from exc
    with jsonl, bar:
        for index, record, log in _iter_results(tasks, workers):
            key = report.row_key(record)
            plotted = None if log is None else report.plot_log(suite, key, log)
            if plotted is not None:  # before the record: a recorded episode has its plot log
                _write_plot_log(out_dir / PLOT_LOG_DIR / f"{index}.npz", plotted)
                logs[key] = plotted
            records.append(record)
            _append_record(jsonl, jsonl_path, record)
            metrics = report.build_metrics(suite, records, config, len(configs))
            write_json_atomic(out_dir / "metrics.json", metrics)
            bar.update(1)
            bar.set_postfix(failed=sum(1 for r in records if r["fell"]))
    if write_report:
        report.write_table_md(metrics, out_dir / "table.md")
        report.write_plots(metrics, logs, out_dir)
    return metrics


def load_records(out_dir: str | Path) -> list[dict[str, Any]]:
    """The records of `out_dir/episodes.jsonl` (a truncated last line, from a kill, is skipped);
    BenchOutputError naming the file if it is not UTF-8 text."""
    path = Path(out_dir) / "episodes.jsonl"
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise BenchOutputError(f"{path} is not a bench episodes.jsonl (not UTF-8 text: {exc.reason} at byte "
                               f"{exc.start})") from None
    records = []
    for line in text.splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict):
            records.append(record)
    return records
