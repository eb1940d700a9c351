"""Proprioceptive estimate of the wrench on each hand: a generalised-momentum observer.

The floating-base dynamics (Pinocchio conventions, q (36,), v (35,)) are

    M(q) dv/dt + C(q, v) v + g(q) = S^T tau + tau_ext,    dM/dt = C + C^T,

so the generalised momentum p = M v obeys dp/dt = S^T tau + C^T v - g + tau_ext. The observer

    r_k = K_o [p_k - p_0 - sum_j (S^T tau_j + C_j^T v_j - g_j + r_{j-1}) dt_j]

is a first-order low-pass (time constant 1 / K_o) of tau_ext. The feet are not downstream of the
waist and arm joints, so those 17 rows of tau_ext hold only the hand wrenches and a force on the
torso: r_load = J_hand,load^T w_hand + J_torso,load^T f_torso. The arm rows see only their hand;
the 3 waist rows see both hands and the torso. They are solved for the two hand wrenches and the
horizontal torso force (at the torso's centre of mass) by regularised least squares (see
`hand_wrenches_from_joint_torque`). Without the torso unknown, a push on the chest loads only the
waist rows and is read as a hand force; with it, what the arms do not sense goes to the torso.

Inputs are proprioception only: joint positions/velocities, the motor torques applied (minus the
joints' viscous friction, which the Pinocchio model lacks), the pelvis pose, linear velocity (state
estimator) and gyro. Cost per tick: one CRBA, one Coriolis matrix, one gravity vector and two frame
Jacobians (~0.1 ms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_cola.robots.g1 import BASE_NV, SIDES
from hybrid_cola.robots.models import JOINT_DAMPING_NMS_PER_RAD, pinocchio_model, quat_wxyz_to_matrix

WAIST_JOINTS = ("waist_yaw", "waist_roll", "waist_pitch")
TORSO_FRAME = "torso_link"  # the body a push on the chest acts on
ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")

__all__ = ["ForceEstimatorConfig", "MomentumObserver", "HandWrenchEstimator", "pin_state", "pin_state_from_proprio",
           "hand_wrenches_from_joint_torque",
           "solve_hand_wrenches", "solve_hand_and_torso_wrenches", "wrench_penalty_matrix", "load_penalty_matrix",
           "solve_loads", "split_load_solution"]


@dataclass(frozen=True)
class ForceEstimatorConfig:
    """Momentum observer and hand-wrench solve.

    observer_gain_per_s: K_o (1/s): the estimate is tau_ext low-passed with time constant 1/K_o;
        K_o * dt must stay below 1 (dt = control period).
    joint_damping_Nms_per_rad: viscous joint friction of the simulated motors, removed from the
        applied torques.
    force_regularisation, torque_regularisation: Tikhonov weights (N m)^2/N^2 and (N m)^2/(N m)^2 on
        the hand force and torque in the per-arm least squares (keep the solve well posed near
        singular arm postures).
    symmetry_regularisation: weight (N m)^2/N^2 on the difference of the two hand forces (a bimanual
        prior for the direction each arm senses poorly; see `hand_wrenches_from_joint_torque`).
    estimate_torque: also estimate the hand torque (7 arm joints, 6 unknowns); False: force only
        (the torque rows are then zero).
    torso_force_regularisation: Tikhonov weight (N m)^2/N^2 on the horizontal force on the torso
        (x, y, world axes, at its centre of mass), a third unknown beside the hand wrenches; 0: the
        torso force is not estimated.
    lowpass_s: extra first-order low-pass on the hand wrench (0: none).
    dt_s: tick used for the first update (afterwards, the difference of `t_s`).
    """

    observer_gain_per_s: float = 50.0  # K_o dt = 0.5 at the 100 Hz WBC (time constant 20 ms)
    joint_damping_Nms_per_rad: float = JOINT_DAMPING_NMS_PER_RAD
    force_regularisation: float = 1e-4
    torque_regularisation: float = 1e-2
    symmetry_regularisation: float = 0.0
    estimate_torque: bool = True
    torso_force_regularisation: float = 1e-4
    lowpass_s: float = 0.0
    dt_s: float = 0.01

    def __post_init__(self) -> None:
        if not self.observer_gain_per_s > 0.0:
            raise ValueError(f"ForceEstimatorConfig.observer_gain_per_s must be > 0, got {self.observer_gain_per_s}")
        if not self.dt_s > 0.0:
            raise ValueError(f"ForceEstimatorConfig.dt_s must be > 0, got {self.dt_s}")
        if self.observer_gain_per_s * self.dt_s >= 1.0:
            raise ValueError("ForceEstimatorConfig.observer_gain_per_s * dt_s must be < 1 (discrete observer stability)")
        for name in ("joint_damping_Nms_per_rad", "force_regularisation", "torque_regularisation",
                     "symmetry_regularisation", "torso_force_regularisation", "lowpass_s"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"ForceEstimatorConfig.{name} must be >= 0, got {getattr(self, name)}")


def pin_state(pos_world_pelvis_m: np.ndarray, quat_world_pelvis_wxyz: np.ndarray, vel_world_pelvis_mps: np.ndarray,
              gyro_pelvis_radps: np.ndarray, joint_pos_rad: np.ndarray, joint_vel_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio (q (36,), v (35,)) of a pelvis pose, its world-frame linear velocity and gyro, and the joints.

    q = [pelvis position (world), quaternion (x, y, z, w), 29 joint angles];
    v = [pelvis linear velocity in the pelvis frame, gyro (pelvis frame), 29 joint velocities].
    """
    quat = np.asarray(quat_world_pelvis_wxyz, dtype=float)
    R_world_pelvis = quat_wxyz_to_matrix(quat)
    q = np.concatenate([pos_world_pelvis_m, quat[[1, 2, 3, 0]], joint_pos_rad])
    v = np.concatenate([R_world_pelvis.T @ np.asarray(vel_world_pelvis_mps, dtype=float), gyro_pelvis_radps, joint_vel_radps])
    return q, v


