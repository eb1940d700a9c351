"""MuJoCo (`g1_mjspec`) and Pinocchio/PlaCo (`pinocchio_model`, `placo_robot`) describe the same G1.

Checked on the robot alone: joint names and order, limits, efforts, armature, total mass, the
hand/foot frames at random configurations and base poses, the joint-space mass matrix, and the
qpos/qvel convention converters.
"""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hybrid_cola.robots import g1
from hybrid_cola.robots.models import g1_mjspec, mj_qpos_to_pin, mj_qvel_to_pin, pinocchio_model, placo_robot

FRAMES = ("left_hand", "right_hand", "left_foot", "right_foot")
NUM_CONFIGS = 5


@pytest.fixture(scope="module")
def desc():
    return g1.load_g1()


@pytest.fixture(scope="module")
def mj_model(desc):
    return g1_mjspec(desc).compile()


@pytest.fixture(scope="module")
def pin_model(desc):
    model, _ = pinocchio_model(desc)
    return model


def random_qpos(desc, rng: np.random.Generator) -> np.ndarray:
    """MuJoCo qpos (36,): random base position/orientation, joints uniform within their limits."""
    quat_wxyz = rng.normal(size=4)
    quat_wxyz /= np.linalg.norm(quat_wxyz)
    joints = rng.uniform(desc.lower_limits_rad, desc.upper_limits_rad)
    return np.concatenate([rng.uniform(-1.0, 1.0, 3), quat_wxyz, joints])


