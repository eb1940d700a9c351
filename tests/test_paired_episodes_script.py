"""scripts/paired_episodes.py on hand-made bench folders: counts, means and the paired difference."""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "paired_episodes.py"


def _folder(path: Path, controller: str, forces: list[float], fell: list[bool]) -> Path:
    path.mkdir()
    rows = [{"index": i, "controller": controller, "scenario": "straight", "object": "box", "seed": 100 + i,
             "fell": f, "metrics": {"partner_force_N": x}} for i, (x, f) in enumerate(zip(forces, fell))]
    # written out of index order, as a parallel bench writes them
    path.joinpath("episodes.jsonl").write_text("\n".join(json.dumps(r) for r in reversed(rows)) + "\n")
    return path


def _run(monkeypatch, capsys, *args: str) -> str:
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), *args])
    runpy.run_path(str(SCRIPT), run_name="__main__")
    return capsys.readouterr().out


def test_paired_difference_over_the_episodes_both_finish(tmp_path, monkeypatch, capsys):
    base = _folder(tmp_path / "a", "teacher", [10.0, 8.0, 6.0, 12.0], [False, False, False, True])
    other = _folder(tmp_path / "b", "teacher", [9.0, 7.0, 4.0, 5.0], [False, False, True, False])
    out = _run(monkeypatch, capsys, str(base), "--", str(other))
    assert "base: 3/4 without a fall, partner_force_N 9.000" in out
    assert "other: 3/4 without a fall, partner_force_N 6.250" in out
    # both finish episodes 0 and 1: differences -1, -1 -> mean -1, zero spread; base's mean there 9
    assert "over the 2 episodes both finish: -1.000 +- 0.000 (-11.1 % of base's 9.000)" in out
    assert out.count("discordant") == 2


def test_refuses_different_episodes_and_picks_one_controller(tmp_path, monkeypatch, capsys):
    base = _folder(tmp_path / "a", "teacher", [10.0, 8.0], [False, False])
    other = _folder(tmp_path / "b", "student", [9.0], [False])
    with pytest.raises(SystemExit, match="seeds differ"):
        _run(monkeypatch, capsys, str(base), "--", str(other))
    with pytest.raises(SystemExit, match="needs a value"):
        _run(monkeypatch, capsys, str(base), "--", str(other), "--base-controller")
    out = _run(monkeypatch, capsys, str(base), "--", str(_folder(tmp_path / "c", "student", [9.0, 6.0], [False, False])),
               "--other-controller", "student")
    assert "-1.500 +- " in out
