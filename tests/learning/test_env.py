"""The learning env: residual action, observation histories, episode draws, rewards from the sim, the
training/deployment observation parity, and the rsl_rl VecEnv contract on 2 worker processes."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from hybrid_cola.controllers.base import Observation, Proprioception
from hybrid_cola.learning import env as env_mod
from hybrid_cola.learning import env_worker
from hybrid_cola.learning import observations as obs_mod
from hybrid_cola.learning import rewards as rw
from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig, episode_config, reference_velocity_world_mps
from hybrid_cola.learning.residual import (
    ACTION_DIM,
    ResidualActionConfig,
    ResidualPolicyController,
    residual_command,
    residual_joint_targets_rad,
)
from hybrid_cola.robots.g1 import load_g1
from hybrid_cola.types import RobotCommand

pytestmark = pytest.mark.slow  # tens of seconds (CI runs it; `-m "not slow"` leaves it out)

SHORT = CollabEnvConfig(duration_s=0.2)  # 10 policy steps: episodes end within a test


# -- pure pieces -------------------------------------------------------------------------------------
def test_reference_velocity_is_the_partner_motion_carried_to_the_root():
    # object yawed +90 deg: 0.3 m/s along the object is +y in the world; w = 0.5 rad/s about the
    # partner end at (1, 0), root at the origin: r = (-1, 0), w x r = 0.5 * (0, -1)
    v = reference_velocity_world_mps(np.array([0.3, 0.0]), 0.5, np.pi / 2, np.zeros(2), np.array([1.0, 0.0]))
    np.testing.assert_allclose(v, [0.0, 0.3 - 0.5], atol=1e-12)


def test_residual_command_and_joint_targets_hand_computed():
    cfg = ResidualActionConfig()
    a = np.zeros(ACTION_DIM)
    a[0], a[3] = 1.0, -0.5
    a[29:33] = [1.0, -1.0, 0.5, 1.0]
    cmd = residual_command(RobotCommand(), a, cfg)
    np.testing.assert_allclose(cmd.as_array(), [0.5, -0.3, 0.3, 0.72 + 0.15])  # cmd_scale (0.5, 0.3, 0.6, 0.15)
    dq = residual_joint_targets_rad(a, cfg)
    assert dq.shape == (29,) and dq[0] == pytest.approx(0.05) and dq[3] == pytest.approx(-0.025)
    assert np.count_nonzero(dq) == 2
    with pytest.raises(ValueError, match="cmd_scale"):
        ResidualActionConfig(cmd_scale=(0.3, 0.1))


def _nominal_observation(goal: RobotCommand) -> Observation:
    g1 = load_g1()
    z = np.zeros(29)
    p = Proprioception(0.0, g1.nominal_joint_pos_rad(), z.copy(), np.array([1.0, 0, 0, 0]), np.zeros(3),
                       np.array([0, 0, -1.0]), z.copy(), z.copy(), z.copy(), np.array([0, 0, 0.72]), np.zeros(3))
    return Observation(proprio=p, goal=goal)


@pytest.mark.parametrize("role", ["follower", "leader"])
def test_controller_clips_scales_and_uses_the_role_goal(role):
    ctrl = ResidualPolicyController(role)
    a = np.zeros(ACTION_DIM)
    a[5] = 3.0  # clipped to 1 -> 0.05 rad
    a[29] = 0.5  # +0.25 m/s
    ctrl.set_action(a)
    goal = RobotCommand(0.4, 0.1, -0.2, 0.65)  # the episode's oracle goal: only the leader builds on it
    out = ctrl.act(_nominal_observation(goal))
    base = goal.as_array() if role == "leader" else RobotCommand().as_array()
    np.testing.assert_allclose(out.command.as_array(), base + [0.25, 0.0, 0.0, 0.0])
    assert out.dq_residual_rad[5] == pytest.approx(0.05) and np.count_nonzero(out.dq_residual_rad) == 1
    assert set(out.hand_wrench_world) == {"left", "right"}  # the proprioceptive estimate
    with pytest.raises(ValueError, match="NaN"):
        ctrl.set_action(np.full(ACTION_DIM, np.nan))


def test_episode_draws_are_deterministic_and_cover_the_mix():
    cfg = CollabEnvConfig()
    assert episode_config(cfg, 1, 2, 3) == episode_config(cfg, 1, 2, 3)
    assert episode_config(cfg, 1, 2, 3).seed != episode_config(cfg, 0, 2, 3).seed
    assert episode_config(cfg, 1, 2, 3).seed != episode_config(cfg, 1, 3, 3).seed
    draws = [episode_config(cfg, 0, 0, k) for k in range(200)]
    share_random = np.mean([d.scenario == "random" for d in draws])
    assert 0.38 < share_random < 0.62  # 50 % +- 3.4 sigma of a binomial(200, 0.5)
    assert {d.scenario for d in draws} == {"random", *cfg.carry_scenarios}
    assert {d.object for d in draws} == set(cfg.objects)
    assert all(d.randomize and d.duration_s == 20.0 and 0.2 <= d.speed_mps <= 0.5 for d in draws)
    with pytest.raises(ValueError, match="role"):
        CollabEnvConfig(role="boss")


def test_diverged_state_gives_the_termination_penalty_only():
    x = rw.RewardInputs(np.array([np.nan, 0.0]), np.zeros(2), 0.0, 0.0, 0.0, 0.8, 0.8, np.zeros(2), np.zeros(33),
                        np.zeros(33), np.zeros(29), -np.ones(29), np.ones(29), np.zeros(29), True)
    total, terms = env_mod.safe_total_reward(x, rw.RewardWeights())
    assert total == -10.0 and terms["termination"] == -10.0 and terms["lin_vel_tracking"] == 0.0


# -- observation histories ---------------------------------------------------------------------------
def _proprio(value: float):
    return SimpleNamespace(joint_pos_rad=np.full(29, value), joint_vel_radps=np.full(29, 2 * value),
                           gravity_root=np.array([0.0, 0.0, -1.0]), gyro_root_radps=np.zeros(3),
                           base_pos_world_m=np.zeros(3), quat_world_root_wxyz=np.array([1.0, 0, 0, 0]))


def test_policy_observer_history_order_shapes_and_groups():
    observer = obs_mod.PolicyObserver(np.full(29, 0.5), student_history=25, teacher_history=10)
    assert observer.dims == {"student": 2675, "teacher": 1290, "critic": 1290}
    prev, goal = np.zeros(33), np.array([0, 0, 0, 0.72])
    for v in (1.0, 2.0, 3.0):
        out = observer.observe(_proprio(v), None, prev, goal)
    frames = out["student"].reshape(25, 107)
    # joint positions relative to the nominal 0.5: the first frame (1.0) filled the history at reset,
    # then 2.0 and 3.0 were pushed: oldest first, newest last
    np.testing.assert_allclose(frames[:23, 0], 0.5)
    np.testing.assert_allclose(frames[23:, 0], [1.5, 2.5])
    np.testing.assert_allclose(frames[-1, 29:58], 6.0)  # joint velocities of the newest frame
    np.testing.assert_allclose(frames[-1, -10:-6], goal)
    np.testing.assert_array_equal(frames[:, -6:], 0.0)  # no hand-wrench estimate given: zero forces
    teacher = out["teacher"].reshape(10, 129)
    np.testing.assert_array_equal(teacher[:, :107], frames[-10:])  # same proprio frames, last 10
    np.testing.assert_array_equal(teacher[:, 107:], 0.0)  # no object: zero privileged frame
    np.testing.assert_array_equal(out["critic"], out["teacher"])
    observer.reset()
    again = observer.observe(_proprio(7.0), None, prev, goal)["student"].reshape(25, 107)
    np.testing.assert_allclose(again[:, 0], 6.5)  # a reset refills the whole history


# -- one env in this process -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_env():
    return CollabEnv(SHORT, env_index=0)


def test_env_rewards_from_the_sim_and_timeout(short_env):
    env = short_env
    obs = env.reset(0)
    assert {k: v.shape for k, v in obs.items()} == {"student": (2675,), "teacher": (1290,), "expert": (33,)}
    results = [env.step(np.zeros(ACTION_DIM)) for _ in range(10)]
    assert all(not r.terminated and not r.time_out for r in results[:9])
    last = results[-1]
    assert last.time_out and not last.terminated and last.episode is not None
    assert last.episode[0] == pytest.approx(0.2) and last.episode[1] == 0.0  # length 0.2 s, no fall
    for r in results:
        terms = dict(zip(env_mod.REWARD_TERMS, r.terms))
        assert r.reward == pytest.approx(sum(terms.values()))
        assert 0.0 < terms["lin_vel_tracking"] <= 1.0 and terms["termination"] == 0.0
        assert terms["action_rate"] == 0.0  # zero actions throughout
    assert env.counters().tolist() == [0, 2, env.episodes_total]  # auto-reset started episode 2 of epoch 0


def test_env_flags_the_steps_at_which_the_walk_reference_plans_footsteps():
    """`command_replanned` is True exactly at the policy steps during which the walk reference made a
    footstep plan (its `plans_made` counter moved): about once per gait step of a walking episode
    (the expert's actions: a follower's goal is to stand, its residual makes it walk)."""
    env = CollabEnv(CollabEnvConfig(duration_s=4.0), env_index=0)
    obs = env.reset(0)
    flags, moved = [], []
    for _ in range(190):
        before = env.sim.wbc.walk.plans_made
        r = env.step(obs["expert"].astype(float))
        obs = r.obs
        if r.episode is not None:
            break
        flags.append(r.command_replanned)
        moved.append(env.sim.wbc.walk.plans_made != before)
        assert r.scalars()[env_mod.STEP_SCALAR_HEAD.index("command_replanned")] == float(r.command_replanned)
    assert flags == moved
    steps = len(flags) * env.cfg.policy_dt_s
    assert 0.5 * steps / 0.8 <= sum(flags) <= steps / 0.3 + 1  # a gait step (two supports) of 0.3-0.8 s


def test_env_fall_is_a_termination_with_penalty(short_env, monkeypatch):
    env = short_env
    env.reset(0)
    monkeypatch.setattr(env.sim, "failure", lambda: "fell: test")
    started = env.episodes_total
    r = env.step(np.zeros(ACTION_DIM))
    assert r.terminated and not r.time_out and r.episode[1] == 1.0
    assert dict(zip(env_mod.REWARD_TERMS, r.terms))["termination"] == -10.0
    assert env.episodes_total == started + 1 and env.sim.reason is None  # a fresh episode


def test_deployed_controller_sees_what_the_training_env_saw(short_env):
    """`PolicyController` in a plain EpisodeSim acts exactly as the policy in the training env."""
    from hybrid_cola.learning.policy import PolicyController, PolicyMeta, PolicyNetwork
    from hybrid_cola.sim.episode import EpisodeSim

    torch.manual_seed(0)
    meta = PolicyMeta("student", 2675, ACTION_DIM, (16,), "elu", True, "follower", 25, 0.02, ResidualActionConfig())
    net = PolicyNetwork(meta).eval()
    env = short_env
    obs = env.reset(5)
    trained = []
    for _ in range(8):
        with torch.no_grad():
            a = net(torch.from_numpy(obs["student"]).unsqueeze(0))[0].double().numpy()
        trained.append(np.clip(a, -1, 1))
        obs = env.step(a).obs
    assert np.abs(trained[-1]).max() > 0.05  # the network does act

    ctrl = PolicyController("student", net)
    applied = []
    ctrl.set_action = lambda a, _set=ctrl.set_action: applied.append(_set(a)) or applied[-1]
    sim = EpisodeSim(episode_config(SHORT, 0, 5, 0), controller=ctrl)
    for _ in range(8 * env._physics_per_policy):
        sim.physics_step()
    assert len(applied) == 8
    np.testing.assert_allclose(np.array(applied), np.array(trained), atol=1e-6)


# -- the vector env on 2 worker processes ------------------------------------------------------------
@pytest.fixture(scope="module")
def vec_env():
    from hybrid_cola.learning.vec_env import CollabVecEnv

    env = CollabVecEnv(SHORT, num_envs=2)
    yield env
    env.close()


def test_vec_env_contract_shapes_dones_and_counters(vec_env):
    env = vec_env
    assert env.num_envs == 2 and env.num_actions == 33 and env.max_episode_length == 10
    obs = env.reset_all(0)
    assert obs.batch_size == torch.Size([2])
    assert {k: tuple(v.shape) for k, v in obs.items()} == {"student": (2, 2675), "teacher": (2, 1290),
                                                           "expert": (2, 33), "critic": (2, 1290),
                                                           "command_replanned": (2, 1)}
    assert obs["command_replanned"].tolist() == [[0.0], [0.0]]  # after a reset
    assert obs["student"].dtype == torch.float32 and torch.equal(obs["critic"], obs["teacher"])
    torch.testing.assert_close(env.get_observations()["student"], obs["student"])
    for k in range(10):
        obs, rewards, dones, extras = env.step(torch.zeros(2, 33))
        assert rewards.shape == (2,) and rewards.dtype == torch.float32 and torch.isfinite(rewards).all()
        assert dones.dtype == torch.long and extras["time_outs"].dtype == torch.bool
        assert extras["command_replanned"].dtype == torch.bool
        assert obs["command_replanned"].flatten().tolist() == extras["command_replanned"].float().tolist()
        assert set(extras["log"]) >= {f"/reward/{t}" for t in env_mod.REWARD_TERMS}
        if k < 9:
            assert dones.tolist() == [0, 0] and env.episode_length_buf.tolist() == [k + 1, k + 1]
    assert dones.tolist() == [1, 1] and extras["time_outs"].tolist() == [True, True]  # the 0.2 s timeout
    assert env.episode_length_buf.tolist() == [0, 0]
    torch.testing.assert_close(extras["log"]["/episode/length_s"], torch.tensor([0.2, 0.2]))
    assert extras["log"]["/episode/fell"].tolist() == [0.0, 0.0]
    assert env.counters()[:, :2].tolist() == [[0, 2], [0, 2]]  # auto-reset: episode 2 of epoch 0


def test_vec_env_is_deterministic_per_epoch(vec_env):
    env = vec_env
    gen = torch.Generator().manual_seed(1)
    actions = [0.3 * torch.randn(2, 33, generator=gen) for _ in range(4)]

    def rollout(epoch):
        out = [env.reset_all(epoch)["teacher"].clone()]
        for a in actions:
            obs, rewards, _, _ = env.step(a)
            out += [obs["teacher"].clone(), rewards.clone()]
        return out

    first, second, other = rollout(3), rollout(3), rollout(4)
    assert all(torch.equal(a, b) for a, b in zip(first, second))
    assert not torch.equal(first[0], other[0])  # another epoch draws other episodes
    assert not torch.equal(first[0][0], first[0][1])  # the two envs run different episodes


def test_worker_exception_is_a_clear_error_naming_the_env():
    from hybrid_cola.learning.vec_env import CollabVecEnv

    env = CollabVecEnv(SHORT, num_envs=1)
    actions = torch.zeros(1, 33)
    actions[0, 3] = float("nan")
    with pytest.raises(RuntimeError, match=r"learning env 0 failed: ValueError: residual action contains NaN"):
        env.step(actions)
    assert not env._procs[0].is_alive()  # the env closed its workers
    with pytest.raises(RuntimeError, match="closed"):
        env.step(torch.zeros(1, 33))


def test_vec_env_rows_match_an_in_process_env(vec_env):
    """The shared-memory rows carry exactly what `CollabEnv.step` returns (layout, dtypes, scalars)."""
    env = vec_env
    obs = env.reset_all(2)
    local = env_mod.CollabEnv(SHORT, env_index=1)
    local_obs = local.reset(2)
    for g in env_mod.WIRE_GROUPS:
        np.testing.assert_array_equal(obs[g][1].numpy(), local_obs[g])
    gen = torch.Generator().manual_seed(2)
    for _ in range(3):
        actions = 0.2 * torch.randn(2, 33, generator=gen)
        obs, rewards, dones, extras = env.step(actions)
        result = local.step(actions[1].double().numpy())
        for g in env_mod.WIRE_GROUPS:
            np.testing.assert_array_equal(obs[g][1].numpy(), result.obs[g])
        assert rewards[1].item() == np.float32(result.reward) and dones[1].item() == 0
        for j, term in enumerate(env_mod.REWARD_TERMS):
            assert extras["log"][f"/reward/{term}"][1].item() == np.float32(result.terms[j])


def test_split_envs_gives_contiguous_blocks_of_near_equal_size():
    assert env_worker.split_envs(5, 2) == [(0, 1, 2), (3, 4)]
    assert env_worker.split_envs(8, 2) == [(0, 1, 2, 3), (4, 5, 6, 7)]
    assert env_worker.split_envs(2, 2) == [(0,), (1,)]
    with pytest.raises(ValueError, match="num_workers"):
        env_worker.split_envs(2, 3)


def test_several_envs_per_worker_step_exactly_as_in_process_envs():
    """3 envs in 2 workers (envs 0, 1 in the first): each env's rows, rewards and counters are those of
    its own in-process `CollabEnv`; a worker error names the env that failed."""
    from hybrid_cola.learning.vec_env import CollabVecEnv

    with pytest.raises(ValueError, match="num_workers"):
        CollabVecEnv(SHORT, num_envs=2, num_workers=3)
    env = CollabVecEnv(SHORT, num_envs=3, num_workers=2)
    try:
        assert env.worker_envs == [(0, 1), (2,)] and len(env._procs) == 2
        obs = env.reset_all(1)
        local = [env_mod.CollabEnv(SHORT, env_index=i) for i in range(3)]
        local_obs = [e.reset(1) for e in local]
        for i in range(3):
            np.testing.assert_array_equal(obs["teacher"][i].numpy(), local_obs[i]["teacher"])
        gen = torch.Generator().manual_seed(3)
        for _ in range(12):  # crosses the 0.2 s episode end: auto-reset inside the worker
            actions = 0.2 * torch.randn(3, 33, generator=gen)
            obs, rewards, dones, _ = env.step(actions)
            for i in range(3):
                result = local[i].step(actions[i].double().numpy())
                np.testing.assert_array_equal(obs["student"][i].numpy(), result.obs["student"])
                assert rewards[i].item() == np.float32(result.reward)
                assert dones[i].item() == int(result.terminated or result.time_out)
        # [epoch, episode] as the local envs; episodes_total counts the vector env's first reset too
        np.testing.assert_array_equal(env.counters()[:, :2], np.stack([e.counters() for e in local])[:, :2])
        env.set_counters(np.array([[7, 0, 1], [8, 0, 2], [9, 0, 3]]))
        assert env.counters()[:, 0].tolist() == [7, 8, 9]
        bad = torch.zeros(3, 33)
        bad[1, 0] = float("nan")
        with pytest.raises(RuntimeError, match=r"learning env 1 failed: ValueError: residual action contains NaN"):
            env.step(bad)
    finally:
        env.close()


def test_wire_layout_covers_the_row_and_matches_the_env():
    dims = env_worker.wire_dims(SHORT)
    assert dims == env_mod.CollabEnv(SHORT).dims == {"student": 25 * 107, "teacher": 10 * 129, "expert": 33}
    layout = env_worker.wire_layout(dims)
    starts = [layout[g].start for g in (*env_mod.WIRE_GROUPS, "scalars")]
    stops = [layout[g].stop for g in (*env_mod.WIRE_GROUPS, "scalars")]
    assert starts[0] == 0 and starts[1:] == stops[:-1]  # contiguous, in WIRE_GROUPS order, scalars last
    assert stops[-1] == env_worker.wire_width(dims) == 2675 + 1290 + 33 + env_mod.STEP_SCALARS


def test_workers_are_pinned_one_per_core(vec_env):
    import os

    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("one core: nothing to pin")
    assert [os.sched_getaffinity(p.pid) for p in vec_env._procs] == [{cpus[0]}, {cpus[1]}]
