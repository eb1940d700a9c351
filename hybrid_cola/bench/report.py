"""Benchmark aggregation and tables: episode records -> rows -> `metrics.json` and `table.md`
(the figures: `bench.plots`).

An *episode record* is the JSON-safe dict that `hybrid_cola.bench.runner` appends to
`episodes.jsonl` for every finished episode::

    {"index": int, "controller": str, "scenario": str, "object": str | None,
     "condition": str | None (the disturbance label; may be absent), "seed": int, "fell": bool, "failure_reason": str | None, "error": str | None,
     "sim_time_s": float, "wall_time_s": float, "metrics": {name: float | None}, ...}

`error` is set (and `fell` is True) when the episode function raised instead of returning.

Averaging rule: a metric's mean is over ALL episodes of a row that report a value for it,
fallen ones included -- the episode loop computes the metrics of a fallen episode on the part
before the fall. `None` values (e.g. partner force without an object, every metric of an
episode that raised) are left out; a metric no episode reports stays `None` (JSON null).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_cola.atomic_io import write_text_atomic
from hybrid_cola.bench.metrics import MOVE_SPEED_MPS, mean_ci95

# Episode metrics aggregated per row, in table order: (key, table header, decimals).
METRIC_COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("lin_vel_err_mps", "Lin. vel. err. (m/s)", 3),
    ("yaw_rate_err_radps", "Yaw rate err. (rad/s)", 3),
    ("height_err_m", "Height err. (m)", 3),
    ("partner_force_N", "Partner force (N)", 2),
    ("lin_vel_err_inst_mps", "Lin. vel. err. inst. (m/s)", 3),
    ("yaw_rate_err_inst_radps", "Yaw rate err. inst. (rad/s)", 3),
    ("steps", "Steps", 1),
    ("root_height_drift_m", "Root height drift (m)", 4),
    ("move_threshold_N", "Move threshold (N)", 1),
    ("root_height_drop_m", "Root height change (m)", 3),
    ("displacement_m", "Displacement along force (m)", 3),
    ("mean_speed_mps", "Mean speed under force (m/s)", 3),
    ("force_estimation_rms_N", "Force est. RMS (N)", 2),
    ("est_vel_rms_mps", "State est. vel. RMS (m/s)", 3),
    ("est_height_err_m", "State est. height RMS (m)", 4),
    ("contact_mismatch", "Contact mismatch", 3),
    ("touchdown_delay_s", "Touchdown delay (s)", 3),
    ("liftoff_delay_s", "Lift-off delay (s)", 3),
)
METRIC_KEYS: tuple[str, ...] = tuple(key for key, _, _ in METRIC_COLUMNS)
TABLE_III_KEYS: tuple[str, ...] = METRIC_KEYS[:4]
# The metric columns a suite's table always shows (default: Table III); OPTIONAL_KEYS are added
# when some row has a value.
SUITE_TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "force-ramp": ("move_threshold_N",),
    "vertical-force": ("root_height_drop_m",),
    "push": ("displacement_m", "mean_speed_mps"),
}
OPTIONAL_KEYS: tuple[str, ...] = ("lin_vel_err_inst_mps", "yaw_rate_err_inst_radps", "steps", "root_height_drift_m",
                                   "force_estimation_rms_N", "est_vel_rms_mps", "est_height_err_m", "contact_mismatch",
                                   "touchdown_delay_s", "liftoff_delay_s")
CI_SUFFIX = "_ci95"
MISSING = "–"
RowKey = tuple[str, str, "str | None", "str | None"]  # controller, scenario, object, condition
SUITE_NOTES: dict[str, str] = {
    "collab": "The partner leads; partner speed cycles 0.3 / 0.4 / 0.5 m/s over a cell's seeds; seeded domain randomisation.",
    "collab-test": "The collab cells on seeds nothing is tuned on (offset 1,000,000): the partner leads; partner speed "
                   "cycles 0.3 / 0.4 / 0.5 m/s over a cell's seeds; seeded domain randomisation.",
    "lead": "The robot leads: its goal is the scenario's motion, the partner is a compliant human (admittance, "
            "M 12-18 kg, D 50-70 N s/m per seed) that goes where the object pulls it; velocity errors against the goal; "
            "partner force = the force the partner receives.",
    "heldout": "Held-out episodes of the learning env's training distribution (Table II `random` partner in about half, "
               "every object, domain randomisation, 20 s): `bench.suites.heldout_episode_configs`.",
    "force-ramp": "Forward force on the palms ramped 0 -> 40 N over 10 s; move threshold = |force| when the "
                  f"gait-averaged base speed first exceeds {MOVE_SPEED_MPS} m/s (episodes that never moved left out).",
    "vertical-force": "Downward force on each palm; root height change = mean pelvis height over the last 2 s "
                      "minus its mean before the force (< 0: the pelvis went down).",
    "push": "The same forward force on the torso vs on the palms; displacement = horizontal pelvis displacement "
            "along the force from its onset to the end; mean speed = gait-averaged base speed while the force is on.",
}


def mean_ci95_or_none(samples: Iterable[float | None]) -> tuple[float | None, float | None]:
    """`hybrid_cola.bench.metrics.mean_ci95` of the finite values, with None for what is undefined.

    Args:
        samples: per-episode values; None and non-finite values are left out.

    Returns:
        (mean, 95 % CI half-width, Student t): (None, None) with no value, half-width None with one.
    """
    values = np.array([float(v) for v in samples if v is not None and math.isfinite(float(v))])
    if values.size == 0:
        return None, None
    mean, half_width = mean_ci95(values)
    return mean, (half_width if math.isfinite(half_width) else None)


def row_key(record: Mapping[str, Any]) -> RowKey:
    """The (controller, scenario, object, condition) cell an episode record belongs to."""
    return (record["controller"], record["scenario"], record["object"], record.get("condition"))


def realtime_factor(record: Mapping[str, Any]) -> float | None:
    """Simulated seconds per wall-clock second of one episode (None if it did not run)."""
    wall_s = record.get("wall_time_s") or 0.0
    if record.get("error") is not None or wall_s <= 0.0:
        return None
    return float(record["sim_time_s"]) / float(wall_s)


def _aggregate(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Counts, success rate, metric means with CI and mean realtime factor of some records."""
    n = len(records)
    errors = sum(1 for r in records if r.get("error") is not None)
    falls = sum(1 for r in records if r["fell"] and r.get("error") is None)
    out: dict[str, Any] = {
        "episodes": n,
        "falls": falls,
        "errors": errors,
        "success_rate": (n - falls - errors) / n if n else None,
    }
    for key in METRIC_KEYS:
        mean, ci = mean_ci95_or_none(r["metrics"].get(key) for r in records)
        out[key] = mean
        out[key + CI_SUFFIX] = ci
    out["realtime_factor"], _ = mean_ci95_or_none(realtime_factor(r) for r in records)
    return out


