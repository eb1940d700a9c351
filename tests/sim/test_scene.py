"""The MuJoCo scene: layout and indices, initial placement, grasp welds, partner actuators,
object/partner state read-outs, terrain, and a short physical hold."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest

from hybrid_cola.robots import g1
from hybrid_cola.sim import scene as sc
from hybrid_cola.sim import scene_state as ss
from hybrid_cola.sim.objects import OBJECTS, get_object

G = sc.GRAVITY_MPS2
OBJECT_NAMES = ("box", "rod", "stretcher", "desk")


@functools.cache
def cached_scene(object_name: str | None, terrain: str = "flat"):
    """Scenes are reset by each test that uses them (tests must not rely on another's state)."""
    return sc.build_scene(sc.SceneConfig(object_name=object_name, terrain=terrain))


def fresh(object_name: str | None, terrain: str = "flat"):
    scene = cached_scene(object_name, terrain)
    sc.reset(scene)
    return scene


def hold_joints_pd(scene, q_target_rad: np.ndarray) -> None:
    """Test utility: joint PD (kp 500) -> motor torques clamped to the effort limits.

    kd is 10 on the strong joints (effort >= 50 N m: legs, waist yaw) and 0.5 on the light ones
    (arms, wrists, waist roll/pitch): the explicit damping term chatters once kd dt / I approaches
    2 (I ~ 0.005-0.02 kg m^2 on the light joints); these values hold at 400 Hz and at 200 Hz physics.
    """
    effort_Nm = g1.load_g1().effort_limits_Nm
    kd = np.where(effort_Nm >= 50.0, 10.0, 0.5)
    d = scene.data
    tau_Nm = 500.0 * (q_target_rad - d.qpos[7:36]) - kd * d.qvel[6:35]
    d.ctrl[scene.robot_ctrl] = np.clip(tau_Nm, -effort_Nm, effort_Nm)


def world_wrist_forces_N(scene) -> np.ndarray:
    """(2, 3) wrist F/T forces (left, right) rotated from the sensor site frame into the world."""
    m, d = scene.model, scene.data
    out = []
    for side, adr in zip(sc.SIDES, scene.wrist_force_adr):
        site_id = m.sensor(f"{side}_wrist_force").objid[0]
        out.append(d.site_xmat[site_id].reshape(3, 3) @ d.sensordata[adr:adr + 3])
    return np.array(out)


# --- objects ---------------------------------------------------------------------------------

def test_object_registry_numbers():
    assert tuple(OBJECTS) == OBJECT_NAMES
    assert get_object("box").size_xyz_m == (0.6, 0.4, 0.3) and get_object("box").mass_kg == 5.0
    assert get_object("rod").size_xyz_m == (1.6, 0.04, 0.04) and get_object("rod").mass_kg == 1.0
    assert get_object("stretcher").size_xyz_m == (2.0, 0.55, 0.05) and get_object("stretcher").mass_kg == 8.0
    assert get_object("desk").size_xyz_m == (1.2, 0.6, 0.05) and get_object("desk").mass_kg == 10.0
    np.testing.assert_allclose(get_object("stretcher").half_size_xyz_m, [1.0, 0.275, 0.025])
    with pytest.raises(ValueError, match=r"unknown object 'x'; choose from box, rod, stretcher, desk"):
        get_object("x")


@pytest.mark.parametrize("kwargs, field", [
    ({"terrain": "stairs"}, "terrain"),
    ({"timestep_s": 0.0}, "timestep_s"),
    ({"weld_torquescale": 1.5}, "weld_torquescale"),
    ({"object_mass_scale": -1.0}, "object_mass_scale"),
    ({"grasp_inset_m": 0.3}, "grasp_inset_m"),  # box is 0.6 m long
    ({"weld_timeconst_s": 0.003}, "weld_timeconst_s"),  # < 2 timesteps
    ({"friction_cone": "round"}, "friction_cone"),
    ({"impratio": 0.5}, "impratio"),
    ({"impratio": float("nan")}, "impratio"),
])
def test_scene_config_rejects_bad_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        sc.SceneConfig(**kwargs)
    with pytest.raises(ValueError, match="unknown object 'chair'"):
        sc.SceneConfig(object_name="chair")


# --- layout and reset ------------------------------------------------------------------------

def test_robot_is_first_and_partner_indices():
    scene = fresh("box")
    m, desc = scene.model, g1.load_g1()
    assert (m.nq, m.nv, m.nu) == (36 + 6, 35 + 6, 29 + 4)
    assert [m.joint(i).name for i in range(30)] == ["floating_base", *desc.joint_names]
    assert [m.actuator(i).name for i in range(29)] == [n.replace("_joint", "_motor") for n in desc.joint_names]
    np.testing.assert_array_equal(scene.partner.actuator_ids, [29, 30, 31, 32])
    np.testing.assert_array_equal(scene.partner.qpos_adr, [36, 37, 38, 39])
    np.testing.assert_array_equal(scene.partner.qvel_adr, [35, 36, 37, 38])
    np.testing.assert_array_equal(scene.object.hinge_qpos_adr, [40, 41])
    np.testing.assert_allclose(m.actuator_ctrlrange[29:], [[-300, 300]] * 3 + [[-10, 10]])
    np.testing.assert_allclose(m.actuator_gear[29:, 0], 1.0)
    # Passive pitch/roll hinges: damping 2 N m s/rad, +-30 deg; slides undamped.
    np.testing.assert_allclose(m.dof_damping[[39, 40]], 2.0)
    np.testing.assert_allclose(m.jnt_range[m.joint("object_pitch").id], np.deg2rad([-30, 30]))
    np.testing.assert_allclose(m.dof_damping[35:38], 0.0)
    assert scene.robot_qpos == slice(0, 36) and scene.robot_qvel == slice(0, 35) and scene.robot_ctrl == slice(0, 29)


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_reset_places_object_in_hands_and_feet_on_ground(name):
    scene = fresh(name)
    m, d, spec = scene.model, scene.data, get_object(name)
    inset_m = scene.config.grasp_inset_m
    # Feet: sole sites at z = 0, pelvis at the origin, upright.
    np.testing.assert_allclose([d.site_xpos[i][2] for i in scene.foot_site_ids], 0.0, atol=1e-9)
    np.testing.assert_allclose(d.qpos[[0, 1]], 0.0)
    np.testing.assert_allclose(d.qpos[3:7], [1, 0, 0, 0])
    np.testing.assert_allclose(d.qpos[7:36], g1.load_g1().nominal_joint_pos_rad())
    # Grasp: hand sites on their grasp points, weld residuals zero.
    assert np.all(ss.grasp_error_m(scene) < 1e-3)
    assert np.all(np.abs(d.efc_pos[:d.ne]) < 1e-9) and d.ne == 12
    hands_m = np.array([d.site_xpos[i] for i in scene.hand_site_ids])
    robot_end_m = d.site_xpos[scene.object.robot_end_site_id]
    np.testing.assert_allclose(robot_end_m, hands_m.mean(axis=0), atol=1e-9)
    # Level object along +x; partner end (L - inset) ahead of the grasp line; the -x face inset behind it.
    partner_end_m = d.site_xpos[scene.object.partner_end_site_id]
    np.testing.assert_allclose(partner_end_m - robot_end_m, [spec.length_m - inset_m, 0, 0], atol=1e-9)
    np.testing.assert_allclose(d.xmat[scene.object.body_id].reshape(3, 3), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(d.xipos[scene.object.body_id], partner_end_m - [spec.length_m / 2, 0, 0], atol=1e-9)
    # Masses and the partner's share: own 1 kg + lever share (L/2 - inset) / (L - inset).
    assert m.body_mass[scene.object.body_id] == pytest.approx(spec.mass_kg)
    assert m.body_mass[scene.partner.body_id] == pytest.approx(1.0)
    share = (spec.length_m / 2 - inset_m) / (spec.length_m - inset_m)
    assert scene.supported_mass_kg == pytest.approx(1.0 + share * spec.mass_kg)
    # No collisions for the object and the partner.
    for body_id in (scene.object.body_id, scene.partner.body_id):
        geoms = np.nonzero(m.geom_bodyid == body_id)[0]
        assert len(geoms) > 0 and np.all(m.geom_contype[geoms] == 0) and np.all(m.geom_conaffinity[geoms] == 0)


def test_supported_mass_box_by_hand():
    # box: 1 kg partner + 5 kg * (0.30 - 0.05) / (0.60 - 0.05)
    assert sc.supported_mass_kg(sc.SceneConfig(object_name="box")) == pytest.approx(1.0 + 5.0 * 0.25 / 0.55)
    assert sc.supported_mass_kg(sc.SceneConfig(object_name="box", grasp_inset_m=0.0)) == pytest.approx(3.5)
    assert sc.supported_mass_kg(sc.SceneConfig(object_name=None)) == 0.0


def test_reset_to_another_configuration_rewrites_the_grasp():
    scene = fresh("rod")
    desc = g1.load_g1()
    q = desc.nominal_joint_pos_rad()
    q[desc.joint_index("left_elbow_joint")] += 0.3
    q[desc.joint_index("right_shoulder_pitch_joint")] -= 0.2
    q[desc.joint_index("left_knee_joint")] += 0.2  # the left sole rises: the lower (right) one is at z = 0
    sc.reset(scene, q)
    d = scene.data
    assert np.all(ss.grasp_error_m(scene) < 1e-9)
    assert np.all(np.abs(d.efc_pos[:d.ne]) < 1e-9)
    feet_z_m = [d.site_xpos[i][2] for i in scene.foot_site_ids]
    assert min(feet_z_m) == pytest.approx(0.0, abs=1e-9) and feet_z_m[0] > 0.005
    hands_m = np.array([d.site_xpos[i] for i in scene.hand_site_ids])
    np.testing.assert_allclose(d.site_xpos[scene.object.robot_end_site_id], hands_m.mean(axis=0), atol=1e-9)
    sc.reset(scene)  # back to the default pose
    np.testing.assert_allclose(d.qpos[7:36], desc.nominal_joint_pos_rad())
    assert np.all(ss.grasp_error_m(scene) < 1e-9)


def test_randomised_quantities_reach_the_model():
    base = cached_scene("box")
    cfg = sc.SceneConfig(object_name="box", object_mass_scale=1.2, base_mass_offset_kg=2.0, friction=0.7)
    scene = sc.build_scene(cfg)
    m = scene.model
    pelvis = m.body("pelvis").id
    assert m.body_mass[pelvis] == pytest.approx(base.model.body_mass[pelvis] + 2.0)
    assert m.body_mass[scene.object.body_id] == pytest.approx(6.0)
    assert scene.supported_mass_kg == pytest.approx(1.0 + 6.0 * 0.25 / 0.55)
    assert m.geom("floor").friction[0] == pytest.approx(0.7)
    foot_geoms = np.nonzero((m.geom_contype == 1) & (m.geom_conaffinity == 0))[0]  # the foot spheres
    assert len(foot_geoms) == 8 and np.allclose(m.geom_friction[foot_geoms, 0], 0.7)
    assert (m.opt.cone, m.opt.impratio) == (mujoco.mjtCone.mjCONE_ELLIPTIC, 100.0)  # the defaults
    pyramidal = sc.build_scene(sc.SceneConfig(object_name=None, friction_cone="pyramidal", impratio=1.0)).model
    assert (pyramidal.opt.cone, pyramidal.opt.impratio) == (mujoco.mjtCone.mjCONE_PYRAMIDAL, 1.0)


def test_robot_only_scene():
    scene = fresh(None)
    assert (scene.model.nq, scene.model.nv, scene.model.nu) == (36, 35, 29)
    assert scene.partner is None and scene.object is None and scene.supported_mass_kg == 0.0
    np.testing.assert_allclose([scene.data.site_xpos[i][2] for i in scene.foot_site_ids], 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="no object"):
        ss.partner_state(scene)


# --- actuators and state read-outs -----------------------------------------------------------

def test_partner_actuator_force_is_the_commanded_wrench():
    scene = fresh("box")
    m, d = scene.model, scene.data
    ss.set_partner_wrench(scene, np.array([20.0, -12.0, 30.0]), 2.5)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.actuator_force[scene.partner.actuator_ids], [20.0, -12.0, 30.0, 2.5])
    np.testing.assert_allclose(d.qfrc_actuator[scene.partner.qvel_adr], [20.0, -12.0, 30.0, 2.5])
    force_N, torque_Nm = ss.partner_actuator_force(scene)
    np.testing.assert_allclose(force_N, [20.0, -12.0, 30.0])
    assert torque_Nm == pytest.approx(2.5)
    assert np.hypot(*force_N[:2]) == pytest.approx(np.hypot(20.0, 12.0))  # the human-effort signal
    ss.set_partner_wrench(scene, np.array([500.0, 0.0, -400.0]), 50.0)  # clamped by ctrlrange
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.actuator_force[scene.partner.actuator_ids], [300.0, 0.0, -300.0, 10.0])


