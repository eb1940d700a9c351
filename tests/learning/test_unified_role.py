"""One policy for both roles (`--role unified`): the per-episode role schedule (seeded, within its
bounds, at the configured rates), and the training env giving the policy the leader's goal before
the switch and the follower's zero goal after it, with the controller applying the same role."""

from __future__ import annotations

import numpy as np
import pytest
from test_ablation import _obs
from test_networks import _meta, _save

from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig, role_at, role_schedule
from hybrid_cola.learning.observations import frame_dim
from hybrid_cola.learning.residual import ACTION_DIM, ResidualPolicyController
from hybrid_cola.robots.g1 import NUM_JOINTS
from hybrid_cola.types import RobotCommand

GOAL_START = 2 * NUM_JOINTS + 3 + 3 + ACTION_DIM  # the goal command's place in a policy frame (observations.py)


def test_single_role_envs_never_switch():
    for role in ("follower", "leader"):
        assert role_schedule(CollabEnvConfig(role=role), 3, 1, 7) == (role, None)


def test_unified_schedule_is_seeded_bounded_and_at_the_configured_rates():
    cfg = CollabEnvConfig(role="unified", duration_s=20.0, leader_fraction=0.5, role_switch_fraction=0.5)
    draws = [role_schedule(cfg, env, 0, k) for env in range(4) for k in range(100)]
    assert draws == [role_schedule(cfg, env, 0, k) for env in range(4) for k in range(100)]
    leaders = sum(first == "leader" for first, _ in draws) / len(draws)
    switches = [s for _, s in draws if s is not None]
    assert 0.4 < leaders < 0.6 and 0.4 < len(switches) / len(draws) < 0.6  # 400 draws: +-0.1 is 4 sigma
    assert min(switches) >= 2.0 and max(switches) <= 19.0  # SETTLE_S + 1 s .. 1 s before the end
    assert role_schedule(CollabEnvConfig(role="unified", leader_fraction=1.0, role_switch_fraction=0.0), 0, 0, 0) == ("leader", None)
    assert role_schedule(CollabEnvConfig(role="unified", leader_fraction=0.0, role_switch_fraction=0.0), 0, 0, 0) == ("follower", None)
    assert [role_at(("leader", 5.0), t) for t in (0.0, 4.99, 5.0, 9.0)] == ["leader", "leader", "follower", "follower"]
    assert role_at(("follower", None), 100.0) == "follower"
    with pytest.raises(ValueError, match="leader_fraction"):
        CollabEnvConfig(role="unified", leader_fraction=1.5)


def test_env_gives_the_leader_goal_then_the_follower_goal_after_the_switch():
    cfg = CollabEnvConfig(role="unified", duration_s=3.5, leader_fraction=1.0, role_switch_fraction=1.0,
                          random_fraction=0.0, carry_scenarios=("straight",), objects=("box",), state="true")
    env = CollabEnv(cfg)
    obs = env.reset()
    first, switch_s = env.roles
    assert first == "leader" and 2.0 <= switch_s <= 2.5
    frame = frame_dim("student")
    seen = []
    for _ in range(cfg.max_episode_length - 1):
        t = env.sim.t_s
        goal_obs = obs["student"][-frame + GOAL_START:-frame + GOAL_START + 4]
        oracle = env.sim.goal_command(t, env.sim.partner_reference(t)).as_array()
        seen.append((t, goal_obs.copy(), oracle, env.controller.role))
        obs = env.step(np.zeros(ACTION_DIM)).obs
    before = [(g, o, r) for t, g, o, r in seen if 1.5 < t < switch_s - 0.05]  # walking with the partner, still leading
    after = [(g, o, r) for t, g, o, r in seen if t > switch_s + 0.05]
    assert before and after
    for g, o, role in before[1:]:
        np.testing.assert_allclose(g, o, atol=1e-6)  # float32 observation of the oracle goal
        assert role == "leader"
    assert max(abs(o[0]) for _, o, _ in before) > 0.1  # the partner walks: the leader's goal moves
    for g, _, role in after[1:]:
        np.testing.assert_allclose(g, RobotCommand().as_array(), atol=1e-6)
        assert role == "follower"


def test_one_unified_file_runs_as_cola_follower_and_cola_leader(tmp_path):
    path, _ = _save(tmp_path / "cola.pt", _meta(25, role="unified"))
    follower = policy_mod.make_policy_controller("cola", path)
    leader = policy_mod.make_policy_controller("cola-leader", path)
    assert (follower.role, leader.role) == ("follower", "leader")
    goal = RobotCommand(vx_mps=0.4, wz_radps=0.2)
    follower.set_action(np.zeros(ACTION_DIM))
    leader.set_action(np.zeros(ACTION_DIM))
    obs = _obs()
    obs = type(obs)(proprio=obs.proprio, goal=goal)
    # the residual applied on top of each role's goal (zero action: the goal itself)
    assert ResidualPolicyController.act(follower, obs).command == RobotCommand()
    assert ResidualPolicyController.act(leader, obs).command == goal
    single, _ = _save(tmp_path / "student.pt", _meta(25, role="follower"))
    with pytest.raises(policy_mod.CheckpointError, match="'cola' needs a unified student"):
        policy_mod.make_policy_controller("cola", single)


def test_shipped_unified_policy_follows_then_leads_when_its_role_switches():
    """A 3.5 s lead episode (straight, box, the goal ramping to 0.4 m/s from 1 s on) with the shipped cola.pt run as
    a follower until 2 s and as a leader after: as a follower it does not walk off (the partner does
    not pull), as a leader it commands the goal's speed."""
    from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim

    ctrl = policy_mod.make_policy_controller("cola")
    switch_s = 2.0

    class Switching:
        name, needs_wrist_ft, needs_privileged, command_preview = "cola", False, False, False
        last_estimate_world = ctrl.last_estimate_world

        commands: list[tuple[float, float]] = []  # (t s, the vx the policy commands the WBC)

        def act(self, obs):
            ctrl.role = "follower" if obs.proprio.t_s < switch_s else "leader"
            action = ctrl.act(obs)
            self.last_estimate_world = ctrl.last_estimate_world
            self.commands.append((float(obs.proprio.t_s), action.command.vx_mps))
            return action

    cfg = EpisodeConfig(controller="cola", scenario="straight", object="box", seed=5, duration_s=3.5, suite="lead",
                        speed_mps=0.4, randomize=True, partner_mode="follower", state="true")
    switching = Switching()
    result = EpisodeSim(cfg, switching).run()
    assert not result.fell, result.failure_reason
    t, vx_cmd = np.array(switching.commands).T
    following = vx_cmd[(t > 1.5) & (t < switch_s)]
    leading = vx_cmd[t > switch_s + 0.5]
    # measured: 0.11 m/s while following, 0.28 m/s while leading towards the goal's 0.4 m/s
    assert np.abs(following).mean() < 0.2 and leading.mean() > 0.2, (np.abs(following).mean(), leading.mean())
    assert leading.mean() - np.abs(following).mean() > 0.1
