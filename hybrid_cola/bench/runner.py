"""Benchmark suites and their runner (orchestration only).

`make_suite` expands a suite name into `EpisodeConfig`s; `run_suite` runs them in worker
processes and keeps `out_dir` up to date after EVERY finished episode, so that a killed run
keeps what finished:

- `config.json`    written at the start: resolved suite config, every episode config, versions.
- `episodes.jsonl` one record per finished episode (appended, flushed and fsync'ed).
- `metrics.json`   rows + per-controller summary (`hybrid_cola.bench.report.build_metrics`),
                   rewritten atomically (tmp file + os.replace).
- `table.md`, `metrics_bars.png`, ... at the end (`hybrid_cola.bench.report`).

The episode loop (`hybrid_cola.sim.episode`) is imported lazily, only when a suite is built or
run with the default episode function.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import json
import math
import multiprocessing
import os
import platform
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_cola.bench import report
from hybrid_cola.robots.g1 import RobotDescriptionError

SUITES = ("walk", "carry")
# The walk suite's scenario: no object, the seeded random goal-command schedule
# (`hybrid_cola.sim.scenarios.make_command_schedule`), accepted by EpisodeConfig besides SCENARIOS.
WALK_SCENARIO = "walk"
CARRY_OBJECTS = ("box", "rod")
CARRY_SCENARIOS = ("straight", "turn", "backward", "squat")
CARRY_SPEEDS_MPS = (0.2, 0.3, 0.4)  # partner speed of episode k of a cell: CARRY_SPEEDS_MPS[k % 3]
# Desk-holding drift check of the carry suite: one `stand` episode per controller.
DESK_OBJECT = "desk"
DESK_SCENARIO = "stand"
DESK_DURATION_S = 60.0
# Root height drift: windows of DRIFT_WINDOW_S, the first one starting DRIFT_SETTLE_S after t = 0
# (as EpisodeResult.extras["root_height_drift_m"] of hybrid_cola.sim.episode).
DRIFT_SETTLE_S = 1.0
DRIFT_WINDOW_S = 1.0
# Logs sent back from workers for the plots are decimated to at most this many samples.
MAX_LOG_SAMPLES = 2000
# Exceptions that abort the whole suite instead of being recorded as a failed episode.
FATAL_EXCEPTIONS: tuple[type[BaseException], ...] = (RobotDescriptionError,)
THREAD_ENV_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
EpisodeFn = Callable[[Any], Any]


@dataclass(frozen=True)
class SuiteSpec:
    """A benchmark suite: which episodes to run.

    name: "walk" (no object, `WALK_SCENARIO`, seeds seed, seed + 1, ... per controller) or
        "carry" (objects `CARRY_OBJECTS` x scenarios `CARRY_SCENARIOS`, `episodes` seeds per
        cell, plus one `DESK_SCENARIO` episode with the `DESK_OBJECT` of `desk_duration_s`).
    controllers: controller names, each gets every episode (same seeds: paired comparison).
    episodes: episodes (seeds) per controller (walk) or per cell (carry), >= 1.
    seed: first seed.
    duration_s: episode length (s), > 0.
    desk_duration_s: length of the carry suite's desk-holding episode (s), > 0.
    """

    name: str
    controllers: tuple[str, ...] = ("wbc",)
    episodes: int = 1
    seed: int = 0
    duration_s: float = 20.0
    desk_duration_s: float = DESK_DURATION_S

    def __post_init__(self) -> None:
        if self.name not in SUITES:
            raise ValueError(f"suite: unknown suite {self.name!r}; choose from {', '.join(SUITES)}")
        if isinstance(self.controllers, str) or not self.controllers:
            raise ValueError(f"controllers: need a non-empty tuple of names, got {self.controllers!r}")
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

    def episode_cells(self) -> list[tuple[str, str | None, float]]:
        """(scenario, object, duration_s) of each cell, in suite order (same for every controller)."""
        if self.name == "walk":
            return [(WALK_SCENARIO, None, self.duration_s)]
        return [(s, o, self.duration_s) for o in CARRY_OBJECTS for s in CARRY_SCENARIOS]

    def episode_configs(self, config_cls: type | None = None) -> list[Any]:
        """All episode configs, controller by controller, cell by cell, seed by seed.

        Seeds: cell c (suite order), episode k -> seed + c * episodes + k, so every cell has its
        own seeds and all controllers share them; the desk episode gets the next unused seed.
        Carry episodes cycle the partner speed through CARRY_SPEEDS_MPS (0.2, 0.3, 0.4 m/s) and use
        the seeded domain randomisation of EpisodeConfig (friction, object mass, partner gains).
        """
        config_cls = config_cls or _episode_module().EpisodeConfig
        cells = self.episode_cells()
        configs = []
        for controller in self.controllers:
            for c, (scenario, obj, duration_s) in enumerate(cells):
                for k in range(self.episodes):
                    extra = ({"speed_mps": CARRY_SPEEDS_MPS[k % len(CARRY_SPEEDS_MPS)], "randomize": True}
                             if self.name == "carry" else {})
                    configs.append(config_cls(
                        controller=controller, scenario=scenario, object=obj,
                        seed=self.seed + c * self.episodes + k, duration_s=duration_s, suite=self.name, **extra,
                    ))
            if self.name == "carry":
                configs.append(config_cls(
                    controller=controller, scenario=DESK_SCENARIO, object=DESK_OBJECT,
                    seed=self.seed + len(cells) * self.episodes, duration_s=self.desk_duration_s, suite=self.name,
                ))
        return configs


def make_suite(name: str, controllers: Sequence[str], episodes: int, seed: int, duration_s: float) -> list[Any]:
    """The `EpisodeConfig`s of suite `name` (see `SuiteSpec`). Raises ValueError on bad input."""
    return SuiteSpec(name, tuple(controllers), episodes, seed, duration_s).episode_configs()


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

    `DESK_SCENARIO` episodes get metrics["root_height_drift_m"]: the result's
    extras["root_height_drift_m"] when it has one, else `root_height_drift_m` of its log.
    """
    record = {
        "index": int(index),
        "controller": cfg.controller,
        "scenario": cfg.scenario,
        "object": cfg.object,
        "seed": int(cfg.seed),
        "config": _config_dict(cfg),
    }
    if result is None:
        record.update(fell=True, failure_reason=f"episode raised {error}", error=error,
                      error_traceback=error_traceback, sim_time_s=0.0, wall_time_s=0.0, metrics={}, extras={})
        return record
    metrics = dict(result.metrics)
    extras = dict(getattr(result, "extras", None) or {})
    if cfg.scenario == DESK_SCENARIO:
        drift_m = extras.get("root_height_drift_m")
        metrics["root_height_drift_m"] = drift_m if drift_m is not None else _log_drift_m(result.log or {})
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