def test_object_and_partner_state_match_mujoco_kinematics():
    scene = fresh("desk")
    m, d = scene.model, scene.data
    rng = np.random.default_rng(0)
    d.qpos[scene.partner.qpos_adr] += [0.1, -0.2, 0.05, 0.4]
    d.qpos[scene.object.hinge_qpos_adr] = [0.2, -0.3]
    d.qvel[:] = rng.normal(size=m.nv)
    mujoco.mj_forward(m, d)
    st = ss.object_state(scene)
    np.testing.assert_allclose(st.rot_world_object, d.xmat[scene.object.body_id].reshape(3, 3), atol=1e-12)
    np.testing.assert_allclose(st.pos_com_world_m, d.xipos[scene.object.body_id], atol=1e-12)
    np.testing.assert_allclose(st.pos_robot_end_world_m, d.site_xpos[scene.object.robot_end_site_id], atol=1e-12)
    np.testing.assert_allclose(st.pos_partner_end_world_m, d.site_xpos[scene.object.partner_end_site_id], atol=1e-12)
    assert (st.yaw_rad, st.pitch_rad, st.roll_rad) == pytest.approx((0.4, 0.2, -0.3))
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, scene.object.body_id, vel, 0)
    np.testing.assert_allclose(st.angvel_world_radps, vel[:3], atol=1e-12)
    for site_id, lin in ((scene.object.robot_end_site_id, st.vel_robot_end_world_mps),
                         (scene.object.partner_end_site_id, st.vel_partner_end_world_mps)):
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, site_id, vel, 0)
        np.testing.assert_allclose(lin, vel[3:], atol=1e-12)
    sensor_adr = m.sensor("object_robot_end_vel").adr[0]
    np.testing.assert_allclose(st.vel_robot_end_world_mps, d.sensordata[sensor_adr:sensor_adr + 3], atol=1e-12)
    ps = ss.partner_state(scene)
    np.testing.assert_allclose(ps.pos_end_world_m, st.pos_partner_end_world_m)
    np.testing.assert_allclose(ps.vel_end_world_mps, d.qvel[scene.partner.qvel_adr[:3]])
    assert ps.yaw_object_rad == pytest.approx(0.4) and ps.ground_height_m == 0.0
    assert ps.yaw_rate_object_radps == pytest.approx(d.qvel[scene.partner.qvel_adr[3]])


