"""The Gymnasium env `hybrid_cola/CollabCarry-v0`: Gymnasium's own checker, spaces, shapes and
dtypes, seeding, the end of an episode, and the wrapped `CollabEnv`'s one-scene draws."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hybrid_cola.learning.env import EPISODE_METRICS, REWARD_TERMS, episode_config
from hybrid_cola.learning.gym_env import ENV_ID, CollabCarryEnv
from hybrid_cola.learning.observations import PRIVILEGED_FRAME_DIM, PROPRIO_FRAME_DIM

pytestmark = pytest.mark.slow  # builds scenes and steps the simulation (~15 s)


def test_gymnasium_env_checker_passes_for_both_observations():
    for observation in ("student", "teacher"):
        env = CollabCarryEnv(observation=observation, duration_s=0.3)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, skip_render_check=True)
        # the only remarks: the observation has no finite bounds (velocities, forces)
        remarks = [str(w.message) for w in caught if "gymnasium" in w.filename]
        assert all("infinity" in m for m in remarks), remarks


def test_registered_id_reset_and_step_shapes_dtypes_and_info():
    env = gym.make(ENV_ID, observation="teacher", scenario="turn", object="rod", duration_s=0.2)
    assert env.observation_space.shape == (10 * (PROPRIO_FRAME_DIM + PRIVILEGED_FRAME_DIM),)
    assert env.action_space.shape == (33,) and env.action_space.dtype == np.float32
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32 and info == {}
    obs, reward, terminated, truncated, info = env.step(np.zeros(33, dtype=np.float32))
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert isinstance(reward, float) and np.isfinite(reward)
    assert (terminated, truncated) == (False, False)
    assert set(info["reward_terms"]) == set(REWARD_TERMS)
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    env.close()


def test_same_seed_same_episode_other_seed_other_episode():
    env = CollabCarryEnv(observation="teacher", duration_s=0.2)
    action = np.full(33, 0.2, dtype=np.float32)
    first, _ = env.reset(seed=7)
    after, *_ = env.step(action)
    again, _ = env.reset(seed=7)
    again_after, *_ = env.step(action)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(after, again_after)
    other, _ = env.reset(seed=8)  # domain randomisation: another object mass is in the privileged frame
    assert not np.array_equal(first, other)


def test_episode_ends_truncated_with_metrics_then_needs_a_reset():
    env = CollabCarryEnv(duration_s=0.2)  # 10 policy steps
    env.reset(seed=0)
    for k in range(10):
        obs, reward, terminated, truncated, info = env.step(np.zeros(33, dtype=np.float32))
        assert truncated == (k == 9) and not terminated
    assert set(info["episode"]) == set(EPISODE_METRICS)
    assert info["episode"]["length_s"] == pytest.approx(0.2) and info["episode"]["fell"] == 0.0
    assert np.isfinite(obs).all() and obs.shape == (25 * PROPRIO_FRAME_DIM,)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(33, dtype=np.float32))
    env.reset()  # no seed: the next episode of the sequence
    assert env.env.episode == 2


def test_one_scene_every_episode_and_bad_arguments():
    env = CollabCarryEnv(scenario="lateral", object="desk", speed_mps=0.4)
    for k in range(3):
        cfg = episode_config(env.config, 0, 0, k)
        assert (cfg.scenario, cfg.object, cfg.speed_mps, cfg.randomize) == ("lateral", "desk", 0.4, True)
    with pytest.raises(ValueError, match="observation"):
        CollabCarryEnv(observation="critic")
    with pytest.raises(ValueError, match="scenario"):
        CollabCarryEnv(scenario="random")
    with pytest.raises(ValueError, match="object"):
        CollabCarryEnv(object="piano")


def test_a_fall_terminates_and_a_non_finite_last_state_gives_the_step_before(monkeypatch):
    env = CollabCarryEnv(duration_s=1.0)
    env.reset(seed=0)
    before, *_ = env.step(np.zeros(33, dtype=np.float32))
    monkeypatch.setattr(env.env.sim, "failure", lambda: "fell: test")

    def refuse():  # what `History` does with a diverged state's frame
        raise ValueError("History: frame contains NaN or inf")

    monkeypatch.setattr(env.env, "_observe", refuse)
    obs, reward, terminated, truncated, info = env.step(np.zeros(33, dtype=np.float32))
    assert (terminated, truncated) == (True, False) and info["episode"]["fell"] == 1.0
    assert info["reward_terms"]["termination"] == -10.0
    np.testing.assert_array_equal(obs, before)
