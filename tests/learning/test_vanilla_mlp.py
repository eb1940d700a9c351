"""The Vanilla MLP baseline (`train teacher --actor-group student --bc-iterations 0`): a proprioceptive
actor trained by PPO alone (privileged critic), written as a student policy file that the controller
`vanilla-mlp` runs; a config that would clone the expert on it is refused, naming the flags."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from hybrid_cola import cli
from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning import train as tr
from hybrid_cola.learning import train_config as tc
from hybrid_cola.learning.env import CollabEnvConfig
from hybrid_cola.learning.observations import STUDENT_HISTORY, frame_dim

pytestmark = pytest.mark.slow  # a real 2-iteration PPO run (two env worker processes)

ENV = CollabEnvConfig(duration_s=0.3)
TINY = tc.NetworkConfig(hidden_dims=(16,))


def test_vanilla_config_needs_ppo_alone(tmp_path):
    with pytest.raises(ValueError, match="--bc-iterations 0"):
        tc.TeacherTrainConfig(actor_group="student")
    with pytest.raises(ValueError, match="actor_group"):
        tc.TeacherTrainConfig(actor_group="partner", bc_iterations=0)
    args = cli.build_parser().parse_args(["train", "teacher", "--actor-group", "student", "--bc-iterations", "0",
                                          "--iterations", "1000", "--run-dir", str(tmp_path)])
    cfg = cli.train_config_from_args(args)
    assert (cfg.actor_group, cfg.bc_iterations, cfg.iterations) == ("student", 0, 1000)
    assert tc.ppo_runner_cfg(cfg)["obs_groups"] == {"actor": ["student"], "critic": ["critic"]}


def test_a_two_iteration_vanilla_run_writes_a_student_policy_that_runs_as_vanilla_mlp(tmp_path):
    cfg = tc.TeacherTrainConfig(iterations=2, num_envs=2, num_steps_per_env=4, checkpoint_every_s=0.0, env=ENV,
                                actor=TINY, critic=TINY, ppo=tc.PPOConfig(), bc_iterations=0, actor_group="student")
    summary = tr.train(cfg, tmp_path / "run", env=None, progress=False, store_code_state=False)
    header = torch.load(summary.policy_path, weights_only=True)
    assert (header["obs_group"], header["history"], header["obs_dim"]) == (
        "student", STUDENT_HISTORY, STUDENT_HISTORY * frame_dim("student"))
    ctrl = policy_mod.make_policy_controller("vanilla-mlp", summary.policy_path)
    assert ctrl.net.meta.obs_group == "student" and not ctrl.needs_privileged
    with pytest.raises(policy_mod.CheckpointError, match="teacher"):
        tr.check_teacher(replace(tc.StudentTrainConfig(teacher=str(summary.policy_path)), env=ENV))