def pin_state_from_proprio(proprio) -> tuple[np.ndarray, np.ndarray]:
    """`pin_state` of a `Proprioception`."""
    return pin_state(proprio.base_pos_world_m, proprio.quat_world_root_wxyz, proprio.base_lin_vel_world_mps,
                     proprio.gyro_root_radps, proprio.joint_pos_rad, proprio.joint_vel_radps)


def hand_wrenches_from_joint_torque(J_hand: dict[str, np.ndarray], tau_Nm: np.ndarray, force_reg: float,
                                    torque_reg: float, symmetry_reg: float = 0.0,
                                    estimate_torque: bool = True) -> dict[str, np.ndarray]:
    """Both hands' wrenches w_s (6,) [force N, torque N m] with sum_s J_s^T w_s = tau, by regularised LS.

    J_hand: side -> (6, n) columns of the hand-frame Jacobian (rows: linear, angular, world axes) for
    the n joints that carry the hand loads and nothing else (waist + both arms: a left-arm column of
    the right hand's Jacobian is zero); tau_Nm: (n,) external joint torques of those joints. Solves
    min ||sum_s J_s^T w_s - tau||^2 + force_reg ||f_s||^2 + torque_reg ||t_s||^2
        + symmetry_reg ||f_left - f_right||^2
    (torques fixed to 0 unless estimate_torque). One arm alone has a direction in which a hand force
    barely loads its 7 joints (singular value ~0.01-0.05 m); the waist rows see the net hand wrench
    with long levers, which fixes the net force in that direction.
    """
    k = 6 if estimate_torque else 3
    return solve_hand_wrenches(J_hand, tau_Nm, wrench_penalty_matrix(force_reg, torque_reg, symmetry_reg, k))


def wrench_penalty_matrix(force_reg: float, torque_reg: float, symmetry_reg: float, k: int) -> np.ndarray:
    """The (2k, 2k) quadratic penalty on [w_left[:k], w_right[:k]] of `hand_wrenches_from_joint_torque`."""
    one = np.diag([force_reg] * 3 + [torque_reg] * 3)[:k, :k]
    sym = np.diag([symmetry_reg] * 3 + [0.0] * 3)[:k, :k]
    return np.block([[one + sym, -sym], [-sym, one + sym]])


def solve_hand_wrenches(J_hand: dict[str, np.ndarray], tau_Nm: np.ndarray, penalty: np.ndarray) -> dict[str, np.ndarray]:
    """min ||sum_s J_s[:k]^T w_s - tau||^2 + x^T penalty x, x = [w_left[:k], w_right[:k]], k = len(penalty) / 2.

    Returns side -> (6,) (the rows past k are zero). See `hand_wrenches_from_joint_torque`.
    """
    return solve_hand_and_torso_wrenches(J_hand, tau_Nm, penalty)[0]


