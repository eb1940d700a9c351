"""Benchmark figures (PNG, matplotlib Agg): metric bars, velocity tracking, root height and the
disturbance suites' curves, from the `metrics.json` rows and one log per cell (`plot_log`)."""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_cola.atomic_io import atomic_open
from hybrid_cola.bench.metrics import MOVE_SPEED_MPS
from hybrid_cola.bench.report import CI_SUFFIX, RowKey, metric_columns, row_key

# (commanded, measured) velocity log keys, same frame in each pair, (T, 2); first found is plotted.
VELOCITY_PLOT_PAIRS: tuple[tuple[str, str], ...] = (
    ("vel_cmd_heading_mps", "vel_robot_heading_mps"),
    ("vel_ref_xy_world_mps", "vel_robot_xy_world_mps"),
)


def _save_figure(plt, fig, path: Path) -> Path:
    """Save `fig` as PNG to `path` atomically (`atomic_io.atomic_open`) and close it, also on error."""
    try:
        with atomic_open(path, "wb") as f:
            fig.savefig(f, format="png", dpi=100)
    finally:
        plt.close(fig)
    return path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _cell_label(scenario: str, obj: str | None, condition: str | None) -> str:
    """x tick label of a cell: 'scenario / object', or the (wrapped) disturbance label."""
    if condition:
        return textwrap.fill(condition, 22)
    return f"{scenario}\n{obj or 'none'}"