# --- physics ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["box", "desk"])
def test_joint_hold_keeps_the_object_in_the_hands(name):
    """0.5 s with stiff joint PD and the partner pushing up with its supported weight."""
    scene = fresh(name)
    m, d = scene.model, scene.data
    q0 = scene.q_init_joints_rad
    start = ss.object_state(scene)
    grasp_err_max_m = 0.0
    for _ in range(round(0.5 / m.opt.timestep)):
        hold_joints_pd(scene, q0)
        ss.set_partner_wrench(scene, np.array([0.0, 0.0, scene.supported_mass_kg * G]), 0.0)
        mujoco.mj_step(m, d)
        grasp_err_max_m = max(grasp_err_max_m, ss.grasp_error_m(scene).max())
    mujoco.mj_forward(m, d)
    end = ss.object_state(scene)
    assert grasp_err_max_m < 5e-3  # the welds hold (measured 2.5 mm with the 10 kg desk)
    assert end.pos_robot_end_world_m[2] - start.pos_robot_end_world_m[2] > -0.015  # no drop
    assert np.all(np.abs(end.pos_partner_end_world_m - start.pos_partner_end_world_m) < 0.025)
    assert abs(end.pitch_rad) < 0.02 and abs(end.roll_rad) < 0.01
    assert np.linalg.norm(end.vel_robot_end_world_mps) < 0.1
    # The wrist F/T sensors carry the robot's share of the object plus the two rubber hands.
    spec = get_object(name)
    robot_share_N = (spec.mass_kg - (scene.supported_mass_kg - scene.config.partner_mass_kg)) * G
    hands_N = sum(m.body_mass[b] for b in scene.hand_body_ids) * G
    assert world_wrist_forces_N(scene)[:, 2].sum() == pytest.approx(robot_share_N + hands_N, rel=0.05)
    # Only the foot spheres touch the ground.
    floor_id = m.geom("floor").id
    contacts = [(d.contact[i].geom1, d.contact[i].geom2) for i in range(d.ncon)]
    assert len(contacts) > 0
    for g1_id, g2_id in contacts:
        assert floor_id in (g1_id, g2_id)
        other = g2_id if g1_id == floor_id else g1_id
        assert m.body(m.geom_bodyid[other]).name in ("left_ankle_roll_link", "right_ankle_roll_link")


