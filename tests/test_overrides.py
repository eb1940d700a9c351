"""Nested dataclass overrides (the scripts' --wbc JSON)."""

from __future__ import annotations

import pytest

from hybrid_cola.controllers.wbc.config import WBCConfig
from hybrid_cola.overrides import with_overrides


def test_nested_overrides_replace_only_the_named_fields():
    cfg = with_overrides(WBCConfig(), {"max_vx_mps": 0.8, "walk": {"max_dy_m": 0.1},
                                       "command_preview": {"lead_max": [0.1, 0.1, 0.2]}})
    assert cfg.max_vx_mps == 0.8 and cfg.walk.max_dy_m == 0.1
    assert cfg.command_preview.lead_max == (0.1, 0.1, 0.2) and cfg.command_preview.lead_s == 0.5
    assert cfg.walk.single_support_duration_s == WBCConfig().walk.single_support_duration_s


def test_unknown_fields_and_bad_values_are_refused():
    with pytest.raises(ValueError, match="unknown fields of WalkConfig: max_dz_m"):
        with_overrides(WBCConfig(), {"walk": {"max_dz_m": 0.1}})
    with pytest.raises(ValueError, match="lead_s"):
        with_overrides(WBCConfig(), {"command_preview": {"lead_s": -1.0}})
    with pytest.raises(ValueError, match="not a dataclass"):
        with_overrides(3, {"a": 1})