def _plot_metric_bars(plt, rows: Sequence[Mapping[str, Any]], path: Path, suite: str | None = None) -> Path | None:
    """Grouped bars: one panel per table metric with a value, x = cell, one bar per controller."""
    keys = [key for key, _, _ in metric_columns(rows, suite) if any(r.get(key) is not None for r in rows)]
    if not keys:
        return None
    cells = list(dict.fromkeys((r["scenario"], r["object"], r.get("condition")) for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    by_key = {row_key(r): r for r in rows}
    width = 0.8 / len(controllers)
    fig, axes = plt.subplots(len(keys), 1, figsize=(max(6.0, 1.2 * len(cells) + 2.0), 2.6 * len(keys)), squeeze=False)
    x = np.arange(len(cells))
    for ax, key in zip(axes[:, 0], keys):
        for i, controller in enumerate(controllers):
            rs = [by_key.get((controller, *cell)) for cell in cells]
            means = [np.nan if r is None or r[key] is None else r[key] for r in rs]
            cis = [0.0 if r is None or r[key + CI_SUFFIX] is None else r[key + CI_SUFFIX] for r in rs]
            ax.bar(x + (i - (len(controllers) - 1) / 2) * width, means, width, yerr=cis, capsize=3, label=controller)
        ax.set_ylabel(key)
        ax.set_xticks(x, [_cell_label(*cell) for cell in cells])
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(loc="best")
    axes[0, 0].set_title("mean ± 95 % CI over episodes")
    fig.tight_layout()
    return _save_figure(plt, fig, path)


def _velocity_pair(log: Mapping[str, Any]) -> tuple[str, str] | None:
    """The first (commanded, measured) key pair of `VELOCITY_PLOT_PAIRS` that `log` holds."""
    return next(((cmd, meas) for cmd, meas in VELOCITY_PLOT_PAIRS if cmd in log and meas in log), None)


def _first_column(values: Any) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    return a[:, 0] if a.ndim == 2 else a


def _plot_velocity_tracking(plt, logs: Mapping[RowKey, Mapping[str, Any]], path: Path) -> Path | None:
    """Commanded vs measured forward velocity over time, one panel per logged cell."""
    panels = [(key, log, *_velocity_pair(log)) for key, log in logs.items() if "t_s" in log and _velocity_pair(log)]
    if not panels:
        return None
    fig, axes = plt.subplots(len(panels), 1, figsize=(8.0, 2.6 * len(panels)), squeeze=False)
    for ax, ((controller, scenario, obj, *_), log, cmd, meas) in zip(axes[:, 0], panels):
        t_s = np.asarray(log["t_s"], dtype=float)
        ax.plot(t_s, _first_column(log[cmd]), label=f"commanded ({cmd}[:, 0])")
        ax.plot(t_s, _first_column(log[meas]), label=f"measured ({meas}[:, 0])", alpha=0.8)
        ax.set_title(f"{controller} / {scenario} / {obj or 'none'}: commanded vs measured velocity x")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("v_x (m/s)")
        ax.legend(loc="best")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save_figure(plt, fig, path)


def _plot_root_height(plt, logs: Mapping[RowKey, Mapping[str, Any]], path: Path) -> Path | None:
    """Root (pelvis) height over time of the `stand` episodes with an object (the desk-holding drift check)."""
    panels = [(k, log) for k, log in logs.items()
              if k[1] == "stand" and k[2] is not None and "t_s" in log and "root_height_m" in log]
    if not panels:
        return None
    fig, ax = plt.subplots(figsize=(8.0, 3.0))
    for (controller, _, obj, *_), log in panels:
        t_s = np.asarray(log["t_s"], dtype=float)
        ax.plot(t_s, _first_column(log["root_height_m"]), label=f"{controller} / {obj or 'none'}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("root height (m)")
    ax.set_title("stand: root height drift")
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save_figure(plt, fig, path)


def _force_on(log: Mapping[str, Any]) -> np.ndarray | None:
    if "force_disturbance_world_N" not in log:
        return None
    force = np.asarray(log["force_disturbance_world_N"], dtype=float).reshape(len(log["force_disturbance_world_N"]), -1)
    return np.linalg.norm(force, axis=1)


def speed_vs_force(log: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """(|force| N, gait-averaged base speed m/s) over the samples with the force on (force-ramp curve)."""
    magnitude_N = _force_on(log)
    if magnitude_N is None or "base_speed_mps" not in log or not np.any(magnitude_N > 0):
        return None
    on = magnitude_N > 0
    return magnitude_N[on], np.asarray(log["base_speed_mps"], dtype=float)[on]


def root_height_over_time(log: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """(t s, pelvis height m) (vertical-force curve)."""
    if "t_s" not in log or "root_height_m" not in log:
        return None
    return np.asarray(log["t_s"], dtype=float), _first_column(log["root_height_m"])


def displacement_over_time(log: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """(t s, horizontal pelvis displacement along the force since its onset, m) (push curve)."""
    magnitude_N = _force_on(log)
    if magnitude_N is None or "t_s" not in log or "base_pos_world_m" not in log or not np.any(magnitude_N > 0):
        return None
    on = magnitude_N > 0
    direction = np.asarray(log["force_disturbance_world_N"], dtype=float)[on, :2].sum(axis=0)
    if np.linalg.norm(direction) < 1e-9:
        return None
    pos_xy = np.asarray(log["base_pos_world_m"], dtype=float)[:, :2]
    along_m = (pos_xy - pos_xy[np.argmax(on)]) @ (direction / np.linalg.norm(direction))
    return np.asarray(log["t_s"], dtype=float), along_m


# suite -> (file name, curve of a log, x label, y label, title, horizontal reference line or None)
SUITE_CURVES = {
    "force-ramp": ("force_ramp.png", speed_vs_force, "disturbance force on the palms (N)",
                   "base speed, gait-averaged (m/s)", "force ramp: base speed vs force", MOVE_SPEED_MPS),
    "vertical-force": ("vertical_force.png", root_height_over_time, "t (s)", "pelvis height (m)",
                       "downward force on the palms: pelvis height", None),
    "push": ("push.png", displacement_over_time, "t (s)", "pelvis displacement along the force (m)",
             "push on the torso vs on the palms", None),
}

# The log keys each SUITE_CURVES curve reads.
CURVE_LOG_KEYS: dict[str, tuple[str, ...]] = {
    "force-ramp": ("force_disturbance_world_N", "base_speed_mps"),
    "vertical-force": ("t_s", "root_height_m"),
    "push": ("t_s", "force_disturbance_world_N", "base_pos_world_m"),
}
# Every figure `write_plots` may write.
PLOT_FILES: tuple[str, ...] = ("metrics_bars.png", "velocity_tracking.png", "root_height.png") + tuple(
    curve[0] for curve in SUITE_CURVES.values())


def plot_log(suite: str | None, key: RowKey, log: Mapping[str, Any]) -> dict[str, np.ndarray] | None:
    """The part of one cell's log that `write_plots` draws for `suite`; None when it draws none.

    Args:
        suite: the suite name (metrics["suite"]).
        key: the cell's (controller, scenario, object, condition).
        log: the episode log, name -> array with time along axis 0.

    Returns:
        The numeric arrays among: the velocity pair and t_s (walk), t_s and root_height_m (`stand`
        with an object), the suite's `CURVE_LOG_KEYS`; None if there is none.
    """
    keys: set[str] = set()
    if suite in ("walk", "walk-wide") and "t_s" in log and (pair := _velocity_pair(log)):
        keys |= {"t_s", *pair}
    if key[1] == "stand" and key[2] is not None:
        keys |= {"t_s", "root_height_m"}
    keys |= set(CURVE_LOG_KEYS.get(suite, ()))
    arrays = {k: np.asarray(log[k]) for k in sorted(keys) if k in log}
    kept = {k: a for k, a in arrays.items() if a.dtype.kind in "biuf"}
    return kept or None


def _plot_curves(plt, logs: Mapping[RowKey, Mapping[str, Any]], path: Path, curve, xlabel: str, ylabel: str,
                 title: str, hline: float | None) -> Path | None:
    """One line per logged cell: `curve(log)` -> (x, y) (cells where it is None are skipped)."""
    lines = [(key, xy) for key, log in logs.items() if (xy := curve(log)) is not None]
    if not lines:
        return None
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    for (controller, _, _, condition), (x, y) in lines:
        ax.plot(x, y, label=f"{controller}" + (f" / {condition}" if condition else ""))
    if hline is not None:
        ax.axhline(hline, color="k", linestyle="--", linewidth=0.8, label=f"{hline:g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save_figure(plt, fig, path)


def write_plots(
    metrics: Mapping[str, Any], episode_logs: Mapping[RowKey, Mapping[str, Any]], out_dir: str | Path
) -> list[Path]:
    """Write the benchmark figures (PNG, matplotlib Agg) into `out_dir`; return the written paths.

    - `metrics_bars.png`: per metric, bars per controller and cell with 95 % CI error bars.
    - `velocity_tracking.png` (walk suite): commanded vs measured vx over time from the logs
      that have `t_s` and a key pair of `VELOCITY_PLOT_PAIRS` (column 0 = x); skipped otherwise.
    - `root_height.png`: root height over time of `stand` episodes with an object whose log has
      `root_height_m` (the desk drift check).
    - disturbance suites (`SUITE_CURVES`): `force_ramp.png` base speed vs force,
      `vertical_force.png` pelvis height over time, `push.png` displacement along the force over
      time; one line per logged (controller, disturbance) cell.

    Args:
        metrics: the `metrics.json` document (`build_metrics`).
        episode_logs: (controller, scenario, object, condition) -> one episode's log (name -> array, time
            along axis 0), typically the first episode of each cell.
        out_dir: existing or new folder.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plt = _pyplot()
    suite = metrics.get("suite")
    written = [_plot_metric_bars(plt, metrics["rows"], out_dir / "metrics_bars.png", suite)]
    if suite in ("walk", "walk-wide"):
        written.append(_plot_velocity_tracking(plt, episode_logs, out_dir / "velocity_tracking.png"))
    written.append(_plot_root_height(plt, episode_logs, out_dir / "root_height.png"))
    if suite in SUITE_CURVES:
        name, curve, xlabel, ylabel, title, hline = SUITE_CURVES[suite]
        written.append(_plot_curves(plt, episode_logs, out_dir / name, curve, xlabel, ylabel, title, hline))
    return [p for p in written if p is not None]
