"""Episode records: the JSON line `episodes.jsonl` holds per episode, and the files that keep them.

A record holds the episode's config, outcome, Table III metrics, the suite metrics of its log
(`bench.metrics.suite_episode_metrics`) and its extras; every value plain JSON (NaN / inf -> None).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_cola.atomic_io import atomic_open
from hybrid_cola.bench import report
from hybrid_cola.bench.metrics import log_drift_m, suite_episode_metrics
from hybrid_cola.bench.suites import DESK_SCENARIO
from hybrid_cola.types import LOG_DT_S
from hybrid_cola.validation import is_int

# Logs sent back from workers for the plots are decimated to at most this many samples.
MAX_LOG_SAMPLES = 2000
# The folder of out_dir that holds the plotted part of the first episode log of each cell.
PLOT_LOG_DIR = "plot_logs"


class BenchOutputError(ValueError):
    """An output folder that cannot be used as asked (results there without resume / force, a
    resume whose episodes differ from the saved ones); the message names the folder or file."""


def condition_label(cfg: Any) -> str | None:
    """The row label of an episode's disturbance (`ForceDisturbance.label`), None without one."""
    disturbance = getattr(cfg, "disturbance", None)
    return None if disturbance is None else disturbance.label


def cell_key(cfg: Any) -> report.RowKey:
    """The (controller, scenario, object, condition) row an episode config belongs to."""
    return (cfg.controller, cfg.scenario, cfg.object, condition_label(cfg))


def jsonable(value: Any) -> Any:
    """Plain JSON types; NaN / inf -> None; numpy scalars and arrays -> numbers and lists."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if is_int(value):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def config_dict(cfg: Any) -> dict[str, Any]:
    return jsonable(dataclasses.asdict(cfg))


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
        "config": config_dict(cfg),
    }
    if result is None:
        record.update(fell=True, failure_reason=f"episode raised {error}", error=error,
                      error_traceback=error_traceback, sim_time_s=0.0, wall_time_s=0.0, metrics={}, extras={})
        return record
    metrics = dict(result.metrics)
    extras = dict(getattr(result, "extras", None) or {})
    if cfg.scenario == DESK_SCENARIO and cfg.object is not None:
        drift_m = extras.get("root_height_drift_m")
        metrics["root_height_drift_m"] = (drift_m if drift_m is not None
                                         else log_drift_m(result.log or {}, getattr(cfg, "log_dt_s", LOG_DT_S)))
    metrics.update(suite_episode_metrics(result.log or {}))
    record.update(
        fell=bool(result.fell), failure_reason=result.failure_reason, error=None,
        sim_time_s=float(result.sim_time_s), wall_time_s=float(result.wall_time_s),
        metrics=jsonable(metrics), extras=jsonable(extras),
    )
    return record


def decimate_log(log: Mapping[str, Any], max_samples: int = MAX_LOG_SAMPLES) -> dict[str, np.ndarray]:
    """Every k-th sample of the arrays that share `t_s`'s length, so that T <= max_samples."""
    arrays = {k: np.asarray(v) for k, v in log.items()}
    n = len(arrays["t_s"]) if "t_s" in arrays else 0
    stride = max(1, math.ceil(n / max_samples))
    return {k: (a[::stride] if a.ndim >= 1 and len(a) == n else a) for k, a in arrays.items()}


def write_plot_log(path: Path, log: Mapping[str, np.ndarray]) -> None:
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


def append_record(jsonl: Any, path: Path, record: Mapping[str, Any]) -> None:
    """Append one JSON line to the open episodes.jsonl, flushed and fsync'ed (OSError names `path`)."""
    try:
        jsonl.write(json.dumps(record, allow_nan=False) + "\n")
        jsonl.flush()
        os.fsync(jsonl.fileno())
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc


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