def aggregate_rows(records: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (controller, scenario, object, condition), ordered by the suite order (lowest index).

    Row fields: controller, scenario, object, condition (disturbance label or None), episodes, falls, errors, success_rate
    (episodes neither fallen nor raised / episodes), each metric of `METRIC_KEYS` (mean) and
    its `_ci95` half-width, realtime_factor (mean of sim time / wall time), seeds (sorted).
    """
    groups: dict[RowKey, list[Mapping[str, Any]]] = {}
    for record in sorted(records, key=lambda r: r["index"]):
        groups.setdefault(row_key(record), []).append(record)
    rows = []
    for (controller, scenario, obj, condition), group in groups.items():
        row = {"controller": controller, "scenario": scenario, "object": obj, "condition": condition}
        row.update(_aggregate(group))
        row["seeds"] = sorted(r["seed"] for r in group)
        rows.append(row)
    return rows


def summarize_controllers(records: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per controller, the row fields over all its episodes pooled.

    Pooling the episodes makes every mean the episodes-weighted mean of the row means.
    """
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for record in sorted(records, key=lambda r: r["index"]):
        groups.setdefault(record["controller"], []).append(record)
    return {controller: _aggregate(group) for controller, group in groups.items()}


def build_metrics(
    suite: str, records: Sequence[Mapping[str, Any]], config: Mapping[str, Any], episodes_total: int
) -> dict[str, Any]:
    """The `metrics.json` document: {"suite", "rows", "summary", "config", "progress"}."""
    return {
        "suite": suite,
        "rows": aggregate_rows(records),
        "summary": summarize_controllers(records),
        "config": dict(config),
        "progress": {"episodes_done": len(records), "episodes_total": int(episodes_total)},
    }


def format_value(mean: float | None, ci: float | None, decimals: int) -> str:
    """'0.123 ± 0.010', '0.123' without a CI, '–' without a value."""
    if mean is None:
        return MISSING
    text = f"{mean:.{decimals}f}"
    return text if ci is None else f"{text} ± {ci:.{decimals}f}"


def metric_columns(rows: Sequence[Mapping[str, Any]], suite: str | None = None) -> list[tuple[str, str, int]]:
    """The suite's metric columns (`SUITE_TABLE_KEYS`, default Table III), plus the `OPTIONAL_KEYS`
    columns (drift, force estimation RMS) some row has a value for."""
    always = SUITE_TABLE_KEYS.get(suite, TABLE_III_KEYS)
    return [c for c in METRIC_COLUMNS
            if c[0] in always or (c[0] in OPTIONAL_KEYS and any(r.get(c[0]) is not None for r in rows))]


def _markdown_table(header: list[str], body: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    return lines


def _stat_cells(stats: Mapping[str, Any], columns: list[tuple[str, str, int]]) -> list[str]:
    success = f"{stats['episodes'] - stats['falls'] - stats['errors']}/{stats['episodes']}"
    if stats.get("success_rate") is not None:
        success += f" ({100.0 * stats['success_rate']:.0f} %)"
    cells = [success]
    cells += [format_value(stats[key], stats[key + CI_SUFFIX], dec) for key, _, dec in columns]
    cells.append(format_value(stats.get("realtime_factor"), None, 2))
    return cells


def format_table_md(metrics: Mapping[str, Any]) -> str:
    """Markdown like the paper's Table III: one line per row, then one per controller.

    Values are 'mean ± 95 % CI half-width' over episodes; success counts episodes that neither
    fell nor raised; RTF is the mean realtime factor.
    """
    rows = metrics["rows"]
    columns = metric_columns(rows, metrics.get("suite"))
    with_condition = any(r.get("condition") for r in rows)
    stat_header = ["Success"] + [header for _, header, _ in columns] + ["RTF"]
    lines = [f"# hybrid-cola benchmark: {metrics['suite']} suite", ""]
    progress = metrics.get("progress")
    if progress and progress["episodes_done"] != progress["episodes_total"]:
        lines += [f"Partial: {progress['episodes_done']} of {progress['episodes_total']} episodes finished.", ""]
    body = [
        [r["controller"], r["scenario"], r["object"] or "none"] + ([r.get("condition") or "none"] if with_condition else [])
        + _stat_cells(r, columns) for r in rows
    ]
    key_header = ["Controller", "Scenario", "Object"] + (["Disturbance"] if with_condition else [])
    lines += _markdown_table(key_header + stat_header, body)
    summary = metrics.get("summary") or {}
    if summary:
        lines += ["", "## Per controller (all episodes pooled)", ""]
        body = [[name] + _stat_cells(stats, columns) for name, stats in summary.items()]
        lines += _markdown_table(["Controller"] + stat_header, body)
    lines += ["", "Values: mean ± 95 % CI half-width (Student t) over episodes, fallen episodes "
              "included up to the fall; – = not applicable."]
    if metrics.get("suite") in SUITE_NOTES:
        lines += ["", SUITE_NOTES[metrics["suite"]]]
    return "\n".join(lines) + "\n"


def write_table_md(metrics: Mapping[str, Any], path: str | Path) -> Path:
    """Write `format_table_md(metrics)` to `path` atomically (`atomic_io`) and return the path."""
    return write_text_atomic(path, format_table_md(metrics))
