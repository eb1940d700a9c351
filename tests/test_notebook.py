"""notebooks/compare_controllers.ipynb runs a tiny collab bench, shows its table, plots and a replay,
and loads (does not rerun) finished results on a second run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # tens of seconds (CI runs it; `-m "not slow"` leaves it out)

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "compare_controllers.ipynb"


def _execute(monkeypatch, results_dir: Path):
    monkeypatch.setenv("HYBRID_COLA_NOTEBOOK_TINY", "1")  # the kernel inherits the environment
    monkeypatch.setenv("HYBRID_COLA_NOTEBOOK_RESULTS", str(results_dir))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOK.parent)}}).execute()
    return nb


def _outputs(nb, kind: str) -> list[str]:
    texts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if kind == "stream" and out.output_type == "stream" and out.name == "stdout":
                texts.append(out.text)
            elif kind != "stream" and kind in out.get("data", {}):
                texts.append(out.data[kind])
    return texts


def test_notebook_runs_a_tiny_bench_then_loads_it(monkeypatch, tmp_path):
    results = tmp_path / "nb"
    nb = _execute(monkeypatch, results)
    stdout = "".join(_outputs(nb, "stream"))
    assert "running the collab suite" in stdout
    metrics = json.loads((results / "metrics.json").read_text())
    spec = metrics["config"]["spec"]
    assert (spec["episodes"], spec["duration_s"], spec["scenarios"], spec["objects"]) == (1, 4.0, ["straight", "turn"], ["box"])
    controllers = spec["controllers"]
    assert metrics["progress"] == {"episodes_done": 2 * len(controllers), "episodes_total": 2 * len(controllers)}

    (table,) = [t for t in _outputs(nb, "text/markdown") if "hybrid-cola benchmark" in t]
    assert table == (results / "table.md").read_text()
    assert "| Controller | Scenario | Object | Success | Lin. vel. err. (m/s) |" in table
    for controller in controllers:
        for scenario in ("straight", "turn"):
            assert f"| {controller} | {scenario} | box |" in table
    assert len(_outputs(nb, "image/png")) >= 1  # metrics_bars.png
    replay = results / "replay.html"
    assert replay.stat().st_size > 100_000 and "replay.html" in "".join(_outputs(nb, "text/html"))

    episodes_before = (results / "episodes.jsonl").read_text()
    again = _execute(monkeypatch, results)
    assert "loaded the finished results" in "".join(_outputs(again, "stream"))
    assert (results / "episodes.jsonl").read_text() == episodes_before  # nothing rerun
