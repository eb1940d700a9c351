"""scripts/estimator_suite.py: its per-controller summary on hand-made rows, and bad input."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "estimator_suite.py"


def test_summary_counts_falls_and_averages_what_is_defined():
    script = runpy.run_path(str(SCRIPT))
    rows = [("wbc", "slope/box/1", False, 6.0, 0.02), ("wbc", "slope/rod/2", True, 8.0, 0.04),
            ("admittance", "turn/box/3", False, None, 0.03)]
    lines = script["_summary"](rows)
    assert lines[0] == ("wbc: 1/2 without a fall, partner force 7.00 N, est. vel. RMS 0.0300 m/s, "
                        "fell ['slope/rod/2']")
    assert lines[1] == "admittance: 1/1 without a fall, partner force nan N, est. vel. RMS 0.0300 m/s, fell []"


@pytest.mark.parametrize("args, message", [
    (["--suite", "collab", "--kf", "{not json"], "--kf / --estimator: not JSON"),
    (["--suite", "collab", "--kf", '{"no_such_field": 1}'], "no_such_field"),
    (["--suite", "nope"], "nope"),
])
def test_bad_input_is_a_usage_error(monkeypatch, capsys, args, message):
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), *args])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(SCRIPT), run_name="__main__")
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
