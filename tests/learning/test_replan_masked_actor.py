"""The replan-masked likelihood: hand-computed sums, the actor against torch's Normal, and the
training loop's wiring (each transition stores the flag of its own step; the old log-probabilities
are recomputed with them, so that PPO's first ratio is exactly 1)."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from hybrid_cola.learning import train as tr
from hybrid_cola.learning import train_config as tc
from hybrid_cola.learning.env import CollabEnvConfig
from hybrid_cola.learning.replan_masked_actor import HORIZONTAL_COMMAND_DIMS, REPLAN_GROUP, ReplanMaskedMLPModel, masked_log_prob
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.robots.g1 import NUM_JOINTS


def test_masked_log_prob_hand_computed():
    log_prob_dims = torch.ones(3, ACTION_DIM)
    log_prob_dims[:, NUM_JOINTS:NUM_JOINTS + 3] = 10.0  # vx, vy, wz
    replanned = torch.tensor([[1.0], [0.0], [1.0]])
    # 29 joint dims + the height dim always count (30 x 1), the three horizontal ones (3 x 10) only where replanned
    assert masked_log_prob(log_prob_dims, replanned).tolist() == [60.0, 30.0, 60.0]
    assert HORIZONTAL_COMMAND_DIMS == slice(29, 32)


def _actor():
    obs = TensorDict({"teacher": torch.zeros(4, 5), REPLAN_GROUP: torch.zeros(4, 1)}, batch_size=[4])
    return ReplanMaskedMLPModel(obs, {"actor": ["teacher"]}, "actor", ACTION_DIM, hidden_dims=(8,),
                                distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.2,
                                                  "std_type": "scalar"})


def test_actor_log_prob_is_the_normal_log_prob_without_the_unplanned_horizontal_dims():
    torch.manual_seed(0)
    actor = _actor()
    x = torch.randn(4, 5)
    flags = torch.tensor([[1.0], [0.0], [0.0], [1.0]])
    obs = TensorDict({"teacher": x, REPLAN_GROUP: flags}, batch_size=[4])
    actions = actor(obs, stochastic_output=True)
    got = actor.get_output_log_prob(actions)
    per_dim = torch.distributions.Normal(actor.mlp(x), 0.2).log_prob(actions)
    keep = torch.ones(4, ACTION_DIM)
    keep[1:3, 29:32] = 0.0
    torch.testing.assert_close(got, (per_dim * keep).sum(-1))
    torch.testing.assert_close(actor.log_prob_of(obs, actions), got)
    # the deterministic output and the parameters are the plain MLPModel's
    torch.testing.assert_close(actor(obs), actor.mlp(x))
    without = TensorDict({"teacher": x}, batch_size=[4])
    actor(without, stochastic_output=True)
    torch.testing.assert_close(actor.get_output_log_prob(actions), per_dim.sum(-1))


@pytest.mark.slow
def test_training_stores_each_steps_own_flag_and_recomputes_the_old_log_probs(tmp_path, monkeypatch):
    from hybrid_cola.learning.vec_env import CollabVecEnv

    env_cfg = CollabEnvConfig(duration_s=0.3)
    tiny = tc.NetworkConfig(hidden_dims=(16,))
    cfg = tc.TeacherTrainConfig(iterations=1, num_envs=2, num_steps_per_env=6, checkpoint_every_s=0.0, env=env_cfg,
                                actor=tiny, critic=tiny, ppo=tc.PPOConfig(), bc_iterations=0,
                                replan_masked_exploration=True)
    env = CollabVecEnv(cfg.env, num_envs=2)
    rng = np.random.default_rng(0)
    flags_of_steps = []
    real_step = env.step

    def step(actions):  # stand-in flags: the real ones are 0 in episodes this short
        obs, rewards, dones, extras = real_step(actions)
        flag = torch.from_numpy(rng.integers(0, 2, size=(2, 1)).astype(np.float32))
        obs[REPLAN_GROUP] = flag
        flags_of_steps.append(flag.clone())
        return obs, rewards, dones, extras

    monkeypatch.setattr(env, "step", step)
    seen = {}
    real_update = tr._Run.iteration

    def capture_update(self, *args, **kwargs):
        original = self.alg.update

        def update():
            st = self.alg.storage
            seen["stored"] = st.observations[REPLAN_GROUP].clone()
            with torch.no_grad():
                seen["now"] = self.alg.actor.log_prob_of(st.observations.flatten(0, 1), st.actions.flatten(0, 1))
            seen["old"] = st.actions_log_prob.flatten().clone()
            return original()

        self.alg.update = update
        return real_update(self, *args, **kwargs)

    monkeypatch.setattr(tr._Run, "iteration", capture_update)
    try:
        assert tc.ppo_runner_cfg(cfg)["actor"]["class_name"].endswith(":ReplanMaskedMLPModel")
        tr.train(cfg, tmp_path, env=env, progress=False, store_code_state=False)
    finally:
        env.close()
    torch.testing.assert_close(seen["stored"], torch.stack(flags_of_steps))
    torch.testing.assert_close(seen["old"], seen["now"])
    assert 0 < float(seen["stored"].sum()) < seen["stored"].numel()
