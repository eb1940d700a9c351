"""The shipped policy files: headers that match the observation layout, and a student that follows."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.learning import policy as policy_mod
from hybrid_cola.learning.learned_controllers import LEARNED
from hybrid_cola.learning.observations import PRIVILEGED_FRAME_DIM, PROPRIO_FRAME_DIM


@pytest.mark.parametrize("name, group, role", [("teacher", "teacher", "follower"), ("student", "student", "follower"),
                                               ("student-leader", "student", "leader"),
                                               ("teacher-leader", "teacher", "leader")])
def test_shipped_file_matches_the_observation_layout(name, group, role):
    path = policy_mod.CHECKPOINT_DIR / policy_mod.SHIPPED[name]
    assert path.is_file(), f"{path} is not shipped"
    ctrl = policy_mod.make_policy_controller(name)
    meta = ctrl.net.meta
    frame = PROPRIO_FRAME_DIM + (PRIVILEGED_FRAME_DIM if group == "teacher" else 0)
    assert (meta.obs_group, meta.role, meta.obs_dim) == (group, role, frame * meta.history)
    assert meta.history == (25 if group == "student" else 10) and meta.policy_dt_s == 0.02
    assert path.stat().st_size < 4_000_000  # small files


@pytest.mark.parametrize("name, walks", [("student", True), ("locomotion", False)])
def test_shipped_student_walks_with_the_partner(name, walks):
    """4 s of `straight` with the box: the follower gets a zero goal, so it walks only because it felt the pull
    (`locomotion`, the same zero command without a policy, steps in place)."""
    from hybrid_cola.registry import make_controller
    from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim

    cfg = EpisodeConfig(controller="wbc", scenario="straight", object="box", seed=0, duration_s=4.0, suite="collab",
                        speed_mps=0.3)
    sim = EpisodeSim(cfg, controller=make_controller(name))
    while not sim.physics_step():
        pass
    result = sim.result()
    assert not result.fell
    log = result.log
    late = log["t_s"] > 3.0
    speed = float(np.mean(log["vel_robot_xy_world_mps"][late, 0]))
    if walks:
        assert 0.15 < speed < 0.5  # the partner walks at 0.3 m/s from ~1.5 s; the robot moves with it
    else:
        assert abs(speed) < 0.1


@pytest.mark.parametrize("name", [n for n, e in LEARNED.items() if (policy_mod.CHECKPOINT_DIR / e.file).is_file()])
def test_every_shipped_file_holds_what_its_entry_says(name):
    """Each shipped file loads as its controller: group, role, network kind, history, action kind."""
    entry = LEARNED[name]
    meta = policy_mod.make_policy_controller(name).net.meta
    frame = PROPRIO_FRAME_DIM + (PRIVILEGED_FRAME_DIM if entry.obs_group == "teacher" else 0)
    assert (meta.obs_group, meta.role, meta.kind, meta.history) == (entry.obs_group, entry.role, entry.kind, entry.history)
    assert meta.obs_dim == frame * meta.history and meta.action.joint_scale_rad == (0.0 if entry.action == "goal" else 0.05)
    # small files: the largest is the 50-frame MLP (its first layer 5350 x 256), 5.7 MB
    assert (policy_mod.CHECKPOINT_DIR / entry.file).stat().st_size < 6_000_000