def solve_hand_and_torso_wrenches(J_hand: dict[str, np.ndarray], tau_Nm: np.ndarray, penalty: np.ndarray,
                                  J_torso_xy: np.ndarray | None = None,
                                  torso_regularisation: float = 0.0) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The hand wrenches of `solve_hand_wrenches`, with a horizontal torso force as a further unknown.

    J_torso_xy: (2, n) x and y rows (world axes) of the linear Jacobian of the torso's centre of mass
    for the n load joints, or None (no torso unknown); torso_regularisation: its weight (N m)^2/N^2
    (> 0 when J_torso_xy is given). Solves
        min ||sum_s J_s[:k]^T w_s + J_torso_xy^T f - tau||^2 + x^T penalty x + torso_reg ||f||^2.
    Returns (side -> (6,) hand wrench, (3,) torso force [f_x, f_y, 0] N).
    """
    k = penalty.shape[0] // 2
    blocks = [J_hand[SIDES[0]][:k], J_hand[SIDES[1]][:k]]
    if J_torso_xy is not None:
        blocks.append(J_torso_xy)
    P = load_penalty_matrix(penalty, torso_regularisation if J_torso_xy is not None else None)
    return split_load_solution(solve_loads(np.concatenate(blocks), tau_Nm, P), k)


def load_penalty_matrix(penalty: np.ndarray, torso_regularisation: float | None) -> np.ndarray:
    """The penalty of the unknowns [w_left[:k], w_right[:k] (, f_torso_xy)]: `penalty` (2k, 2k), with
    torso_regularisation * I (2, 2) appended on the diagonal unless it is None (no torso unknown)."""
    if torso_regularisation is None:
        return penalty
    k2 = penalty.shape[0]
    P = np.zeros((k2 + 2, k2 + 2))
    P[:k2, :k2] = penalty
    P[k2, k2] = P[k2 + 1, k2 + 1] = torso_regularisation
    return P


def solve_loads(G: np.ndarray, tau_Nm: np.ndarray, P: np.ndarray) -> np.ndarray:
    """x = argmin ||G^T x - tau||^2 + x^T P x = (G G^T + P)^-1 G tau; G (u, n), tau (n,), P (u, u)."""
    return np.linalg.solve(G @ G.T + P, G @ tau_Nm)


def split_load_solution(x: np.ndarray, k: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """(side -> (6,) hand wrench, (3,) torso force [f_x, f_y, 0]) of a `solve_loads` solution
    [w_left[:k], w_right[:k] (, f_x, f_y)]."""
    out = {}
    for i, s in enumerate(SIDES):
        w = np.zeros(6)
        w[:k] = x[i * k:(i + 1) * k]
        out[s] = w
    torso_N = np.zeros(3)
    if x.shape[0] > 2 * k:
        torso_N[:2] = x[2 * k:]
    return out, torso_N


class MomentumObserver:
    """Generalised-momentum observer of the external joint-space force tau_ext (35,) (see module doc)."""

    def __init__(self, model, gain_per_s: float):
        import pinocchio as pin

        self._pin = pin
        self.model = model
        self.data = model.createData()
        self.gain_per_s = float(gain_per_s)
        # Pinocchio's Python `crba` returns the full matrix in recent versions, the upper triangle in
        # older ones: check once, so that the control loop does not pay for a triu (~20 us).
        q_test = pin.neutral(model)
        M_test = pin.crba(model, self.data, q_test)
        self._symmetrise = not np.allclose(M_test, M_test.T)
        self.reset()

    def reset(self) -> None:
        self._p0: np.ndarray | None = None
        self._integral = np.zeros(self.model.nv)
        self.residual = np.zeros(self.model.nv)

    def update(self, q: np.ndarray, v: np.ndarray, tau_generalised: np.ndarray, dt_s: float) -> np.ndarray:
        """One observer step; returns r (35,), the estimate of tau_ext.

        tau_generalised: (35,) actuation torques in v coordinates (zeros on the base), applied over
        the last dt_s. Also leaves M, C, g and the joint Jacobians of q in `self.data`.
        """
        pin, m, d = self._pin, self.model, self.data
        M = pin.crba(m, d, q)
        if self._symmetrise:
            M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(m, d, q, v)
        g = pin.computeGeneralizedGravity(m, d, q)
        p = M @ v
        if self._p0 is None:
            self._p0 = p.copy()
            return self.residual
        self._integral += (tau_generalised + C.T @ v - g + self.residual) * dt_s
        self.residual = self.gain_per_s * (p - self._p0 - self._integral)
        return self.residual


class HandWrenchEstimator:
    """Wrench ON each hand BY the environment, world frame, from proprioception only.

    `update(proprio)` returns side -> (6,) [force N, torque N m about the hand frame `*_hand`],
    world axes (the convention of the episode's wrist F/T: an object's weight gives negative z).
    `last_estimate_world` holds the last result; `last_hand_pos_world_m` side -> (3,) the hand
    frames' positions; `last_torso_force_world_N` (3,) the estimated horizontal force on the torso
    (zeros unless `cfg.torso_force_regularisation` > 0).
    """

    def __init__(self, cfg: ForceEstimatorConfig = ForceEstimatorConfig(), model=None):
        import pinocchio as pin

        self._pin = pin
        self.cfg = cfg
        self.model = model if model is not None else pinocchio_model()[0]
        self.observer = MomentumObserver(self.model, cfg.observer_gain_per_s)
        self.hand_frame_ids = {s: self.model.getFrameId(f"{s}_hand") for s in SIDES}
        names = list(WAIST_JOINTS) + [f"{s}_{j}" for s in SIDES for j in ARM_JOINTS]
        # the joints between the pelvis and the hands: their rows of tau_ext hold only the hand wrenches
        self._penalty = wrench_penalty_matrix(cfg.force_regularisation, cfg.torque_regularisation,
                                              cfg.symmetry_regularisation, 6 if cfg.estimate_torque else 3)
        self.load_v_idx = np.array([self.model.idx_vs[self.model.getJointId(f"{n}_joint")] for n in names])
        # a contiguous block of v (the G1's waist and arms are): slicing the Jacobians copies nothing
        lo, hi = int(self.load_v_idx[0]), int(self.load_v_idx[-1]) + 1
        contiguous = np.array_equal(self.load_v_idx, np.arange(lo, hi))
        self._load_cols = slice(lo, hi) if contiguous else self.load_v_idx
        self._k = 6 if cfg.estimate_torque else 3
        torso = cfg.torso_force_regularisation > 0.0
        self._P = load_penalty_matrix(self._penalty, cfg.torso_force_regularisation if torso else None)
        self._G = np.zeros((self._P.shape[0], len(self.load_v_idx)))  # rows: left, right hand, torso x, y
        self._tau = np.zeros(self.model.nv)
        self.torso_frame_id = self.model.getFrameId(TORSO_FRAME)
        torso_joint = self.model.frames[self.torso_frame_id].parentJoint
        # the torso's centre of mass: the lever of its joint's body inertia, in the torso frame
        self.torso_com_local_m = (self.model.frames[self.torso_frame_id].placement.inverse()
                                  .act(self.model.inertias[torso_joint].lever))
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self._t_prev_s: float | None = None
        self.last_estimate_world = {s: np.zeros(6) for s in SIDES}
        self.last_hand_pos_world_m = {s: np.zeros(3) for s in SIDES}
        self.last_torso_force_world_N = np.zeros(3)

    def update(self, proprio) -> dict[str, np.ndarray]:
        """Advance the observer by one tick of `proprio` (a `Proprioception`); returns the estimate."""
        pin, m = self._pin, self.model
        t_s = float(proprio.t_s)
        dt = self.cfg.dt_s if self._t_prev_s is None else t_s - self._t_prev_s
        self._t_prev_s = t_s
        if not dt > 0.0:
            dt = self.cfg.dt_s
        q, v = pin_state_from_proprio(proprio)
        tau = self._tau  # zeros on the base
        tau[BASE_NV:] = (np.asarray(proprio.joint_torque_applied_Nm, dtype=float)
                              - self.cfg.joint_damping_Nms_per_rad * np.asarray(proprio.joint_vel_radps, dtype=float))
        r = self.observer.update(q, v, tau, dt)
        d = self.observer.data  # computeCoriolisMatrix left the joint Jacobians and placements of q here
        alpha = 1.0 if self.cfg.lowpass_s <= 0.0 else dt / (self.cfg.lowpass_s + dt)
        cols, k, G = self._load_cols, self._k, self._G
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for i, s in enumerate(SIDES):
            fid = self.hand_frame_ids[s]
            G[i * k:(i + 1) * k] = pin.getFrameJacobian(m, d, fid, world)[:k, cols]
            self.last_hand_pos_world_m[s] = np.array(pin.updateFramePlacement(m, d, fid).translation)
        if G.shape[0] > 2 * k:
            fid = self.torso_frame_id
            J6 = pin.getFrameJacobian(m, d, fid, world)[:, cols]
            lx, ly, lz = pin.updateFramePlacement(m, d, fid).rotation @ self.torso_com_local_m
            # x, y rows of the torso CoM's linear Jacobian: J_lin - lever x J_ang
            G[2 * k] = J6[0] - (ly * J6[5] - lz * J6[4])
            G[2 * k + 1] = J6[1] - (lz * J6[3] - lx * J6[5])
        w, torso_N = split_load_solution(solve_loads(G, r[cols], self._P), k)
        self.last_torso_force_world_N = self.last_torso_force_world_N + alpha * (torso_N - self.last_torso_force_world_N)
        out = {s: self.last_estimate_world[s] + alpha * (w[s] - self.last_estimate_world[s]) for s in SIDES}
        self.last_estimate_world = out
        return {s: w.copy() for s, w in out.items()}
