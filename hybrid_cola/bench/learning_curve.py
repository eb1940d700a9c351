"""Learning curves of a training run: its per-iteration training statistics (the TensorBoard events
of the run folder) and the scores of its kept policy files (`policies/policy_<iteration>.pt`) on one
fixed evaluation set (a suite's episodes, the same for every policy), as CSV and PNG.

`score_policies` runs the suite once per policy file, each into `out_dir/policy_<iteration>/` with
the bench runner (so a killed scoring keeps every finished episode and `resume` continues it);
`write_learning_curves` writes `learning_curve.csv` (one row per scored iteration) and
`learning_curve.png`: mean training return and episode length (policy steps) per iteration, falls
in training (share of the episodes that ended), and success and partner force (mean, 95 % CI) on
the evaluation set.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybrid_cola.atomic_io import write_text_atomic
from hybrid_cola.bench.plots import _pyplot, _save_figure
from hybrid_cola.bench.records import BenchOutputError, load_records
from hybrid_cola.bench.runner import run_suite
from hybrid_cola.bench.suites import SuiteSpec

__all__ = ["policy_files", "training_scalars", "score_policies", "write_learning_curves", "TRAINING_TAGS"]

POLICY_RE = re.compile(r"^policy_(\d+)\.pt$")
# TensorBoard tag -> column of the training curve
TRAINING_TAGS = {"Train/mean_reward": "mean_reward", "Train/mean_episode_length": "mean_episode_length",
                 "/episode/fell": "train_fell", "/episode/partner_force_N": "train_partner_force_N",
                 "Curriculum/level": "curriculum_level"}
CSV_COLUMNS = ("iteration", "success", "episodes", "partner_force_N", "partner_force_ci95_N", "lin_vel_err_mps")


def policy_files(run_dir: str | Path) -> list[tuple[int, Path]]:
    """(iteration, path) of every `policies/policy_<iteration>.pt` of a run folder, oldest first."""
    folder = Path(run_dir) / "policies"
    if not folder.is_dir():
        return []
    return sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := POLICY_RE.match(p.name)))


def training_scalars(run_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """Column of TRAINING_TAGS -> [(iteration, value)] from the run folder's TensorBoard events,
    iterations ascending; an iteration logged twice (a resumed run redoes the iterations after its
    checkpoint) keeps its last value."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags().get("scalars", []))
    out = {}
    for tag, column in TRAINING_TAGS.items():
        if tag in tags:
            by_step = {int(e.step): float(e.value) for e in acc.Scalars(tag)}
            out[column] = sorted(by_step.items())
    return out


def score_policies(run_dir: str | Path, out_dir: str | Path, spec: SuiteSpec, *, workers: int | None = None,
                   resume: bool = False, progress: bool = False) -> dict[int, dict[str, Any]]:
    """Score every kept policy file of `run_dir` on `spec`'s episodes (its controller must be a
    learned one, run with the policy file): iteration -> the controller's summary
    (`report.summarize_controllers`: episodes, success_rate, each metric's mean and `_ci95`).

    A policy whose folder holds a finished scoring is not run again; resume: continue a partial one
    (else BenchOutputError naming the folder, as `bench` does)."""
    from dataclasses import replace

    from hybrid_cola.bench.report import summarize_controllers

    if len(spec.controllers) != 1:
        raise ValueError(f"learning curve: score one controller, got {', '.join(spec.controllers) or 'none'}")
    controller = spec.controllers[0]
    files = policy_files(run_dir)
    if not files:
        raise ValueError(f"learning curve: {Path(run_dir) / 'policies'} holds no policy_<iteration>.pt")
    out_dir = Path(out_dir)
    scores = {}
    for iteration, path in files:
        folder = out_dir / f"policy_{iteration:06d}"
        configs = replace(spec, policy_files=((controller, str(path.resolve())),)).episode_configs()
        records = load_records(folder) if (folder / "episodes.jsonl").is_file() else []
        if len(records) < len(configs):
            run_suite(configs, folder, workers=workers, spec=spec, progress=progress, write_report=False,
                      resume=resume or bool(records))
            records = load_records(folder)
        scores[iteration] = summarize_controllers(records)[controller]
    return scores


