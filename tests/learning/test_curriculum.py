"""The PPO recipe's pieces: the range curriculum's caps and its update on hand-made success rates,
the episodes it draws, the decaying expert regulariser's weight and its gradient on a tiny network,
and a training run whose curriculum rises at the boundaries, is checkpointed and resumes exactly."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hybrid_cola.learning import checkpoints as ck
from hybrid_cola.learning import train as tr
from hybrid_cola.learning import train_config as tc
from hybrid_cola.learning.curriculum import CurriculumConfig
from hybrid_cola.learning.dataset import AggregateDataset, DatasetConfig
from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig, episode_config
from hybrid_cola.learning.updates import UpdateRules
from hybrid_cola.sim.scenarios import RANDOM_MAX_SPEED_MPS, RANDOM_MAX_YAW_RATE_RADPS

CURRICULUM = CurriculumConfig(enabled=True)


def test_caps_interpolate_from_the_start_ranges_to_table_ii():
    assert CURRICULUM.caps(0.0) == (0.3, 0.2)
    assert CURRICULUM.caps(0.5) == pytest.approx((0.65, 0.5))
    assert CURRICULUM.caps(1.0) == pytest.approx((1.0, 0.8))  # paper Table II: 1.0 m/s, 0.8 rad/s
    with pytest.raises(ValueError, match="level"):
        CURRICULUM.caps(1.1)


@pytest.mark.parametrize("falls, level, expected", [
    (2, 0.3, 0.4),     # 18/20 = 0.90 > 0.8: promoted by one step
    (4, 0.3, 0.3),     # 16/20 = 0.80, not above 0.8: stays
    (8, 0.3, 0.3),     # 0.60: between the thresholds, stays
    (10, 0.3, 0.3),    # 0.50, not below 0.5: stays
    (11, 0.3, 0.2),    # 0.45 < 0.5: demoted by one step
    (0, 0.95, 1.0),    # promoted, clipped at 1
    (20, 0.05, 0.0),   # demoted, clipped at 0
])
def test_next_level_on_hand_made_success_rates(falls, level, expected):
    fell = np.array([True] * falls + [False] * (20 - falls))
    assert CURRICULUM.next_level(level, fell) == pytest.approx(expected)


def test_too_few_episodes_leave_the_level_and_bad_configs_are_refused():
    assert CURRICULUM.next_level(0.4, np.zeros(15, bool)) == 0.4  # min_episodes 16
    assert CURRICULUM.next_level(0.4, np.zeros(16, bool)) == pytest.approx(0.5)
    for bad in ({"start_level": 1.5}, {"step": 0.0}, {"promote_above": 0.4, "demote_below": 0.5},
                {"min_episodes": 0}, {"speed_caps_mps": (0.8, 0.3)}, {"yaw_rate_caps_radps": (0.2, 2.0)}):
        with pytest.raises(ValueError, match="CurriculumConfig"):
            CurriculumConfig(**bad)


def test_the_level_sets_only_the_random_partner_caps_of_the_draws():
    plain = CollabEnvConfig()
    cur = replace(plain, curriculum=CURRICULUM)
    for episode in range(6):
        base = episode_config(plain, 1, 3, episode)
        assert (base.random_max_speed_mps, base.random_max_yaw_rate_radps) == (RANDOM_MAX_SPEED_MPS,
                                                                                RANDOM_MAX_YAW_RATE_RADPS)
        assert episode_config(plain, 1, 3, episode, level=1.0) == base  # no curriculum: the level is unused
        for level in (0.0, 0.5, 1.0):
            drawn = episode_config(cur, 1, 3, episode, level)
            assert (drawn.random_max_speed_mps, drawn.random_max_yaw_rate_radps) == CURRICULUM.caps(level)
            # the same scenario, object, speed and seed at every level
            assert replace(drawn, random_max_speed_mps=base.random_max_speed_mps,
                           random_max_yaw_rate_radps=base.random_max_yaw_rate_radps) == base
        assert episode_config(cur, 1, 3, episode) == episode_config(cur, 1, 3, episode, 0.0)  # start_level


def test_an_env_starts_its_episodes_at_its_curriculum_level():
    env = CollabEnv(CollabEnvConfig(duration_s=0.3, random_fraction=1.0, curriculum=CURRICULUM))
    env.reset(0)
    assert env.sim.cfg.random_max_speed_mps == 0.3
    env.curriculum_level = 1.0
    env.reset()
    assert (env.sim.cfg.random_max_speed_mps, env.sim.cfg.random_max_yaw_rate_radps) == pytest.approx((1.0, 0.8))
    assert env.sim.cfg.scenario == "random"


@pytest.mark.parametrize("w0, n, expected", [
    (2.0, 4, [2.0, 1.5, 1.0, 0.5, 0.0, 0.0]),  # linear to 0 over 4 PPO updates
    (2.0, 0, [2.0] * 6),                       # no decay
])
def test_the_regularisation_weight_decays_linearly(w0, n, expected):
    bc = tc.BCConfig(ppo_regularisation=w0, ppo_regularisation_decay_iterations=n)
    assert [bc.regularisation_weight(k) for k in range(6)] == pytest.approx(expected)
    cfg = tc.TeacherTrainConfig(bc_iterations=500, critic_warmup_iterations=30, bc=bc)
    assert [cfg.ppo_update_index(it) for it in (530, 531, 533)] == [0, 1, 3]
    with pytest.raises(ValueError, match="ppo_regularisation_decay_iterations"):
        tc.BCConfig(ppo_regularisation_decay_iterations=-1)


class _Linear(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(2, 1)
        with torch.no_grad():
            self.lin.weight.copy_(torch.tensor([[1.0, 1.0]]))
            self.lin.bias.zero_()

    def forward(self, batch):
        return self.lin(batch["teacher"])


def test_the_regularisation_step_is_the_weight_times_the_mse_gradient():
    """One SGD step (lr 1) of weight x ||W x + b - e||^2 on x = (1, 2), e = 0.5: W x + b = 3, the error
    2.5, so dL/dW = weight x 2 x 2.5 x (1, 2) and dL/db = weight x 2 x 2.5."""
    model = _Linear()
    dataset = AggregateDataset(4, 2, 1)
    dataset.add(torch.tensor([[1.0, 2.0]] * 4), torch.tensor([[0.5]] * 4))
    rules = UpdateRules()
    rules.alg = SimpleNamespace(optimizer=torch.optim.SGD(model.parameters(), lr=1.0), max_grad_norm=None)
    rules.dataset, rules.dataset_group = dataset, "teacher"
    weight = 0.5
    loss = rules._fit_dataset(model, DatasetConfig(capacity=4, batch_size=4, updates_per_iteration=1), scale=weight)
    assert loss == pytest.approx(2.5 ** 2)  # the unscaled loss is reported
    assert model.lin.weight.detach().numpy() == pytest.approx(np.array([[1.0 - 2.5, 1.0 - 5.0]]))
    assert model.lin.bias.item() == pytest.approx(-2.5)


ENV = CollabEnvConfig(duration_s=0.3, curriculum=CurriculumConfig(enabled=True, min_episodes=2, start_level=0.5))
TINY = tc.NetworkConfig(hidden_dims=(16,))
# 16 steps per segment and env: each of the 2 envs finishes one 15-step episode (a timeout) per segment
RUN = tc.TeacherTrainConfig(iterations=4, num_envs=2, num_steps_per_env=8, checkpoint_every_s=0.0, env=ENV,
                            actor=TINY, critic=TINY, ppo=tc.PPOConfig(), bc_iterations=0, restart_every_iterations=2)


@pytest.mark.slow
def test_the_curriculum_rises_at_the_boundaries_and_resumes_exactly(tmp_path, monkeypatch):
    from hybrid_cola.learning.vec_env import CollabVecEnv

    with CollabVecEnv(ENV, num_envs=2) as env:
        full = tr.train(RUN, tmp_path / "full", env=env, progress=False, store_code_state=False)
        log = (tmp_path / "full" / "train_log.txt").read_text()
        assert "curriculum after iteration 2: 2 episodes, success 1.00 -> level 0.60" in log
        assert "curriculum after iteration 4: 2 episodes, success 1.00 -> level 0.70" in log
        assert ck.load_training_checkpoint(ck.latest_checkpoint(tmp_path / "full"))["curriculum_level"] == pytest.approx(0.7)
        assert sorted(p.name for p in (tmp_path / "full" / "policies").iterdir()) == [
            "policy_000002.pt", "policy_000004.pt"]  # a policy file per checkpoint, for learning curves
        # stopped after the boundary at 2 (level 0.6), resumed: the same iterations 2 and 3 and level
        tr.train(replace(RUN, iterations=2), tmp_path / "cut", env=env, progress=False, store_code_state=False)
        resumed = tr.train(RUN, tmp_path / "cut", env=env, resume=True, progress=False, store_code_state=False)
        assert resumed.losses[2] == full.losses[2] and resumed.losses[3] == full.losses[3]
        assert ck.load_training_checkpoint(ck.latest_checkpoint(tmp_path / "cut"))["curriculum_level"] == pytest.approx(0.7)


@pytest.mark.slow
def test_ppo_starts_from_a_teacher_policy_file_with_its_actor_as_it_is(tmp_path):
    """init_from a policy file: its actor (normaliser and std included); a critic warm-up leaves it so."""
    from hybrid_cola.learning.policy import CheckpointError, load_plain_file

    base = replace(RUN, iterations=2, env=CollabEnvConfig(duration_s=0.3))
    tr.train(base, tmp_path / "clone", progress=False, store_code_state=False)
    policy = tmp_path / "clone" / "policy.pt"
    warm = replace(base, iterations=1, init_from=str(policy), critic_warmup_iterations=1)
    tr.train(warm, tmp_path / "ppo", progress=False, store_code_state=False)
    loaded = load_plain_file(policy, "policy")["state_dict"]
    actor = ck.load_training_checkpoint(ck.latest_checkpoint(tmp_path / "ppo"))["runner"]["actor_state_dict"]
    assert set(actor) == set(loaded)
    assert all(torch.equal(actor[k], loaded[k]) for k in loaded)
    with pytest.raises(CheckpointError, match=r"policy file differs from the run in env\.role"):
        tr.train(replace(warm, env=replace(warm.env, role="leader")), tmp_path / "bad", progress=False,
                 store_code_state=False)


def test_the_recipe_flags_reach_the_train_config(tmp_path):
    from hybrid_cola import cli

    args = cli.build_parser().parse_args(
        ["train", "teacher", "--bc-iterations", "0", "--curriculum", "--curriculum-promote", "0.6", "--curriculum-demote",
         "0.4", "--ppo-regularisation", "1.5", "--ppo-regularisation-decay", "300", "--steps-per-env", "128",
         "--num-envs", "8", "--run-dir", str(tmp_path / "r")])
    cfg = cli.train_config_from_args(args)
    assert cfg.env.curriculum == CurriculumConfig(enabled=True, promote_above=0.6, demote_below=0.4)
    assert (cfg.bc.ppo_regularisation, cfg.bc.ppo_regularisation_decay_iterations) == (1.5, 300)
    assert (cfg.num_envs, cfg.num_steps_per_env) == (8, 128)
    plain = cli.train_config_from_args(cli.build_parser().parse_args(["train", "teacher", "--run-dir", str(tmp_path)]))
    assert not plain.env.curriculum.enabled and plain.num_steps_per_env == 48