# --- terrain ---------------------------------------------------------------------------------

def ground_height_by_ray_m(scene, x_m: float, y_m: float = 3.0) -> float:
    """Height of the first static geom hit by a vertical ray at (x, y), from z = 5 m."""
    geom_id = np.zeros(1, dtype=np.int32)
    dist_m = mujoco.mj_ray(scene.model, scene.data, np.array([x_m, y_m, 5.0]), np.array([0.0, 0.0, -1.0]),
                           None, 1, -1, geom_id)
    assert dist_m >= 0.0
    return 5.0 - dist_m


def test_slope_terrain_height():
    scene = fresh("box", "slope")
    expected_m = np.tan(np.deg2rad(10.0)) * 1.0  # 0.1763 m at x = 2 m (ramp starts at x = 1 m)
    assert ground_height_by_ray_m(scene, 2.0) == pytest.approx(expected_m, abs=1e-6)
    assert ground_height_by_ray_m(scene, 4.0) == pytest.approx(3.0 * np.tan(np.deg2rad(10.0)), abs=1e-6)
    assert ground_height_by_ray_m(scene, 0.5) == pytest.approx(0.0, abs=1e-9)
    assert ground_height_by_ray_m(scene, 1.0 + 1e-4) == pytest.approx(1e-4 * np.tan(np.deg2rad(10.0)), abs=1e-6)
    assert sc.terrain_height_m(scene.config, 2.0) == pytest.approx(expected_m)
    assert sc.terrain_height_m(scene.config, -3.0) == 0.0
    flat = fresh("box")
    assert ground_height_by_ray_m(flat, 2.0) == pytest.approx(0.0, abs=1e-9)
    assert sc.terrain_height_m(flat.config, 2.0) == 0.0
    # The partner reports the ground below its end (rod end at x ~ 1.65 m on the slope).
    rod = sc.build_scene(sc.SceneConfig(object_name="rod", terrain="slope"))
    ps = ss.partner_state(rod)
    assert ps.ground_height_m == pytest.approx((ps.pos_end_world_m[0] - 1.0) * np.tan(np.deg2rad(10.0)))
    assert ps.ground_height_m > 0.1