FALLS_WINDOW = 20  # iterations of the running mean of the training falls (a few episodes end per iteration)


def _mean_per_iteration(points: Sequence[tuple[int, float]]) -> tuple[list[int], list[float]]:
    return [p[0] for p in points], [p[1] for p in points]


def running_mean(values: Sequence[float], window: int) -> list[float]:
    """Mean of each value and the window - 1 before it (fewer at the start)."""
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v
        if i >= window:
            total -= values[i - window]
        out.append(total / min(i + 1, window))
    return out


def write_learning_curves(run_dir: str | Path, scores: dict[int, dict[str, Any]], out_dir: str | Path) -> dict[str, Path]:
    """`learning_curve.csv` (CSV_COLUMNS, one row per scored iteration) and `learning_curve.png`
    (the module docstring's four panels) in out_dir; their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for iteration in sorted(scores):
        s = scores[iteration]
        rows.append({"iteration": iteration, "success": s.get("success_rate"), "episodes": s.get("episodes"),
                     "partner_force_N": s.get("partner_force_N"), "partner_force_ci95_N": s.get("partner_force_N_ci95"),
                     "lin_vel_err_mps": s.get("lin_vel_err_mps")})
    lines = [",".join(CSV_COLUMNS)] + [",".join("" if r[c] is None else f"{r[c]:.6g}" for c in CSV_COLUMNS) for r in rows]
    csv_path = write_text_atomic(out_dir / "learning_curve.csv", "\n".join(lines) + "\n")
    train = training_scalars(run_dir)
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    panels = ((axes[0, 0], "mean_reward", "training return (noisy actions)"),
              (axes[0, 1], "mean_episode_length", "training episode length (policy steps)"))
    for ax, column, title in panels:
        if column in train:
            ax.plot(*_mean_per_iteration(train[column]), lw=0.8)
        ax.set_title(title, fontsize=9)
    ax = axes[1, 0]
    ax.set_title(f"training: falls (share of ended episodes, mean of {FALLS_WINDOW} iterations)", fontsize=9)
    if "train_fell" in train:
        its, fell = _mean_per_iteration(train["train_fell"])
        ax.plot(its, running_mean(fell, FALLS_WINDOW), lw=1.0, label="falls")
    if "curriculum_level" in train:
        ax.plot(*_mean_per_iteration(train["curriculum_level"]), lw=1.2, drawstyle="steps-post", label="curriculum level")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8, loc="upper right")
    its = [r["iteration"] for r in rows]

    def column(name: str) -> list[float]:  # undefined values (an episode without metrics) as gaps
        return [float("nan") if r[name] is None else r[name] for r in rows]

    ax = axes[1, 1]
    ax.errorbar(its, column("partner_force_N"), yerr=[0.0 if v != v else v for v in column("partner_force_ci95_N")],
                marker="o", ms=3, lw=1, color="C3", label="partner force (N)")
    ax.set_ylabel("partner force (N)", fontsize=8)
    twin = ax.twinx()
    twin.plot(its, column("success"), marker="s", ms=3, lw=1, color="C2", label="success")
    twin.set_ylim(0.0, 1.05)
    twin.set_ylabel("success", fontsize=8)
    ax.set_title("evaluation set: partner force (95 % CI) and success", fontsize=9)
    for a in axes[1]:
        a.set_xlabel("iteration")
    png = _save_figure(plt, fig, out_dir / "learning_curve.png")
    return {"csv": csv_path, "png": png}


def read_learning_curve_csv(path: str | Path) -> list[dict[str, float | None]]:
    """The rows of a `learning_curve.csv` (numbers; empty cells None); BenchOutputError naming the file."""
    try:
        with open(path, newline="") as fh:
            return [{k: (float(v) if v != "" else None) for k, v in row.items()} for row in csv.DictReader(fh)]
    except (OSError, ValueError) as exc:
        raise BenchOutputError(f"{path}: not a learning curve CSV: {exc}") from None
