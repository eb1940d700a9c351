"""Test-time ablation of a learned residual: `--ablate joint-residual` zeroes exactly the joint-target
channel where the action is applied, `command-residual` exactly the command channel; the policy's
own action (its next observation's previous action) is kept."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola import registry
from hybrid_cola.bench import suites
from hybrid_cola.controllers.base import Observation, Proprioception
from hybrid_cola.learning.residual import ACTION_DIM, ResidualActionConfig, ResidualPolicyController
from hybrid_cola.robots.g1 import NUM_JOINTS
from hybrid_cola.sim.episode_config import EpisodeConfig
from hybrid_cola.types import RobotCommand

GOAL = RobotCommand(vx_mps=0.3, vy_mps=0.0, wz_radps=0.1, root_height_m=0.70)


def _obs() -> Observation:
    z = np.zeros(NUM_JOINTS)
    p = Proprioception(0.0, z.copy(), z.copy(), np.array([1.0, 0, 0, 0]), np.zeros(3), np.array([0, 0, -1.0]),
                       z.copy(), z.copy(), z.copy(), np.zeros(3), np.zeros(3))
    return Observation(proprio=p, goal=GOAL)


def _act(ablate: str):
    ctrl = ResidualPolicyController("leader", ResidualActionConfig(joint_scale_rad=0.05, cmd_scale=(0.5, 0.3, 0.6, 0.15)),
                                    ablate=ablate)
    action = np.linspace(-0.9, 0.9, ACTION_DIM)
    ctrl.set_action(action)
    out = ctrl.act(_obs())
    np.testing.assert_array_equal(ctrl.action, action)  # what the policy chose is kept
    return out


def test_each_ablation_zeroes_exactly_its_channel():
    a = np.linspace(-0.9, 0.9, ACTION_DIM)
    full = _act("")
    np.testing.assert_allclose(full.dq_residual_rad, 0.05 * a[:NUM_JOINTS], rtol=0, atol=1e-15)
    assert full.command.as_array() == pytest.approx(GOAL.as_array() + np.array([0.5, 0.3, 0.6, 0.15]) * a[NUM_JOINTS:])
    joint = _act("joint-residual")
    assert np.all(joint.dq_residual_rad == 0.0)
    np.testing.assert_array_equal(joint.command.as_array(), full.command.as_array())
    command = _act("command-residual")
    np.testing.assert_array_equal(command.dq_residual_rad, full.dq_residual_rad)
    np.testing.assert_array_equal(command.command.as_array(), GOAL.as_array())  # the leader's goal, uncorrected


def test_bad_ablation_names_the_choices_and_suites_ablate_only_learned_controllers():
    with pytest.raises(ValueError, match="joint-residual, command-residual"):
        ResidualPolicyController(ablate="arms")
    with pytest.raises(ValueError, match="ablate"):
        EpisodeConfig(ablate="arms")
    with pytest.raises(ValueError, match="ablate"):
        registry.make_controller("admittance", ablate="arms")
    assert registry.make_controller("student", ablate="joint-residual").ablate == "joint-residual"
    configs = suites.SuiteSpec("collab", ("wbc", "student"), episodes=1, objects=("box",), scenarios=("turn",),
                               ablate="command-residual").episode_configs()
    assert [(c.controller, c.ablate) for c in configs] == [("wbc", ""), ("student", "command-residual")]
    heldout = suites.SuiteSpec("heldout", ("admittance", "teacher"), episodes=1, ablate="joint-residual").episode_configs()
    assert [(c.controller, c.ablate) for c in heldout] == [("admittance", ""), ("teacher", "joint-residual")]