@contextlib.contextmanager
def _single_threaded_env() -> Iterator[None]:
    """Set the BLAS/OpenMP thread variables to 1 while worker processes are spawned."""
    saved = {var: os.environ.get(var) for var in THREAD_ENV_VARS}
    os.environ.update({var: "1" for var in THREAD_ENV_VARS})
    try:
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def _iter_results(tasks: list[tuple], workers: int) -> Iterator[tuple[int, dict[str, Any], dict | None]]:
    """Results in completion order: in-process for workers == 1, else a spawn pool."""
    if workers == 1:
        for task in tasks:
            yield _run_task(task)
        return
    with _single_threaded_env():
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


def resolved_config(configs: Sequence[Any], workers: int, spec: SuiteSpec | None = None) -> dict[str, Any]:
    """What `config.json` holds (without the episode list, this is metrics.json's "config")."""
    return {
        "suite": spec.name if spec else configs[0].suite,
        "spec": _jsonable(dataclasses.asdict(spec)) if spec else None,
        "seed": spec.seed if spec else min(int(c.seed) for c in configs),
        "episodes_total": len(configs),
        "workers": workers,
        "versions": _package_versions(),
        "git_commit": _git_commit(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_json_atomic(path: Path, document: Any) -> None:
    """Write JSON to `path` via a temporary file in the same folder and os.replace."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(document, f, indent=1, allow_nan=False)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def resolve_workers(workers: int | None, n_episodes: int) -> int:
    """`workers` (default os.cpu_count()), capped at the number of episodes; >= 1."""
    if workers is None:
        workers = os.cpu_count() or 1
    if not _is_int(workers) or workers < 1:
        raise ValueError(f"workers: must be an integer >= 1, got {workers!r}")
    return max(1, min(int(workers), n_episodes))


def run_suite(
    configs: Sequence[Any],
    out_dir: str | Path,
    workers: int | None = None,
    episode_fn: EpisodeFn | None = None,
    *,
    spec: SuiteSpec | None = None,
    progress: bool = True,
    write_report: bool = True,
) -> dict[str, Any]:
    """Run every episode config and write the results to `out_dir` (see the module docstring).

    Args:
        configs: episode configs (`make_suite`); dataclasses with controller, scenario, object,
            seed, suite fields.
        out_dir: output folder (created; an existing episodes.jsonl is replaced).
        workers: processes (default os.cpu_count()); 1 runs in this process, more use a
            `spawn` multiprocessing pool with single-threaded BLAS/OpenMP and imap_unordered.
        episode_fn: cfg -> EpisodeResult, picklable (module level) when workers > 1; default
            `hybrid_cola.sim.episode.run_episode`. An episode that raises is recorded as a
            failure with its exception text and the suite goes on, except for
            `FATAL_EXCEPTIONS` (missing robot description), which abort it.
        spec: the suite spec, recorded in config.json.
        progress: show a tqdm progress bar on stderr.
        write_report: write table.md and the plots at the end.

    Returns:
        The metrics.json document ({"suite", "rows", "summary", "config", "progress"}).
    """
    configs = list(configs)
    if not configs:
        raise ValueError("configs: no episodes to run")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    episode_fn = episode_fn or _episode_module().run_episode
    workers = resolve_workers(workers, len(configs))
    config = resolved_config(configs, workers, spec)
    write_json_atomic(out_dir / "config.json", {**config, "episodes": [_config_dict(c) for c in configs]})

    first_of_cell: dict[report.RowKey, int] = {}
    for i, cfg in enumerate(configs):
        first_of_cell.setdefault((cfg.controller, cfg.scenario, cfg.object), i)
    keep = set(first_of_cell.values())
    tasks = [(i, cfg, i in keep, episode_fn) for i, cfg in enumerate(configs)]

    from tqdm import tqdm

    records: list[dict[str, Any]] = []
    logs: dict[report.RowKey, dict[str, np.ndarray]] = {}
    metrics = report.build_metrics(config["suite"], records, config, len(configs))
    write_json_atomic(out_dir / "metrics.json", metrics)
    bar = tqdm(total=len(configs), desc=f"{config['suite']} suite", unit="ep", disable=not progress)
    with open(out_dir / "episodes.jsonl", "w", encoding="utf-8") as jsonl, bar:
        for index, record, log in _iter_results(tasks, workers):
            records.append(record)
            jsonl.write(json.dumps(record, allow_nan=False) + "\n")
            jsonl.flush()
            os.fsync(jsonl.fileno())
            if log is not None:
                logs[report.row_key(record)] = log
            metrics = report.build_metrics(config["suite"], records, config, len(configs))
            write_json_atomic(out_dir / "metrics.json", metrics)
            bar.update(1)
            bar.set_postfix(failed=sum(1 for r in records if r["fell"]))
    if write_report:
        report.write_table_md(metrics, out_dir / "table.md")
        report.write_plots(metrics, logs, out_dir)
    return metrics


def load_records(out_dir: str | Path) -> list[dict[str, Any]]:
    """The records of `out_dir/episodes.jsonl` (a truncated last line, from a kill, is skipped)."""
    records = []
    for line in (Path(out_dir) / "episodes.jsonl").read_text(encoding="utf-8").splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return records