def random_configs(desc, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [random_qpos(desc, rng) for _ in range(NUM_CONFIGS)]


def test_joint_names_and_order(desc, mj_model, pin_model):
    mj_joints = [mj_model.joint(i).name for i in range(mj_model.njnt)]
    assert mj_joints == ["floating_base", *desc.joint_names]
    assert mj_model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert list(pin_model.names) == ["universe", "root_joint", *desc.joint_names]
    assert (mj_model.nq, mj_model.nv, mj_model.nu) == (36, 35, 29) == (pin_model.nq, pin_model.nv, 29)
    # qpos/qvel addresses line up: joint i is qpos[7 + i] / qvel[6 + i] in both models.
    for i, name in enumerate(desc.joint_names):
        assert mj_model.joint(name).qposadr[0] == 7 + i == pin_model.idx_qs[pin_model.getJointId(name)]
        assert mj_model.joint(name).dofadr[0] == 6 + i == pin_model.idx_vs[pin_model.getJointId(name)]
    motors = [mj_model.actuator(i) for i in range(mj_model.nu)]
    assert [mj_model.joint(a.trnid[0]).name for a in motors] == list(desc.joint_names)
    assert [a.name for a in motors] == [n.replace("_joint", "_motor") for n in desc.joint_names]


def test_joint_limits_efforts_and_armature(desc, mj_model, pin_model):
    np.testing.assert_allclose(mj_model.jnt_range[1:, 0], desc.lower_limits_rad, atol=1e-12)
    np.testing.assert_allclose(mj_model.jnt_range[1:, 1], desc.upper_limits_rad, atol=1e-12)
    np.testing.assert_allclose(pin_model.lowerPositionLimit[7:], desc.lower_limits_rad, atol=1e-12)
    np.testing.assert_allclose(pin_model.upperPositionLimit[7:], desc.upper_limits_rad, atol=1e-12)
    assert np.all(mj_model.jnt_limited[1:] == 1)
    # Motors: ctrl = torque clamped to +- the URDF effort limit.
    np.testing.assert_allclose(mj_model.actuator_ctrlrange[:, 0], -desc.effort_limits_Nm)
    np.testing.assert_allclose(mj_model.actuator_ctrlrange[:, 1], desc.effort_limits_Nm)
    np.testing.assert_allclose(mj_model.actuator_gear[:, 0], 1.0)
    np.testing.assert_allclose(pin_model.effortLimit[6:], desc.effort_limits_Nm)
    # Knee (139 N m) and hip pitch (88 N m) effort classes, as in the URDF.
    assert desc.effort_limits_Nm[desc.joint_index("left_knee_joint")] == 139.0
    assert desc.effort_limits_Nm[desc.joint_index("left_hip_pitch_joint")] == 88.0
    np.testing.assert_allclose(mj_model.dof_armature[6:], desc.armature_kgm2, atol=1e-12)
    np.testing.assert_allclose(pin_model.armature[6:], desc.armature_kgm2, atol=1e-12)
    np.testing.assert_allclose(mj_model.dof_armature[:6], 0.0)


def test_total_mass(desc, mj_model, pin_model):
    mj_mass_kg = float(mj_model.body_mass.sum())
    assert mj_mass_kg == pytest.approx(desc.total_mass_kg, abs=1e-6)
    assert pin.computeTotalMass(pin_model) == pytest.approx(desc.total_mass_kg, abs=1e-6)
    assert 30.0 < desc.total_mass_kg < 36.0  # the G1 29-DoF is ~33 kg


def test_hand_and_foot_frames_agree(desc, mj_model, pin_model):
    mj_data = mujoco.MjData(mj_model)
    pin_data = pin_model.createData()
    for qpos in random_configs(desc, seed=0):
        mj_data.qpos[:] = qpos
        mujoco.mj_kinematics(mj_model, mj_data)
        pin.framesForwardKinematics(pin_model, pin_data, mj_qpos_to_pin(qpos))
        for name in FRAMES:
            frame = pin_data.oMf[pin_model.getFrameId(name)]
            site = mj_data.site(name)
            np.testing.assert_allclose(site.xpos, frame.translation, atol=1e-3, err_msg=name)
            np.testing.assert_allclose(site.xmat.reshape(3, 3), frame.rotation, atol=1e-6, err_msg=name)


def test_frame_offsets_match_extra_frames(mj_model):
    """Sites sit at `EXTRA_FRAMES` (the hand 0.10 m along the wrist link's x, the sole 0.035 below)."""
    for name, (parent, xyz) in g1.EXTRA_FRAMES.items():
        site = mj_model.site(name)
        assert mj_model.body(site.bodyid[0]).name == parent
        np.testing.assert_allclose(site.pos, xyz, atol=1e-12)


def test_mass_matrices_agree(desc, mj_model, pin_model):
    """M_mj = B M_pin B^T with B = blockdiag(R_world_base, I): MuJoCo's free-joint linear velocity
    is world-frame, Pinocchio's is base-frame (angular velocities are base-frame in both)."""
    mj_data = mujoco.MjData(mj_model)
    pin_data = pin_model.createData()
    for qpos in random_configs(desc, seed=1):
        mj_data.qpos[:] = qpos
        mujoco.mj_forward(mj_model, mj_data)
        M_mj = np.zeros((mj_model.nv, mj_model.nv))
        mujoco.mj_fullM(mj_model, mj_data, M_mj)
        M_pin = pin.crba(pin_model, pin_data, mj_qpos_to_pin(qpos))
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        B = np.eye(mj_model.nv)
        B[:3, :3] = mj_data.xmat[mj_model.body("pelvis").id].reshape(3, 3)
        np.testing.assert_allclose(M_mj, B @ M_pin @ B.T, atol=1e-6, rtol=1e-6)
        assert M_mj[0, 0] == pytest.approx(desc.total_mass_kg, abs=1e-6)  # translational block = total mass


def test_velocity_convention_converter(desc, mj_model, pin_model):
    """mj_qvel_to_pin gives the same hand and foot velocities (world frame) in both models."""
    mj_data = mujoco.MjData(mj_model)
    pin_data = pin_model.createData()
    rng = np.random.default_rng(2)
    vel = np.zeros(6)
    for qpos in random_configs(desc, seed=3):
        qvel = rng.normal(size=mj_model.nv)
        mj_data.qpos[:], mj_data.qvel[:] = qpos, qvel
        mujoco.mj_forward(mj_model, mj_data)
        q_pin, v_pin = mj_qpos_to_pin(qpos), mj_qvel_to_pin(qpos, qvel)
        pin.forwardKinematics(pin_model, pin_data, q_pin, v_pin)
        pin.updateFramePlacements(pin_model, pin_data)
        for name in FRAMES:
            mujoco.mj_objectVelocity(mj_model, mj_data, mujoco.mjtObj.mjOBJ_SITE, mj_model.site(name).id, vel, 0)
            twist = pin.getFrameVelocity(pin_model, pin_data, pin_model.getFrameId(name), pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(vel[3:], twist.linear, atol=1e-8, err_msg=name)
            np.testing.assert_allclose(vel[:3], twist.angular, atol=1e-8, err_msg=name)


def test_qpos_converter_quaternion_order():
    qpos = np.arange(36, dtype=float)  # quat (w, x, y, z) = (3, 4, 5, 6)
    q = mj_qpos_to_pin(qpos)
    np.testing.assert_array_equal(q[3:7], [4, 5, 6, 3])  # Pinocchio: (x, y, z, w)
    np.testing.assert_array_equal(q[[0, 1, 2]], [0, 1, 2])
    np.testing.assert_array_equal(q[7:], qpos[7:])


def test_placo_robot_has_same_joints(desc):
    robot = placo_robot(desc)
    assert list(robot.joint_names()) == list(desc.joint_names)
    for name in ("trunk", *FRAMES):
        assert name in list(robot.frame_names()), name


# -- a broken URDF names the user's file, the link or joint, the element and the attribute -------------
HIP = "left_hip_pitch_joint"
HIP_LIMIT = '<limit lower="-2.5307" upper="2.8798" effort="88" velocity="32"/>'
HIP_ORIGIN = '<origin xyz="0 0.064452 -0.1027" rpy="0 0 0"/>'
PELVIS_MASS = '<mass value="3.813"/>'
PELVIS_INERTIA = '<inertia ixx="0.010549"'


def write_urdf(tmp_path, old: str, new: str):
    """A copy of the G1 URDF at tmp_path/urdf/g1.urdf (meshes linked) with the first `old` replaced by `new`."""
    real = g1.find_g1_urdf()
    text = real.read_text()
    assert old in text, old
    (tmp_path / "urdf").mkdir()
    (tmp_path / "meshes").symlink_to(real.parent.parent / "meshes")
    path = tmp_path / "urdf" / "g1.urdf"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "old, new, message",
    [
        (HIP_LIMIT, HIP_LIMIT.replace('effort="88"', 'effort="abc"'), f"joint '{HIP}': <limit effort='abc'>: not a number"),
        (HIP_LIMIT, HIP_LIMIT.replace('velocity="32"', 'velocity="fast"'),
         f"joint '{HIP}': <limit velocity='fast'>: not a number"),
        (HIP_LIMIT, HIP_LIMIT.replace('lower="-2.5307"', 'lower="nan"'),
         f"joint '{HIP}': <limit lower='nan'>: not a finite number"),
        (HIP_LIMIT, HIP_LIMIT.replace('upper="2.8798" ', ""), f"joint '{HIP}': <limit>: upper missing"),
        (HIP_LIMIT, HIP_LIMIT.replace('upper="2.8798"', 'upper="-3"'),
         f"joint '{HIP}': <limit lower='-2.5307' upper='-3'>: lower above upper"),
        (HIP_LIMIT, HIP_LIMIT.replace('effort="88"', 'effort="-88"'), f"joint '{HIP}': <limit effort='-88'>: must be > 0"),
        (HIP_LIMIT, "", f"joint '{HIP}': <limit> missing"),
        (HIP_ORIGIN, HIP_ORIGIN.replace('xyz="0 0.064452 -0.1027"', 'xyz="0 0.064452"'),
         f"joint '{HIP}': <origin xyz='0 0.064452'>: not 3 numbers"),
        (HIP_ORIGIN, HIP_ORIGIN.replace('rpy="0 0 0"', 'rpy="0 0 x"'), f"joint '{HIP}': <origin rpy='0 0 x'>: not 3 numbers"),
        (PELVIS_MASS, '<mass value="heavy"/>', "link 'pelvis': <mass value='heavy'>: not a number"),
        (PELVIS_MASS, '<mass value="-1"/>', "link 'pelvis': <mass value='-1'>: must be >= 0"),
        (PELVIS_INERTIA, '<inertia ixx="0.01O549"', "link 'pelvis': <inertia ixx='0.01O549'>: not a number"),
        ('<origin xyz="0 0 -0.07605" rpy="0 0 0"/>', '<origin xyz="0 0 -0.07605" rpy="0 inf 0"/>',
         "link 'pelvis': <origin rpy='0 inf 0'>: not finite"),
        (PELVIS_INERTIA, '<inertia ixx="-0.010549"',
         "link 'pelvis': <inertia ixx='-0.010549' ixy='0' ixz='2.1E-06' iyy='0.0093089' iyz='0' izz='0.0079184'>: "
         "not positive definite (principal moments -0.0105, 0.00792, 0.00931 kg m^2)"),
        (PELVIS_INERTIA, '<inertia ixx="0.05"',
         "link 'pelvis': <inertia ixx='0.05' ixy='0' ixz='2.1E-06' iyy='0.0093089' iyz='0' izz='0.0079184'>: "
         "principal moments 0.00792, 0.00931, 0.05 kg m^2 break the triangle inequality A + B >= C"),
        ('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>', f"joint '{HIP}': <axis xyz='0 0 0'>: zero axis (norm must be > 1e-9)"),
        (f'<joint name="{HIP}" type="revolute">\n    {HIP_ORIGIN}\n    <parent link="pelvis"/>',
         f'<joint name="{HIP}" type="revolute">\n    {HIP_ORIGIN}\n    <parent link="pelvis_"/>',
         f"joint '{HIP}': <parent link='pelvis_'>: no such link"),
    ],
)
def test_broken_urdf_names_file_joint_and_field(tmp_path, old, new, message):
    path = write_urdf(tmp_path, old, new)
    with pytest.raises(g1.RobotDescriptionError) as err:
        g1.load_g1(str(path))
    assert str(err.value) == f"robot description {path}: {message}"


def test_a_urdf_without_mass_is_refused(tmp_path):
    path = write_urdf(tmp_path, PELVIS_MASS, PELVIS_MASS)
    path.write_text(re.sub(r'<mass value="[^"]*"/>', '<mass value="0"/>', path.read_text()))
    with pytest.raises(g1.RobotDescriptionError) as err:
        g1.load_g1(str(path))
    assert str(err.value) == (f"robot description {path}: total mass 0.0 kg: the <mass value> of the links must "
                              "sum to > 0")


def test_urdf_from_the_environment_variable_is_checked_and_named(tmp_path, monkeypatch):
    real_text = g1.find_g1_urdf().read_text()
    path = write_urdf(tmp_path, HIP_LIMIT, HIP_LIMIT.replace('effort="88"', 'effort="abc"'))
    monkeypatch.setenv(g1.ENV_URDF, str(path))
    with pytest.raises(g1.RobotDescriptionError) as err:
        g1.load_g1()
    assert str(err.value) == f"robot description {path}: joint '{HIP}': <limit effort='abc'>: not a number"
    path.write_text(real_text)  # fixed: loaded from the same path (the cache follows the file)
    fixed = g1.load_g1()
    assert fixed.urdf_path == path and fixed.effort_limits_Nm[0] == 88.0


def test_loader_errors_on_the_generated_copy_name_the_users_file(desc, tmp_path, monkeypatch):
    """Pinocchio / PlaCo read a generated copy (cache folder); their errors name the user's URDF."""
    import placo

    from hybrid_cola.robots import models

    monkeypatch.setenv("HYBRID_COLA_CACHE", str(tmp_path / "cache"))

    def refuse(path, *args):
        raise ValueError(f"The file {path} does not contain a valid URDF model.")

    monkeypatch.setattr(pin, "buildModelFromUrdf", refuse)
    monkeypatch.setattr(placo, "HumanoidRobot", refuse)
    for load, loader in ((models.pinocchio_model, "Pinocchio"), (models.placo_robot, "PlaCo")):
        with pytest.raises(g1.RobotDescriptionError) as err:
            load(desc)
        assert str(err.value) == (f"robot description {desc.urdf_path}: {loader} cannot load it: "
                                  f"The file {desc.urdf_path} does not contain a valid URDF model.")
        assert str(tmp_path) not in str(err.value)


def test_run_with_a_broken_urdf_exits_2_with_one_line(tmp_path, monkeypatch, capsys):
    from hybrid_cola import cli

    path = write_urdf(tmp_path, HIP_LIMIT, HIP_LIMIT.replace('effort="88"', 'effort="abc"'))
    monkeypatch.setenv(g1.ENV_URDF, str(path))
    assert cli.main(["run", "--scenario", "stand", "--object", "none", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"hybrid-cola: error: robot description {path}: joint '{HIP}': <limit effort='abc'>: not a number"]


@pytest.mark.parametrize("kind", ["teacher", "student"])
def test_train_with_a_broken_urdf_exits_2_before_starting_workers(kind, tmp_path, monkeypatch, capsys):
    from hybrid_cola import cli
    from hybrid_cola.learning import policy, train

    def refuse(*args, **kwargs):
        raise AssertionError("training started with a broken robot description")

    monkeypatch.setattr(train, "train", refuse)
    path = write_urdf(tmp_path, HIP_LIMIT, HIP_LIMIT.replace('effort="88"', 'effort="abc"'))
    monkeypatch.setenv(g1.ENV_URDF, str(path))
    teacher = ["--teacher", str(policy.CHECKPOINT_DIR / "teacher.pt")] if kind == "student" else []
    assert cli.main(["train", kind, *teacher, "--run-dir", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"hybrid-cola: error: robot description {path}: joint '{HIP}': <limit effort='abc'>: not a number"]
