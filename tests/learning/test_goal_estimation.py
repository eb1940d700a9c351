"""Explicit Goal Estimation (`train teacher --action goal`, the controller `goal-estimation`): the
policy gives the WBC command alone (no joint-target channel), cloned from the oracle command without
the expert's force term; its student inherits the action space; the registry refuses a residual file."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_ablation import _obs
from test_networks import _meta, _save

from hybrid_cola import cli
from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning.expert import ExpertConfig, PrivilegedExpert
from hybrid_cola.learning.residual import (
    ACTION_DIM,
    ResidualActionConfig,
    ResidualPolicyController,
    action_kind,
    goal_action_config,
)
from hybrid_cola.robots.g1 import NUM_JOINTS
from hybrid_cola.types import RobotCommand


def test_goal_teacher_config_clones_the_oracle_command_with_no_joint_channel(tmp_path):
    args = cli.build_parser().parse_args(["train", "teacher", "--action", "goal", "--run-dir", str(tmp_path)])
    cfg = cli.train_config_from_args(args)
    assert cfg.env.action.joint_scale_rad == 0.0 and cfg.env.action.cmd_scale == ResidualActionConfig().cmd_scale
    assert cfg.env.expert.force_gain == 0.0 and action_kind(cfg.env.action) == "goal"
    assert action_kind(ResidualActionConfig()) == "residual"
    # the expert's label is then the oracle command: (oracle - zero goal) / cmd_scale, whatever the force
    expert = PrivilegedExpert(cfg.env.expert, cfg.env.action)
    oracle = RobotCommand(vx_mps=0.3, vy_mps=-0.06, wz_radps=0.12, root_height_m=0.69)
    a = expert.action(RobotCommand(), oracle, np.array([8.0, -3.0]), 0.0, 0.02)
    assert np.all(a[:NUM_JOINTS] == 0.0)
    np.testing.assert_allclose(a[NUM_JOINTS:], [0.3 / 0.5, -0.06 / 0.3, 0.12 / 0.6, (0.69 - 0.72) / 0.15], rtol=1e-12)


def test_goal_controller_applies_no_joint_target_and_students_inherit_the_action(tmp_path):
    ctrl = ResidualPolicyController("follower", goal_action_config())
    ctrl.set_action(np.full(ACTION_DIM, 0.8))
    out = ctrl.act(_obs())
    assert np.all(out.dq_residual_rad == 0.0) and out.command.vx_mps == pytest.approx(0.4)
    goal_meta = replace(_meta(25), action=goal_action_config())
    goal_file, _ = _save(tmp_path / "goal_teacher.pt", goal_meta)
    args = cli.build_parser().parse_args(["train", "student", "--teacher", str(goal_file), "--run-dir", str(tmp_path / "s")])
    assert action_kind(cli.train_config_from_args(args).env.action) == "goal"
    assert policy_mod.make_policy_controller("goal-estimation", goal_file).cfg.joint_scale_rad == 0.0
    residual_file, _ = _save(tmp_path / "student.pt", _meta(25))
    with pytest.raises(policy_mod.CheckpointError, match="'goal-estimation' needs a follower student .*goal action"):
        policy_mod.make_policy_controller("goal-estimation", residual_file)
    assert ExpertConfig().force_gain > 0.0  # the residual recipe keeps its force term
