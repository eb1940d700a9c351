"""Typed configuration of the QP whole-body controller."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hybrid_cola.controllers.wbc.hand_load import HAND_LOAD_SPLITS
from hybrid_cola.types import CONTROL_DT_S, NOMINAL_ROOT_HEIGHT_M
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive

STEP_CLIPS = ("conic", "box")  # WalkConfig.step_clip


@dataclass(frozen=True)
class WalkConfig:
    """PlaCo walk pattern generator parameters (values that walk the G1; see docs/method.md section 9)."""

    single_support_duration_s: float = 0.35
    # a shorter single support while the planned forward speed is at least `fast_vx_mps` (back
    # to the normal one below `fast_vx_exit_mps`): 0.35 s falls forward above ~0.8 m/s, 0.30 s
    # everywhere falls more walking backwards and sideways (docs/wbc-balance.md "Fast gait")
    fast_single_support_duration_s: float = 0.30
    fast_vx_mps: float = 0.5
    fast_vx_exit_mps: float = 0.4
    single_support_timesteps: int = 10
    double_support_ratio: float = 0.15
    startend_double_support_ratio: float = 2.0
    planned_timesteps: int = 48
    com_height_m: float = 0.66
    foot_height_m: float = 0.06
    foot_length_m: float = 0.18
    foot_width_m: float = 0.07
    feet_spacing_m: float = 0.20  # 0.24 exceeds the ankle-roll limit in lateral steps at low root height
    zmp_margin_m: float = 0.02
    foot_zmp_target_x_m: float = 0.0  # the planned ZMP's forward offset in the support foot
    trunk_pitch_rad: float = 0.04  # forward trunk lean (rad): fast walks fall forward without it
    max_dx_forward_m: float = 0.4
    max_dx_backward_m: float = 0.25
    max_dy_m: float = 0.12
    max_dtheta_rad: float = 0.35
    # how a step beyond the limits is cut: "conic" is PlaCo's (|dx|/max + |dy|/max + |dtheta|/max
    # <= 1: a step at full dx and full dtheta is halved), "box" clips each component to its own
    # limit (PlaCo's limits then `box_clip_slack` x larger, so that its clip does not bind)
    step_clip: str = "box"
    box_clip_slack: float = 3.0
    planned_steps: int = 4  # footsteps per plan: 6 walked the same with a 2x slower replan
    # step location adaptation: at each replan the step displacement gets this x the capture-point
    # error (measured - planned, heading frame), clipped by the step limits; 0 = the plan alone
    step_dcm_gain: float = 1.5
    step_dcm_deadband_m: float = 0.03  # the part of the error norm below this is not corrected
    # the landing of the swing in progress (and the plan after it) moves by this x the same error,
    # in the world frame, at most `swing_dcm_max_m`; the landing keeps `min_feet_spacing_m` from
    # the stance foot sideways (no crossed or colliding feet)
    swing_dcm_gain: float = 1.5
    swing_dcm_deadband_m: float = 0.06  # the part of the error norm below this leaves the landing alone
    swing_dcm_max_m: float = 0.15
    min_feet_spacing_m: float = 0.17
    # landing tracking during the swing (`swing_tracking.py`): every tick of a single support the
    # landing moves by this x the capture-point error predicted at touchdown (less the dead-band of
    # its norm, at most `swing_track_max_m`), low-pass filtered, blended in over the swing and held
    # for the last `swing_track_freeze_s`; 0 = the landing of the replan alone
    swing_track_gain: float = 1.0
    swing_track_deadband_m: float = 0.06
    swing_track_max_m: float = 0.15
    swing_track_freeze_s: float = 0.04
    swing_track_filter_s: float = 0.1  # first-order low-pass of the landing offset (s; 0: none)

    def __post_init__(self) -> None:
        for name in ("single_support_duration_s", "fast_single_support_duration_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.1 <= value <= 1.0):
                raise ValueError(f"wbc.walk.{name} must be in [0.1, 1.0] s, got {value}")
        if not (math.isfinite(self.fast_vx_mps) and math.isfinite(self.fast_vx_exit_mps)
                and self.fast_vx_exit_mps <= self.fast_vx_mps):
            raise ValueError("wbc.walk.fast_vx_exit_mps must be finite and <= fast_vx_mps, got "
                             f"{self.fast_vx_exit_mps}, {self.fast_vx_mps}")
        if self.step_clip not in STEP_CLIPS:
            raise ValueError(f"wbc.walk.step_clip must be one of {STEP_CLIPS}, got {self.step_clip!r}")
        for name in ("step_dcm_gain", "step_dcm_deadband_m", "swing_dcm_gain", "swing_dcm_deadband_m", "swing_dcm_max_m",
                     "min_feet_spacing_m", "swing_track_gain", "swing_track_deadband_m", "swing_track_max_m",
                     "swing_track_freeze_s", "swing_track_filter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"wbc.walk.{name} must be finite and >= 0, got {value}")


CONTACT_MODELS = ("corners", "planar")  # QPGains.contact_model


@dataclass(frozen=True)
class QPGains:
    """Task gains and weights of the torque-level QP (PlaCo DynamicsSolver)."""

    com_kp: float = 100.0
    # CoM damping (1/s): horizontal while walking below critical (20 with kp 100), as the estimated
    # CoM velocity errs by ~0.02 m/s; standing (the standing mode) and vertical critical
    # (docs/wbc-balance.md "CoM damping")
    com_kd: float = 12.0
    com_kd_standing: float = 20.0
    com_z_kd: float = 20.0
    trunk_kp: float = 100.0
    trunk_kd: float = 20.0
    trunk_weight: float = 1.0
    # the pelvis's yaw (world z only) towards the trunk target's heading: without it the pelvis
    # rotates with every step about the held torso (0 = no such task)
    pelvis_yaw_kp: float = 100.0
    pelvis_yaw_kd: float = 20.0
    pelvis_yaw_weight: float = 1.0
    swing_kp: float = 300.0
    swing_kd: float = 35.0
    swing_weight: float = 10.0
    stance_kp: float = 0.0
    posture_kp: float = 100.0
    posture_kd: float = 20.0
    posture_weight: float = 1e-2
    hand_kp: float = 100.0
    hand_kd: float = 20.0
    hand_position_weight: float = 1.0
    hand_orientation_weight: float = 0.1
    contact_mu: float = 0.7
    # "corners": a unilateral point contact with a friction pyramid at each of the sole's 4 corners
    # (the simulated foot's contact spheres), which bounds the yaw moment by friction; "planar":
    # PlaCo's planar contact (ZMP in the length x width rectangle, the yaw moment unbounded)
    contact_model: str = "corners"
    contact_length_m: float = 0.15
    contact_width_m: float = 0.045
    contact_weight_moments: float = 1e-3
    contact_force_threshold_N: float = 20.0
    late_foot_lowering_mps: float = 0.2  # a foot planned as support that has not touched is lowered this fast
    late_foot_max_m: float = 0.05
    terrain_adaptation: bool = True  # lift/pitch the swing foot onto the slope seen under the support foot
    terrain_deadband_deg: float = 2.0
    terrain_max_deg: float = 15.0
    # posture weight once a slope has been sensed (ground_rise != 0) for slope_posture_after_s without
    # a break: the posture reference is the flat-ground kinematic walk's, and pulling the legs towards
    # it on a ramp straightens the knees and tips the pelvis back (docs/method.md section 8). On flat
    # ground the estimate leaves its dead-band only in foot-pitch transients of <= 70 ms, which the
    # delay ignores. None = posture_weight everywhere.
    slope_posture_weight: float | None = 1e-3
    slope_posture_after_s: float = 0.25
    fallback_stance_weight: float = 100.0  # stance-foot task weight of the QP's "soft_stance" fallback
    fallback_pd_kp_per_effort: float = 2.0  # joint PD of the last fallback: Kp = this x effort limit (1/rad)
    fallback_pd_kd_per_effort_s: float = 0.05  # Kd = this x effort limit (s/rad)
    torque_cost: float = 1e-5  # small: it trades task accuracy for torque (PlaCo default 1e-3)


@dataclass(frozen=True)
class StandConfig:
    """Standing mode: with a zero command the feet stay planted and the QP balances in double support.

    enabled: stand when idle (False: step in place). enter_after_s: once walking, the command must
    have been zero this long before the robot stands again (a follower whose command hovers around
    zero keeps stepping; an episode starts standing). max_speed_mps, max_yaw_rate_radps: a command
    at or below both counts as zero. com_blend_s: time over which the CoM reference moves from the
    walk plan's to the centre of the feet (s). enter_margin_m: the measured capture point must lie
    this far inside the double-support polygon to start standing; exit_margin_m: standing ends (a
    step is taken) when it comes closer than this to the polygon's edge (may be negative: outside).
    start_ds_ratio: PlaCo's start double-support ratio (x the single-support time) of the plan
    that ends standing (short, so that the first step comes quickly; below ~0.5 PlaCo's CoM
    planner finds no trajectory from a pushed state). capture_step_gain: that plan's step displacement is this x the
    capture point's offset from the centre of the feet (heading frame), less walk.step_dcm_deadband_m.
    """

    enabled: bool = True
    enter_after_s: float = 1.0
    max_speed_mps: float = 0.02
    max_yaw_rate_radps: float = 0.05
    com_blend_s: float = 0.6
    enter_margin_m: float = 0.04
    exit_margin_m: float = 0.02  # a capture step starts before the capture point reaches the edge
    start_ds_ratio: float = 0.5
    capture_step_gain: float = 3.0

    def __post_init__(self) -> None:
        for name in ("enter_after_s", "max_speed_mps", "max_yaw_rate_radps", "com_blend_s", "enter_margin_m", "start_ds_ratio",
                     "capture_step_gain"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"wbc.stand.{name} must be finite and >= 0, got {value}")
        if not (math.isfinite(self.exit_margin_m) and self.exit_margin_m < self.enter_margin_m):
            raise ValueError(f"wbc.stand.exit_margin_m must be finite and < enter_margin_m, got {self.exit_margin_m}")


@dataclass(frozen=True)
class DisturbanceObserverConfig:
    """enabled: estimate and compensate the unknown force. time_constant_s: convergence time of the
    estimate (s, > 0). max_force_N: norm limit of the estimate (N, > 0). horizontal_only: estimate
    only the x, y components (the z component is the CoM height task's business). frame: the
    PlaCo frame at whose origin the QP applies the estimate and about which it is leaned into."""

    enabled: bool = True
    time_constant_s: float = 0.2
    max_force_N: float = 80.0
    horizontal_only: bool = True
    frame: str = "trunk"  # the force is taken to act at this frame's origin (a push on the torso)

    def __post_init__(self) -> None:
        for name in ("time_constant_s", "max_force_N"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"wbc.disturbance.{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class DCMFeedbackConfig:
    """Capture-point feedback on the CoM acceleration (`dcm_feedback.py`). enabled: the QP's CoM
    task gets ddc = omega^2 (c - zmp_cmd) in x, y (its PD on the plan's CoM stays for z); gain:
    k of zmp_cmd = zmp_ref + k (xi - xi_ref) (> 1: the error decays at omega (k - 1));
    margin_m: the support polygon is the stance feet's contact rectangles less this margin;
    standing_only: only in the standing mode. Off by default: standing, it catches more torso
    impulses but no steady 40 N push; walking, the single-support rectangle of the QP contact
    (0.15 x 0.045 m) clips the ZMP so hard that the PD on the plan's CoM does better
    (docs/wbc-balance.md)."""

    enabled: bool = False
    gain: float = 3.0
    margin_m: float = 0.0
    standing_only: bool = True  # only in the standing mode (the double-support polygon of planted feet)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain >= 1.0):
            raise ValueError(f"wbc.dcm.gain must be finite and >= 1, got {self.gain}")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0.0):
            raise ValueError(f"wbc.dcm.margin_m must be finite and >= 0, got {self.margin_m}")


@dataclass(frozen=True)
class CommandPreviewConfig:
    """The step planner's command preview (`command_preview.py`): the command extrapolated by
    lead_s (s, >= 0; 0: the command itself) times its rate, low-passed with filter_s (s, >= 0) and
    clipped to rate_max; the extrapolation at most lead_max. Per axis [vx, vy, wz]: rate_max
    (m/s2, m/s2, rad/s2, > 0), lead_max (m/s, m/s, rad/s, >= 0)."""

    lead_s: float = 0.5
    filter_s: float = 0.05
    rate_max: tuple[float, float, float] = (1.0, 1.0, 1.0)
    lead_max: tuple[float, float, float] = (0.15, 0.15, 0.15)

    def __post_init__(self) -> None:
        for name in ("lead_s", "filter_s"):
            value = getattr(self, name)
            if not is_finite_nonnegative(value):
                raise ValueError(f"wbc.command_preview.{name} must be finite and >= 0, got {value!r}")
        for name, check, bound in (("rate_max", is_finite_positive, "> 0"), ("lead_max", is_finite_nonnegative, ">= 0")):
            value = getattr(self, name)
            values = tuple(value) if isinstance(value, (tuple, list)) else ()
            if len(values) != 3 or not all(check(v) for v in values):
                raise ValueError(f"wbc.command_preview.{name} must be 3 finite values {bound} (vx, vy, wz), got {value!r}")
            object.__setattr__(self, name, tuple(float(v) for v in values))


@dataclass(frozen=True)
class WBCConfig:
    """QP WBC: rates, walk parameters, gains, command limits and the residual channel.

    The residual (a learned joint-target correction `dq_residual_rad`, shape (29,)) enters as
    `tau += residual_kp_Nm_per_rad * dq_residual_rad`: a zero residual leaves the WBC unchanged.
    """

    control_dt_s: float = CONTROL_DT_S  # 100 Hz QP, physics at 200 Hz, with inter_tick_kd_per_effort_s (docs/results.md "Rates")
    walk: WalkConfig = field(default_factory=WalkConfig)
    gains: QPGains = field(default_factory=QPGains)
    disturbance: DisturbanceObserverConfig = field(default_factory=DisturbanceObserverConfig)
    stand: StandConfig = field(default_factory=StandConfig)
    dcm: DCMFeedbackConfig = field(default_factory=DCMFeedbackConfig)
    command_preview: CommandPreviewConfig = field(default_factory=CommandPreviewConfig)
    max_vx_mps: float = 1.0  # above `walk.fast_vx_mps` the fast gait (docs/wbc-balance.md "Fast gait")
    min_vx_mps: float = -0.6
    max_vy_mps: float = 0.3
    max_wz_radps: float = 0.8
    root_height_range_m: tuple[float, float] = (0.55, 0.76)  # above ~0.76 m the knees straighten while walking
    root_height_rate_mps: float = 0.15
    min_walking_root_height_m: float = 0.65  # root height limits while the command is not zero
    max_walking_root_height_m: float = 0.73  # higher, the knees near full extension while walking
    root_height_ki_per_s: float = 2.0  # integral feedback of the measured pelvis height on the CoM height
    root_height_i_max_m: float = 0.08
    hand_load_filter_s: float = 0.15  # low-pass on the measured hand wrench (instant feedback oscillates)
    hand_load_feedforward: bool = True
    hand_load_split: str = "mean"  # how the two hand wrenches are shared before the QP (hand_load.py)
    hand_load_lean: bool = True
    re_anchor_plan: bool = True  # shift the walk plan onto the measured support foot at each step
    lean_filter_s: float = 0.3
    lean_max_m: float = 0.06
    # the step planner's capture point less the lean the CoM reference is given (the plan does not
    # contain it: leaning into a steady load would otherwise read as a capture-point error, and the
    # robot step against the load)
    planner_load_compensation: bool = True
    residual_kp_Nm_per_rad: tuple[float, ...] = ()  # empty = default per-joint stiffness (see residual_stiffness)
    nominal_root_height_m: float = NOMINAL_ROOT_HEIGHT_M
    # joint-velocity feedback at the physics rate between QP ticks, Kd = this x effort limit (s/rad);
    # 0 = torques held from tick to tick (a 100 Hz QP then chatters: docs/results.md "Rates").
    inter_tick_kd_per_effort_s: float = 0.03

    def __post_init__(self) -> None:
        if not 0.0005 <= self.control_dt_s <= 0.02:
            raise ValueError(f"wbc.control_dt_s must be in [0.0005, 0.02] s, got {self.control_dt_s}")
        lo, hi = self.root_height_range_m
        if not 0.3 < lo < hi < 1.0:
            raise ValueError(f"wbc.root_height_range_m must satisfy 0.3 < lo < hi < 1.0, got {self.root_height_range_m}")
        if not lo <= self.min_walking_root_height_m < self.max_walking_root_height_m <= hi:
            raise ValueError("wbc.min_walking_root_height_m < max_walking_root_height_m must lie in root_height_range_m, got "
                             f"{self.min_walking_root_height_m}, {self.max_walking_root_height_m}")
        if not (0.0 <= self.inter_tick_kd_per_effort_s < 1.0):
            raise ValueError(f"wbc.inter_tick_kd_per_effort_s must be in [0, 1) s/rad, got {self.inter_tick_kd_per_effort_s}")
        if self.gains.contact_model not in CONTACT_MODELS:
            raise ValueError(f"wbc.gains.contact_model must be one of {CONTACT_MODELS}, got {self.gains.contact_model!r}")
        if self.hand_load_split not in HAND_LOAD_SPLITS:
            raise ValueError(f"wbc.hand_load_split must be one of {HAND_LOAD_SPLITS}, got {self.hand_load_split!r}")
        spw = self.gains.slope_posture_weight
        if spw is not None and not (math.isfinite(spw) and spw >= 0.0):
            raise ValueError(f"wbc.gains.slope_posture_weight must be None or finite and >= 0, got {spw}")
        if not (math.isfinite(self.gains.slope_posture_after_s) and self.gains.slope_posture_after_s >= 0.0):
            raise ValueError(f"wbc.gains.slope_posture_after_s must be finite and >= 0 s, got {self.gains.slope_posture_after_s}")
        if self.residual_kp_Nm_per_rad and len(self.residual_kp_Nm_per_rad) != 29:
            raise ValueError("wbc.residual_kp_Nm_per_rad must have 29 entries (or be empty)")
