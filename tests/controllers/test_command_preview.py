"""The step planner's command preview: hand-computed values on ramps, holds and jumps."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hybrid_cola.controllers.wbc.command_preview import CommandPreview
from hybrid_cola.controllers.wbc.config import CommandPreviewConfig, WBCConfig

DT_S = 0.01
LO, HI = (-0.6, -0.3, -0.8), (1.0, 0.3, 0.8)


def _ramp(preview: CommandPreview, start: np.ndarray, rate: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Feed start + rate t for `duration_s`; the last command and its preview."""
    command = np.asarray(start, dtype=float)
    for k in range(int(round(duration_s / DT_S)) + 1):
        command = np.asarray(start, dtype=float) + np.asarray(rate, dtype=float) * k * DT_S
        planned = preview.update(command, DT_S)
    return command, planned


def test_a_held_command_previews_as_itself():
    preview = CommandPreview(CommandPreviewConfig(), LO, HI)
    for _ in range(50):
        np.testing.assert_allclose(preview.update([0.3, -0.1, 0.2], DT_S), [0.3, -0.1, 0.2])


def test_a_slow_ramp_is_led_by_lead_s_times_its_rate():
    preview = CommandPreview(CommandPreviewConfig(), LO, HI)  # lead 0.5 s
    command, planned = _ramp(preview, [0.0, 0.0, 0.0], [0.2, -0.1, 0.0], 1.0)
    np.testing.assert_allclose(planned - command, [0.1, -0.05, 0.0], atol=1e-6)  # 0.5 s x (0.2, -0.1)


def test_the_lead_is_capped_per_axis():
    preview = CommandPreview(CommandPreviewConfig(lead_max=(0.15, 0.15, 0.3)), LO, HI)
    command, planned = _ramp(preview, [0.0, 0.0, 0.0], [0.5, 0.0, -0.4], 1.0)  # leads 0.25 m/s, -0.2 rad/s
    np.testing.assert_allclose(planned - command, [0.15, 0.0, -0.2], atol=1e-6)


def test_a_jump_is_rate_clipped_and_filtered():
    preview = CommandPreview(CommandPreviewConfig(), LO, HI)
    preview.update([0.0, 0.0, 0.0], DT_S)
    planned = preview.update([0.5, 0.0, 0.0], DT_S)  # raw rate 50 m/s2 -> 1.0; alpha = 0.01 / 0.06
    np.testing.assert_allclose(planned, [0.5 + 0.5 * 1.0 / 6.0, 0.0, 0.0])


def test_the_lead_decays_once_the_command_is_held():
    preview = CommandPreview(CommandPreviewConfig(), LO, HI)
    command, _ = _ramp(preview, [0.0, 0.0, 0.0], [0.5, 0.0, 0.0], 1.0)
    for _ in range(50):  # 0.5 s = 10 filter time constants
        planned = preview.update(command, DT_S)
    assert planned[0] - command[0] == pytest.approx(0.5 * 0.5 * (5.0 / 6.0) ** 50, rel=1e-6)  # lead_s x rate x decay


def test_the_preview_stays_within_the_command_limits():
    preview = CommandPreview(CommandPreviewConfig(), LO, HI)
    _, planned = _ramp(preview, [0.6, 0.0, 0.0], [0.5, 0.0, 0.0], 0.7)  # command 0.95, lead 0.15
    assert planned[0] == pytest.approx(1.0)


def test_a_zero_lead_returns_the_command():
    preview = CommandPreview(CommandPreviewConfig(lead_s=0.0), LO, HI)
    command, planned = _ramp(preview, [0.0, 0.0, 0.0], [0.5, 0.0, 0.0], 0.5)
    np.testing.assert_array_equal(planned, command)


@pytest.mark.parametrize("kwargs, match", [
    ({"lead_s": -0.1}, "lead_s"),
    ({"filter_s": float("nan")}, "filter_s"),
    ({"rate_max": (1.0, 0.0, 1.0)}, "rate_max"),
    ({"lead_max": (0.1, 0.1)}, "lead_max"),
    ({"lead_max": "abc"}, "lead_max"),
    ({"lead_max": "123"}, "lead_max"),  # three characters are not three numbers
    ({"lead_s": True}, "lead_s"),
])
def test_bad_preview_configs_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CommandPreviewConfig(**kwargs)


def test_the_walk_reference_times_its_steps_for_the_preview():
    """A forward command ramping at 0.5 m/s2 through 0.40 m/s previews at 0.55 m/s: the fast gait
    (from 0.5 m/s) is on while the command is still below it; without the preview it is not."""
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController

    def fast_at_0_40(cfg: WBCConfig) -> bool:
        wr = QPWholeBodyController(cfg).walk
        for k in range(81):  # 0 -> 0.40 m/s over 0.8 s
            wr.advance(DT_S, 0.5 * k * DT_S, 0.0, 0.0)
        return wr.fast_gait

    assert fast_at_0_40(WBCConfig())
    assert not fast_at_0_40(replace(WBCConfig(), command_preview=CommandPreviewConfig(lead_s=0.0)))


def test_only_the_goal_following_wbc_has_its_command_previewed():
    """Every registered controller says whether its command is a plan; only `wbc`'s is (the
    admittance and learned commands close a loop through the measured force)."""
    from hybrid_cola import registry

    previewed = {name: registry.make_controller(name).command_preview for name in registry.available_controllers()}
    assert all(isinstance(flag, bool) for flag in previewed.values())
    assert [name for name, flag in previewed.items() if flag] == ["wbc"]


@pytest.mark.parametrize("controller, lead_s", [("wbc", 0.5), ("admittance", 0.0)])
def test_the_episode_builds_the_wbc_with_the_controllers_preview(controller, lead_s):
    from hybrid_cola import registry
    from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim

    cfg = EpisodeConfig(controller=controller, scenario="straight", object="box", seed=0, duration_s=1.0, suite="carry")
    sim = EpisodeSim(cfg, registry.make_controller(controller))
    assert sim.wbc.walk.command_preview.cfg.lead_s == lead_s
