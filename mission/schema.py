"""Mission schema (pydantic). Documented for users in `mission/README.md`.

All positions are in the mission's local frame, ENU metres relative to home
(x east, y north, z up; see `protocol.frames`). Robots are numbered from 1 in the file
(`robot: 2` is the second entry of `robots.list`); MAVLink system id = robot number.
"""
from __future__ import annotations

from typing import Annotated, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, StrictBool, field_validator, model_validator

from protocol.constants import SIM_GNSS_EPOCH_UNIX_S
from protocol.link_model import GilbertElliott, LinkParams

Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


MIN_START_SEPARATION_M = 0.5     # robot centres closer than this at start overlap (650 mm class airframes)
RATE_RATIO_TOL = 1e-9
MAX_COORD_M = 100_000.0          # positions within 100 km of home (MAVLink float32 local positions keep ~1 cm)
MIN_HOME_ALT_M, MAX_HOME_ALT_M = -500.0, 9000.0     # AMSL: the Dead Sea shore .. above Everest
MAX_EPOCH_UNIX_S = 4_102_444_800.0                 # 2100-01-01: GNSS time fits SYSTEM_TIME comfortably


class _Strict(BaseModel):
    """Unknown keys refused, every number finite."""
    model_config = ConfigDict(extra="forbid", frozen=False, allow_inf_nan=False)


class Home(_Strict):
    lat_deg: float = Field(47.397742, ge=-90, le=90)
    lon_deg: float = Field(8.545594, ge=-180, le=180)
    alt_m: float = Field(488.0, description="home altitude AMSL, metres")


class Gust(_Strict):
    """A discrete (1-cosine) gust, MIL-F-8785C shape."""
    t_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)
    amplitude_m_s: Vec3 = (3.0, 0.0, 0.0)


class Wind(_Strict):
    """Steady wind from `speed_m_s` or `beaufort`, blowing TOWARDS `direction_deg`
    (compass degrees: 0 = towards north, 90 = towards east), plus turbulence and gusts."""
    beaufort: Optional[int] = Field(None, ge=0, le=12)
    speed_m_s: Optional[float] = Field(None, ge=0, le=60)
    direction_deg: float = 90.0
    turbulence: Literal["none", "light", "moderate", "severe"] = "light"
    gusts: list[Gust] = []

    @model_validator(mode="after")
    def _one_speed(self):
        if self.beaufort is not None and self.speed_m_s is not None:
            raise ValueError("give either beaufort or speed_m_s, not both")
        return self


class Platform(_Strict):
    """A static box (the paper's terrace) whose top face is at `top_z_m`."""
    name: str = "platform"
    center_xy_m: Vec2
    size_m: Vec3 = (4.0, 4.0, 5.0)

    @field_validator("size_m")
    @classmethod
    def _positive(cls, v):
        if min(v) <= 0:
            raise ValueError(f"every size must be > 0, got {list(v)}")
        return v

    @property
    def top_z_m(self) -> float:
        return self.size_m[2]


class World(_Strict):
    wind: Wind = Wind(turbulence="none")
    platforms: list[Platform] = []
    gravity_m_s2: float = Field(9.81, gt=0, le=30)


class PayloadTruth(_Strict):
    """The payload as the world has it where it differs from what the robots are told (unset: as told)."""
    mass_kg: Optional[float] = Field(None, gt=0, le=5000)


class Payload(_Strict):
    mass_kg: float = Field(gt=0, le=5000, description="nominal mass: what the robots are told")
    truth: Optional[PayloadTruth] = Field(None, description="the world's payload where it differs (simulator only)")
    shape: Literal["box", "sphere"] = "box"
    size_m: Vec3 = (0.3, 0.3, 0.2)
    radius_m: float = Field(0.15, gt=0)
    start_m: Vec3 = (0.0, 0.0, 0.0)
    drag_coefficient: float = Field(1.05, ge=0)


class ControllerGains(_Strict):
    """Dissipative outer-loop coefficients (names as in the paper). Any field left None takes
    the controller's default; per-robot overrides go in `robots.list[k].controller`."""
    k_ij: Optional[float] = Field(None, ge=0)
    c_ij: Optional[float] = Field(None, ge=0)
    k_i: Optional[float] = Field(None, ge=0)
    c_i: Optional[float] = Field(None, ge=0)
    f_c: Optional[float] = Field(None, ge=0)
    k_track: Optional[float] = Field(None, ge=0)
    c_track: Optional[float] = Field(None, ge=0)
    k_yield: Optional[float] = Field(None, gt=0, description="N/m: tension admittance (robot yields under excess tension)")
    tension_ff: Optional[float] = Field(None, ge=0, le=1, description="share of the perceived horizontal cable pull fed forward")
    tension_ff_z: Optional[float] = Field(None, ge=0, le=1, description="same, vertical (default 0: the autopilot's hover-thrust estimate carries it)")
    tau_hor_s: Optional[float] = Field(None, ge=0, description="s: horizontal integral of the robot's virtual forces (rejects steady wind; 0: off)")
    k_sep: Optional[float] = Field(None, ge=0, description="N/m: robot-robot separation below sep_fraction x the design nearest spacing (default 0: off, see CONTROL.md)")
    sep_fraction: Optional[float] = Field(None, ge=0, le=1.5)
    c_sep: Optional[float] = Field(None, ge=0, description="N s/m: separation damper on the closing speed inside sep_fraction x the spacing (default 0: off)")
    sep_z_weight: Optional[float] = Field(None, ge=0, le=1, description="weight of the vertical offset in the separation distance and push (0: horizontal, default; 1: 3-D)")
    k_bearing: Optional[float] = Field(None, ge=0, description="N/rad: tangential pull back to the robot's design azimuth around the perceived payload (restores the ring's rotation; default 0: off)")
    follow_speed_m_s: Optional[float] = Field(None, ge=0, description="m/s: a neighbour this much off the reference velocity is faded out of the node springs (to 0 at twice it; default 0: off)")
    climb_fade_m: Optional[float] = Field(None, ge=0, le=5, description="m: the tension admittance's climb (an under-loaded or slack cable) fades out as the perceived payload rises above its reference, gone at this much above it (a thrown payload slackens the cables, and climbing after it keeps them slack; default 0: off)")
    k_radius: Optional[float] = Field(None, ge=0, le=200, description="N/m: radial pull to the design hook radius around the perceived payload while it hangs (unknown cable lengths otherwise scale the ring's radius; default 0: off)")
    neighbour_hold_s: Optional[float] = Field(None, ge=0, description="s: a neighbour whose LiDAR track was lost is held (fading) this long (0: off)")


class LinkBurst(_Strict):
    """Gilbert-Elliott bursty loss (protocol/link_model.py): per-packet good <-> bad transitions."""
    p_enter: float = Field(ge=0, lt=1, description="P(good -> bad) per packet")
    p_exit: float = Field(gt=0, le=1, description="P(bad -> good) per packet: mean burst 1/p_exit packets")
    loss_bad: float = Field(1.0, gt=0, le=1, description="loss probability in the bad state")


class LinkModel(_Strict):
    """A radio link's impairments, both ways (protocol/link_model.py; docs/MAVLINK.md "Link model")."""
    loss: float = Field(0.0, ge=0, lt=1, description="independent per-packet (MAVLink frame) loss")
    burst: Optional[LinkBurst] = None
    latency_s: float = Field(0.0, ge=0, le=10)
    jitter_s: float = Field(0.0, ge=0, le=10, description="std of the delay (FIFO: jitter never reorders)")
    reorder: float = Field(0.0, ge=0, lt=1, description="probability a packet is held reorder_delay_s longer")
    reorder_delay_s: float = Field(0.05, ge=0, le=10)
    duplicate: float = Field(0.0, ge=0, lt=1, description="probability a packet arrives twice")
    bandwidth_bps: Optional[float] = Field(None, gt=0, description="radio bit rate (e.g. 57600): frames queue and leave at it")
    queue_bytes: int = Field(4096, ge=280, le=1 << 24, description="radio queue; beyond it frames are dropped")

    def params(self) -> LinkParams:
        b = self.burst
        return LinkParams(loss=self.loss, latency_s=self.latency_s, jitter_s=self.jitter_s, reorder=self.reorder,
                          reorder_delay_s=self.reorder_delay_s, duplicate=self.duplicate,
                          bandwidth_bps=self.bandwidth_bps, queue_bytes=self.queue_bytes,
                          burst=None if b is None else GilbertElliott(b.p_enter, b.p_exit, b.loss_bad))


class RobotTruth(_Strict):
    """One robot as the world has it where it differs from what its flight stack is told
    (unset: as told). Only the simulator reads it (`Mission.world_truth`)."""
    cable_length_m: Optional[float] = Field(None, gt=0, le=50)
    thrust_scale: Optional[float] = Field(None, gt=0, le=5)
    counterweight_kg: Optional[float] = Field(None, ge=0, le=20)


TRUTH_FIELDS = tuple(RobotTruth.model_fields)     # the robot fields a `truth:` block may override


class ControllerAdditions(_Strict):
    """The `dissipative` law's additions to the paper's equations, each switchable by name
    (docs/CONTROL.md, "What we added"; all on by default). `dissipative_paper` is the same
    compiled law with all of them off. The baselines read the ones that apply to them
    (effective_mass, resting_payload, centre_integral, tension_feedforward; docs/BASELINES.md)."""
    centre_integral: StrictBool = True
    load_share_integral: StrictBool = True
    tension_admittance: StrictBool = True
    effective_mass: StrictBool = True
    vertical_hold: StrictBool = True
    centre_edge_gains: StrictBool = True
    tension_feedforward: StrictBool = True
    horizontal_integral: StrictBool = True
    separation: StrictBool = True
    follow_filter: StrictBool = True
    bearing: StrictBool = True
    ring_radius: StrictBool = True
    neighbour_hold: StrictBool = True
    member_filter: StrictBool = True
    resting_payload: StrictBool = True
    reference_altitude_nodes: StrictBool = True
    reference_payload_velocity: StrictBool = True


class FormationBaselineGains(_Strict):
    """Gains of the formation baseline (flightstack/control/baselines.py FormationGains; None: its default)."""
    k_c: Optional[float] = Field(None, ge=0)
    c_c: Optional[float] = Field(None, ge=0)
    k_t: Optional[float] = Field(None, ge=0)
    c_t: Optional[float] = Field(None, ge=0)
    tension_ff: Optional[float] = Field(None, ge=0, le=1)
    ff_tau_s: Optional[float] = Field(None, gt=0)
    ff_vertical: Optional[float] = Field(None, ge=0, le=1)
    slot_gate_m: Optional[float] = Field(None, gt=0)


class LeaderBaselineGains(_Strict):
    """Gains of the payload-leader baseline (baselines.py LeaderGains; None: its default)."""
    k_p: Optional[float] = Field(None, ge=0)
    k_d: Optional[float] = Field(None, ge=0)
    k_e: Optional[float] = Field(None, ge=0)
    tension_ff: Optional[float] = Field(None, ge=0, le=1)
    ff_tau_s: Optional[float] = Field(None, gt=0)
    ff_vertical: Optional[float] = Field(None, ge=0, le=1)


class Robot(_Strict):
    airframe: str = "quadrotor"
    cable_length_m: float = Field(2.02, gt=0, le=50, description="nominal: the length the robot is told")
    thrust_scale: float = Field(1.0, gt=0, le=5, description="capability: rotor thrust multiplier (nominal)")
    counterweight_kg: float = Field(0.0, ge=0, le=20, description="nominal dead weight carried")
    truth: Optional[RobotTruth] = Field(None, description="the world's values where they differ (simulator only)")
    start_m: Optional[Vec3] = None
    perception_range_m: Optional[float] = Field(None, gt=0)
    link: str = Field("memory://", description="autopilot link URL (memory://, udp://..., udpin://..., serial://...)")
    link_model: Optional[LinkModel] = Field(None, description="radio impairments on the autopilot link (None: perfect)")
    controller: ControllerGains = ControllerGains()
    attached: StrictBool = Field(True, description="cable hooked to the payload at start")


class Robots(_Strict):
    model_config = ConfigDict(extra="forbid", populate_by_name=True, allow_inf_nan=False)

    """Either `count` identical robots (with `defaults`) placed by `layout`, or an explicit `list`
    (entries without `start_m` are placed by `layout` too). See `Mission.robot_start_positions`."""
    count: Optional[int] = Field(None, ge=1, le=2000)
    layout: Literal["ring", "disc"] = Field(
        "ring", description="ring: one circle of radius ring_radius_m; disc: Vogel spiral with spacing_m")
    ring_radius_m: Optional[float] = Field(None, gt=0, description="default: 0.6 x cable length")
    spacing_m: float = Field(2.0, gt=0, description="nearest-neighbour spacing of the disc layout")
    defaults: Robot = Robot()
    items: Optional[list[Robot]] = Field(None, alias="list")

    @model_validator(mode="after")
    def _count_or_list(self):
        if self.count is None and not self.items:
            raise ValueError("give robots.count or a non-empty robots.list")
        if self.count is not None and self.items and self.count != len(self.items):
            raise ValueError(f"count is {self.count} but list has {len(self.items)} robots")
        return self


HANDOVER_MAX_RISE_M = 2.0   # with handover_tension_fraction: the hand-over happens at this rise even if the cable never got there


class TakeoffControl(_Strict):
    """`controller.takeoff`: how each robot leaves the ground and takes the payload (docs/CONTROL.md,
    "Take-off and lift-off"). Off (the defaults): AUTO.TAKEOFF to just below the taut-cable
    altitude, then the outer loop. Each robot uses only its own estimate and load cell."""
    hold_position: StrictBool = Field(
        False, description="take off in OFFBOARD over the point the robot was armed at (position setpoints and "
        "the stack's own horizontal wind integral) instead of AUTO.TAKEOFF")
    climb_speed_m_s: float = Field(1.0, gt=0, le=5, description="hold_position: climb rate to the take-off altitude")
    xy_p_1_s2: float = Field(
        1.0, ge=0, le=3, description="hold_position: acceleration feed-forward per metre of horizontal error from "
        "the armed point, on top of the autopilot's own position loop")
    xy_i_1_s3: float = Field(
        1.0, ge=0, le=3, description="hold_position: ... and per metre-second of it (the wind; PX4's integrator is "
        "slow)")
    pretension_fraction: Optional[float] = Field(
        None, gt=0, le=1, description="hold_position: climb fast only to where the shortest cable of "
        "pretension_cable_range would be taut, then rise at pretension_speed_m_s until the robot's own load cell "
        "reads this share of its planned tension (at most to where the longest would be), hold, and from "
        "transport_start_s lift with the payload reference (GNSS clock) until it has risen handover_rise_m; then "
        "the outer loop (None: off)")
    pretension_cable_range: tuple[float, float] = Field(
        (0.6, 1.4), description="shortest and longest cable, as shares of the nominal length, the search covers")
    pretension_speed_m_s: float = Field(0.25, gt=0, le=1, description="rise rate while looking for the pretension")
    handover_rise_m: float = Field(0.5, ge=0, le=5, description="payload reference rise at which the outer loop takes over")
    handover_tension_fraction: Optional[float] = Field(
        None, gt=0, le=1.5, description="pretension: hand over only once the own load cell (0.4 s low-pass) also "
        "reads this share of the planned tension, the payload hanging on the cable (at the latest after 2 m of rise; "
        "None: on the rise alone)")
    warm_hold_share: float = Field(
        0.0, ge=0, le=1.5, description="warm_handover: the law's vertical hold starts with this share of the own "
        "load cell's vertical pull (x m_eff / m, capped at the capability): 1 = the autopilot's hover thrust has "
        "learned none of it (it was in PX4's velocity integrator, which acceleration setpoints do not use)")
    liftoff_lead_m: Optional[float] = Field(
        None, gt=0, le=2, description="the law's lift-off: from the hand-over until the perceived payload first comes "
        "within this distance of its reference, the law's vertical reference (node layer, payload reference) is held "
        "at most this far (or the payload's lag at the take-over, if more) above the perceived payload, so the node layer rises with the payload's own progress "
        "(None: off, the reference as planned)")
    warm_handover: StrictBool = Field(
        False, description="hold_position: the outer loop takes over with its state started from the robot's present "
        "state (node-robot spring at rest, horizontal integral from the take-off's wind feed-forward) instead of zero")
    own_cable_slot: StrictBool = Field(
        False, description="pretension: from the hand-over on, the first time its own cable is taut, the robot measures "
        "the cable's length (own hook to the perceived payload's hook) and from then on its outer loop flies the slot "
        "shifted up or down by that cable's drop on the design radius minus the design drop (clipped to "
        "+-OWN_CABLE_LIFT_MAX_M, handed over at OWN_CABLE_RATE_M_S) instead of every robot at the nominal cable's altitude")
    paced_lift_lead_m: Optional[float] = Field(
        None, gt=0, le=1, description="pretension: from transport_start_s the lift setpoint runs at most this far above "
        "the robot (the autopilot's pull grows only as fast as its loop winds up, no position error builds under a "
        "payload that still rests) until the robot sees the payload leave the ground (its own camera: "
        "liftoff_detect_m up; payload unseen: its own climb on a taut cable); from that moment it holds and its own copy of the reference starts "
        "the lift (the reference re-timed to the perceived lift-off, for the rest of the flight) (None: off, the lift "
        "rises with the shared reference)")
    liftoff_detect_m: float = Field(
        0.1, gt=0, le=0.5, description="paced_lift_lead_m: the perceived payload rise (0.3 s low-pass) that counts as "
        "the payload leaving the ground")
    liftoff_wait_max_s: float = Field(
        4.0, gt=0, le=20, description="paced_lift_lead_m: the reference starts at the latest this long after "
        "transport_start_s, lift-off seen or not")

    @model_validator(mode="after")
    def _range_ordered(self):
        lo, hi = self.pretension_cable_range
        if not 0 < lo <= 1 <= hi <= 3:
            raise ValueError(f"pretension_cable_range: need 0 < shortest <= 1 <= longest <= 3, "
                             f"got {list(self.pretension_cable_range)}")
        return self

    @model_validator(mode="after")
    def _pretension_needs_hold(self):
        if self.pretension_fraction is not None and not self.hold_position:
            raise ValueError("pretension_fraction needs hold_position: true")
        return self

    @model_validator(mode="after")
    def _switches_that_act(self):
        """Keys that only act together with another: refused alone, so a campaign never sets one that
        changes nothing."""
        if self.warm_handover and not self.hold_position:
            raise ValueError("warm_handover needs hold_position: true")
        if self.warm_hold_share > 0 and not self.warm_handover:
            raise ValueError("warm_hold_share needs warm_handover: true")
        if self.own_cable_slot and self.pretension_fraction is None:
            raise ValueError("own_cable_slot needs pretension_fraction (the pretension measures the own cable)")
        if self.paced_lift_lead_m is not None and self.pretension_fraction is None:
            raise ValueError("paced_lift_lead_m needs pretension_fraction")
        if self.handover_tension_fraction is not None:
            if self.pretension_fraction is None:
                raise ValueError("handover_tension_fraction needs pretension_fraction")
            if self.handover_rise_m >= HANDOVER_MAX_RISE_M:
                raise ValueError(f"handover_tension_fraction needs handover_rise_m < {HANDOVER_MAX_RISE_M} "
                                 f"(the rise at which the hand-over happens whatever the cable reads), "
                                 f"got {self.handover_rise_m}")
        return self


class Controller(_Strict):
    type: Literal["dissipative", "dissipative_paper", "formation", "payload_leader"] = "dissipative"
    node_height_m: float = Field(
        1.6, gt=0, description="h_c above the robots' nominal altitude: virtual-node layer offset")
    gains: ControllerGains = ControllerGains()
    additions: ControllerAdditions = ControllerAdditions()
    formation_gains: FormationBaselineGains = FormationBaselineGains()
    leader_gains: LeaderBaselineGains = LeaderBaselineGains()
    max_speed_m_s: float = Field(1.0, gt=0, le=20)
    max_accel_m_s2: float = Field(0.5, gt=0, le=20)
    max_jerk_m_s3: float = Field(1.0, gt=0, le=100)
    control_rate_hz: float = Field(50.0, ge=10, le=500)
    # Robot capability as the flight stack knows it (it never reads the simulator): per robot,
    # mass = vehicle_mass_kg + counterweight_kg, max thrust = vehicle_max_thrust_n * thrust_scale.
    vehicle_mass_kg: float = Field(2.6, gt=0, description="nominal airframe mass (urdf/quadrotor.yaml)")
    vehicle_max_thrust_n: float = Field(88.0, gt=0, description="nominal full-throttle thrust (4 rotors)")
    vehicle_half_width_m: float = Field(
        0.52, gt=0, le=10, description="prop-tip envelope radius (urdf/quadrotor.yaml collision_radius_m): "
        "a released robot lands at least this (plus GNSS error) inside a platform's edge or outside its wall")
    load_thrust_fraction: float = Field(
        0.52, gt=0, le=1, description="share of max thrust a robot may spend on weight + cable (rest: control)")
    tilt_max_deg: float = Field(35.0, gt=0, le=80, description="outer-loop tilt limit (below MPC_TILTMAX_AIR)")
    hook_below_robot_m: float = Field(0.12, ge=0, description="cable hook below the robot centre")
    transport_start_s: float = Field(
        15.0, ge=0, description="mission time (GNSS clock) at which q_0(t) starts its first goal")
    epoch_unix_s: float = Field(float(SIM_GNSS_EPOCH_UNIX_S), description="GNSS (UNIX) time of mission t = 0")
    offboard_reentry: StrictBool = Field(False, description="re-enter OFFBOARD after an autopilot failsafe")
    fall_release_speed_m_s: Optional[float] = Field(
        3.0, gt=0, description="a robot whose own estimate sinks faster than this (for FALL_DETECT_S) while it "
        "carries opens its gripper, so a failed robot does not hang on the payload (None: never)")
    takeoff_slack_m: float = Field(0.35, ge=0, description="take-off this far below the taut-cable altitude")
    takeoff: TakeoffControl = TakeoffControl()

    @model_validator(mode="after")
    def _paper_has_no_additions(self):
        if self.type == "dissipative_paper" and "additions" in self.model_fields_set:
            raise ValueError("controller.additions: dissipative_paper is the paper's law without additions; "
                             "switch additions with type dissipative")
        return self


class Sensors(_Strict):
    mode: Literal["raycast", "geometric"] = "geometric"
    lidar_range_m: float = Field(8.0, gt=0)
    lidar_fov_deg: Vec2 = Field((-7.0, 53.0), description="vertical field of view (elevation from, to), degrees")
    lidar_noise_m: float = Field(0.03, ge=0)
    lidar_dropout: float = Field(0.05, ge=0, lt=1)
    camera_noise_bearing_deg: float = Field(1.0, ge=0)
    camera_noise_distance_frac: float = Field(0.05, ge=0)
    camera_miss_rate: float = Field(0.05, ge=0, lt=1)
    load_cell_noise_n: float = Field(0.2, ge=0)
    gnss_noise_m: float = Field(0.02, ge=0, description="RTK-like position noise (1 sigma)")
    rate_hz: Optional[float] = Field(
        None, gt=0, le=500, description="sensor frames per second handed to each flight stack in lockstep "
        "(None: every control tick); lower it for very large swarms")


class _Goal(_Strict):
    pass


class LiftGoal(_Goal):
    type: Literal["lift"]
    altitude_m: float = Field(gt=0, description="payload altitude to reach")


class GotoGoal(_Goal):
    type: Literal["goto"]
    position_m: Vec3 = Field(description="payload position to reach")


class HoldGoal(_Goal):
    type: Literal["hold"]
    duration_s: float = Field(gt=0)


class LowerGoal(_Goal):
    type: Literal["lower"]
    platform: Optional[str] = None
    altitude_m: Optional[float] = None


class ReleaseGoal(_Goal):
    type: Literal["release"]


class LandGoal(_Goal):
    type: Literal["land"]


Goal = Annotated[Union[LiftGoal, GotoGoal, HoldGoal, LowerGoal, ReleaseGoal, LandGoal], Field(discriminator="type")]


class _Event(_Strict):
    t_s: float = Field(ge=0)
    robot: int = Field(ge=1)


class ReleaseEvent(_Event):
    type: Literal["release"]


class MotorFailureEvent(_Event):
    type: Literal["motor_failure"]
    motor: Optional[int] = Field(None, ge=1, le=4, description="None: all motors")


class LinkLossEvent(_Event):
    type: Literal["link_loss"]
    duration_s: float = Field(gt=0)


class LinkDegradeEvent(_Event):
    """The robot's link has `link_model` instead of its own for `duration_s` (link_loss: nothing passes)."""
    type: Literal["link_degrade"]
    duration_s: float = Field(gt=0)
    link_model: LinkModel


class PerceptionDropoutEvent(_Event):
    type: Literal["perception_dropout"]
    duration_s: float = Field(gt=0)


class JoinEvent(_Event):
    type: Literal["join"]


class GnssGlitchEvent(_Event):
    """The robot's GNSS fails for `duration_s`, as MAV_CMD_INJECT_FAILURE on the GPS does (one
    mechanism: the estimator's GNSS fault; wrong: a 1 deg / 100 m jump the EKF gates out)."""
    type: Literal["gnss_glitch"]
    duration_s: float = Field(gt=0)
    failure: Literal["wrong", "stuck", "off"] = "wrong"


Event = Annotated[Union[ReleaseEvent, MotorFailureEvent, LinkLossEvent, LinkDegradeEvent, PerceptionDropoutEvent,
                        JoinEvent, GnssGlitchEvent],
                  Field(discriminator="type")]


class Success(_Strict):
    """Pass/fail criteria of a flight (checked by `swarmlift.report.summary`)."""
    delivery_tolerance_m: float = Field(1.0, gt=0)
    max_tracking_error_p95_m: Optional[float] = Field(None, gt=0)
    require_delivery: StrictBool = True
    allow_collisions: StrictBool = False
    min_altitude_m: Optional[float] = Field(
        None, description="payload must have reached this altitude at some time (lift-only missions)")
    max_tension_balance: Optional[float] = Field(
        None, ge=1, description="largest over smallest mean tension among attached robots")
    allow_payload_drop: StrictBool = False
    allow_robot_down: StrictBool = Field(
        False, description="a robot still hooked on that sinks to its support while the payload hangs "
        "(crashed, or dragged down) fails the flight unless this is true")
    max_tilt_deg: Optional[float] = Field(
        None, gt=0, le=180, description="no robot may tilt more than this at any physics step (the recorder's "
        "max_tilt_deg, every robot): a robot flipped in the air and hanging on its cable is not within reach of "
        "its support, so allow_robot_down does not see it (None: not checked)")


class Report(_Strict):
    """What the flight recorder writes (see `swarmlift.report`)."""
    rate_hz: float = Field(20.0, ge=1, le=100, description=(
        "highest recording rate (timeseries.csv, telemetry.rrd): the recorder keeps every k-th control "
        "tick, k = ceil(control_rate_hz / rate_hz), so 50 Hz control and 20 Hz give 16.7 Hz"))
    rrd: StrictBool = True
    plots: StrictBool = True


class Mission(_Strict):
    name: str = Field(min_length=1, max_length=128, description="also names the run folder: no path "
                      "separators, control characters or leading dot")
    description: str = ""
    frame: Literal["ENU"] = Field("ENU", description="local frame: x east, y north, z up, metres from home")
    seed: int = 0
    duration_s: float = Field(120.0, gt=0, le=36000)
    physics_rate_hz: float = Field(500.0, ge=200, le=5000)
    autopilot_rate_hz: float = Field(250.0, ge=100, le=1000)
    home: Home = Home()
    world: World = World()
    payload: Payload
    robots: Robots
    controller: Controller = Controller()
    sensors: Sensors = Sensors()
    goals: list[Goal] = []
    events: list[Event] = []
    success: Success = Success()
    report: Report = Report()
    _view_robot: Optional[int] = PrivateAttr(None)    # set on the missions robot_view() returns

    @field_validator("name")
    @classmethod
    def _name_is_a_safe_folder_name(cls, v: str) -> str:
        bad = sorted({c for c in v if c in "/\\" or ord(c) < 32 or ord(c) == 127})
        if bad:
            raise ValueError(f"must not contain {', '.join(repr(c) for c in bad)}")
        if v.startswith(".") or v != v.strip():
            raise ValueError("must not start with '.' or start or end with spaces")
        return v

    @model_validator(mode="after")
    def _cross_checks(self):
        """Checks across sections; every problem is one line `field.path: message`."""
        problems = []
        n = self.robot_count
        for k, ev in enumerate(self.events):
            if ev.robot > n:
                problems.append(f"events[{k}].robot: there are {n} robots, got {ev.robot}")
            if isinstance(ev, JoinEvent) and ev.robot <= n and self.robot(ev.robot).attached:
                problems.append(f"events[{k}]: robot {ev.robot} joins but starts attached "
                                f"(set robots.list[{ev.robot - 1}].attached: false)")
            if ev.t_s >= self.duration_s:
                problems.append(f"events[{k}].t_s: must be < duration_s ({self.duration_s}), got {ev.t_s}")
        names = [p.name for p in self.world.platforms]
        for k, name in enumerate(names):
            if name in names[:k]:
                problems.append(f"world.platforms[{k}].name: duplicate platform name {name!r}")
        for k, g in enumerate(self.goals):
            if isinstance(g, LowerGoal):
                if g.platform is not None and g.platform not in names:
                    problems.append(f"goals[{k}].platform: no platform named {g.platform!r} (have {sorted(names)})")
                if (g.platform is None) == (g.altitude_m is None):
                    problems.append(f"goals[{k}]: give exactly one of platform or altitude_m")
        problems += self._rate_problems() + self._start_problems()
        problems += self._robot_name_problems() + self._time_problems() + self._range_problems()
        lo, hi = self.sensors.lidar_fov_deg
        if not -90.0 <= lo < hi <= 90.0:
            problems.append(f"sensors.lidar_fov_deg: must be [from, to] with -90 <= from < to <= 90, got {[lo, hi]}")
        for k, g in enumerate(self.goals):
            if isinstance(g, GotoGoal) and g.position_m[2] < 0:
                problems.append(f"goals[{k}].position_m: below ground (z < 0), got {list(g.position_m)}")
            if isinstance(g, LowerGoal) and g.altitude_m is not None and g.altitude_m < 0:
                problems.append(f"goals[{k}].altitude_m: below ground, got {g.altitude_m}")
        if problems:
            raise ValueError("\n".join(problems))
        return self

    def _rate_problems(self) -> list[str]:
        """physics >= autopilot >= control >= sensors; the autopilot and the controller run every
        k-th physics step, so physics_rate_hz must be a whole multiple of both."""
        out = []
        phys, ap, ctrl = self.physics_rate_hz, self.autopilot_rate_hz, self.controller.control_rate_hz
        for name, rate, above_name, above in (("autopilot_rate_hz", ap, "physics_rate_hz", phys),
                                              ("controller.control_rate_hz", ctrl, "autopilot_rate_hz", ap)):
            if rate > above * (1 + RATE_RATIO_TOL):
                out.append(f"{name}: must be <= {above_name} ({above:g}), got {rate:g}")
        for name, rate in (("autopilot_rate_hz", ap), ("controller.control_rate_hz", ctrl)):
            ratio = phys / rate
            if rate <= phys * (1 + RATE_RATIO_TOL) and abs(ratio - round(ratio)) > RATE_RATIO_TOL * ratio:
                out.append(f"{name}: physics_rate_hz ({phys:g}) must be a whole multiple of it, got {rate:g}")
        rate = self.sensors.rate_hz
        if rate is not None and rate > ctrl * (1 + RATE_RATIO_TOL):
            out.append(f"sensors.rate_hz: must be <= controller.control_rate_hz ({ctrl:g}), got {rate:g}")
        return out

    def _start_problems(self) -> list[str]:
        """Robots below ground, on top of each other, or whose cable cannot reach the payload."""
        import numpy as np

        out = []
        pos = self.robot_start_positions()
        for i in np.flatnonzero(pos[:, 2] < 0)[:5]:
            out.append(f"robots[{i + 1}].start_m: below ground (z < 0), got {pos[i].round(3).tolist()}")
        n = len(pos)
        for lo in range(0, n, 256):            # pairwise distances in blocks (2000 robots: 4M pairs)
            d = np.linalg.norm(pos[lo:lo + 256, None, :] - pos[None, :, :], axis=2)
            rows, cols = np.nonzero(d < MIN_START_SEPARATION_M)
            for r, c in zip(rows, cols):
                i = lo + int(r)
                if int(c) > i:
                    out.append(f"robots[{i + 1}].start_m: {d[r, c]:.3f} m from robot {int(c) + 1} (robots "
                               f"must start at least {MIN_START_SEPARATION_M} m apart)")
                    if len(out) >= 10:
                        return out
        pay = np.asarray(self.payload.start_m[:2])
        # nearest point of the payload's footprint: no anchor is closer, so this only refuses
        # a cable that is certainly stretched at start
        half = (np.asarray(self.payload.size_m[:2]) / 2 if self.payload.shape == "box"
                else np.full(2, self.payload.radius_m))
        for k in range(1, n + 1):
            r = self.robot_truth(k)               # the world's cable is the one that would stretch
            rel = pos[k - 1, :2] - pay
            reach = float(np.linalg.norm(rel - np.clip(rel, -half, half)))
            if r.attached and reach > r.cable_length_m:
                out.append(f"robots[{k}].start_m: {reach:.2f} m from the payload's edge horizontally, beyond "
                           f"its {r.cable_length_m} m cable (it would start stretched)")
                if len(out) >= 10:
                    break
        return out

    def _robot_name_problems(self) -> list[str]:
        """Airframes that exist in the catalogue (mission.airframes) and link URLs that parse
        (protocol.link_url), each named by the field that set it."""
        from mission.airframes import airframe_names, airframe_problem
        from protocol.link_url import parse_link_url

        known = airframe_names()
        out = []
        entries = [("robots.defaults", self.robots.defaults)]
        entries += [(f"robots.list[{k}]", r) for k, r in enumerate(self.robots.items or [])]
        for where, r in entries:
            everything = where == "robots.defaults"          # list entries: only what they set
            if everything or "airframe" in r.model_fields_set:
                why = airframe_problem(r.airframe, known)
                if why:
                    out.append(f"{where}.airframe: {why}")
            if everything or "link" in r.model_fields_set:
                try:
                    parse_link_url(r.link)
                except ValueError as err:
                    out.append(f"{where}.link: {err}")
            if len(out) >= 10:
                break
        return out

    def _time_problems(self) -> list[str]:
        """Things scheduled after the mission ends never happen: refuse them."""
        out = []
        start = self.controller.transport_start_s
        if self.goals and start >= self.duration_s:
            out.append(f"controller.transport_start_s: the goals start after the mission ends "
                       f"(duration_s {self.duration_s:g}), got {start:g}")
        for k, g in enumerate(self.world.wind.gusts):
            if g.t_s >= self.duration_s:
                out.append(f"world.wind.gusts[{k}].t_s: must be < duration_s ({self.duration_s:g}), got {g.t_s:g}")
        return out

    def _range_problems(self) -> list[str]:
        """Angles and physical constants inside what the world and MAVLink can represent."""
        out = []

        def need(ok: bool, field: str, rule: str, value) -> None:
            if not ok:
                out.append(f"{field}: must be {rule}, got {value}")

        need(0 <= self.seed <= 2**63 - 1, "seed", "a whole number 0..2^63-1 (numpy seeds are non-negative)", self.seed)
        need(-360.0 <= self.world.wind.direction_deg <= 360.0, "world.wind.direction_deg",
             "within [-360, 360] degrees", self.world.wind.direction_deg)
        need(MIN_HOME_ALT_M <= self.home.alt_m <= MAX_HOME_ALT_M, "home.alt_m",
             f"within [{MIN_HOME_ALT_M:g}, {MAX_HOME_ALT_M:g}] m AMSL", self.home.alt_m)
        need(0.0 <= self.controller.epoch_unix_s <= MAX_EPOCH_UNIX_S, "controller.epoch_unix_s",
             f"within [0, {MAX_EPOCH_UNIX_S:g}] (UNIX seconds up to 2100)", self.controller.epoch_unix_s)
        need(self.sensors.camera_noise_bearing_deg <= 180.0, "sensors.camera_noise_bearing_deg",
             "<= 180 degrees", self.sensors.camera_noise_bearing_deg)
        for k, g in enumerate(self.world.wind.gusts):
            need(max(abs(a) for a in g.amplitude_m_s) <= 60.0, f"world.wind.gusts[{k}].amplitude_m_s",
                 "within +-60 m/s per axis", list(g.amplitude_m_s))
        size = self.payload.size_m
        need(min(size) > 0 and max(size) <= 100.0, "payload.size_m", "> 0 and <= 100 m per side", list(size))
        need(self.payload.radius_m <= 50.0, "payload.radius_m", "<= 50 m", self.payload.radius_m)
        need(self.payload.start_m[2] >= 0.0, "payload.start_m", "on or above the ground (z >= 0)",
             list(self.payload.start_m))
        places = [("payload.start_m", self.payload.start_m)]
        places += [(f"goals[{k}].position_m", g.position_m) for k, g in enumerate(self.goals) if isinstance(g, GotoGoal)]
        places += [(f"world.platforms[{k}].center_xy_m", p.center_xy_m) for k, p in enumerate(self.world.platforms)]
        places += [(f"robots.list[{k}].start_m", r.start_m) for k, r in enumerate(self.robots.items or [])
                   if r.start_m is not None]
        if self.robots.defaults.start_m is not None:
            places.append(("robots.defaults.start_m", self.robots.defaults.start_m))
        for field, v in places:
            need(max(abs(c) for c in v) <= MAX_COORD_M, field, f"within +-{MAX_COORD_M:g} m of home", list(v))
            if len(out) >= 20:
                break
        for k, p in enumerate(self.world.platforms):
            need(max(p.size_m) <= 1000.0, f"world.platforms[{k}].size_m", "<= 1000 m per side", list(p.size_m))
        return out

    @property
    def robot_count(self) -> int:
        return len(self.robots.items) if self.robots.items else int(self.robots.count)

    def robot(self, k: int) -> Robot:
        """Robot number k (1-based, as in the file), defaults merged (a list entry's `truth`
        overrides the defaults' `truth` field by field). Its top-level values are the NOMINAL
        ones (what the robot is told); `truth` holds the world's deviations."""
        if self.robots.items:
            r = self.robots.items[k - 1]
            base = self.robots.defaults.model_dump(exclude_unset=True)
            own = r.model_dump(exclude_unset=True)
            if base.get("truth") and own.get("truth"):
                own["truth"] = {**base["truth"], **own["truth"]}
            base.update(own)
            return Robot(**base)
        return self.robots.defaults.model_copy(deep=True)

    def robots_all(self) -> list[Robot]:
        """[robot(k) for k = 1..N] for readers: a `count` swarm shares ONE copy of the defaults
        (do not mutate the entries), so a 500-robot design costs one copy, not 500."""
        if self.robots.items:
            return [self.robot(k) for k in range(1, self.robot_count + 1)]
        return [self.robots.defaults.model_copy(deep=True)] * self.robot_count

    def robot_truth(self, k: int) -> Robot:
        """Robot k as the world has it: its `truth` values folded into the nominal fields."""
        return _fold_truth(self.robot(k))

    @property
    def has_truth(self) -> bool:
        """True when any `truth:` block sets a value (the world differs from what robots are told)."""
        rb = self.robots
        return (_sets(self.payload.truth) or _sets(rb.defaults.truth)
                or any(_sets(r.truth) for r in rb.items or ()))

    def world_truth(self) -> "Mission":
        """The world as it is, for the simulator: every `truth` override folded into its nominal
        field, no `truth` left (the mission itself when it has none). Robot starts are kept."""
        if not self.has_truth:
            return self
        n = self.robot_count
        robots = self.robots.model_copy(update={
            "items": [self.robot_truth(k) for k in range(1, n + 1)], "count": n,
            "defaults": _fold_truth(self.robots.defaults), "ring_radius_m": self._ring_radius_m()})
        pay = self.payload
        mass = pay.mass_kg if pay.truth is None or pay.truth.mass_kg is None else pay.truth.mass_kg
        return self.model_copy(update={"robots": robots,
                                       "payload": pay.model_copy(update={"mass_kg": mass, "truth": None})})

    def robot_view(self, k: int) -> "Mission":
        """What robot k's flight stack is told (the only mission a flight stack is built from):
        no `truth` anywhere; robot k's own nominal values; every other robot is the swarm's
        nominal (`robots.defaults`) at its start position and hook state (the layout the operator
        set up), since a robot is not told the others' cables, capabilities, ranges or gains;
        of the events only robot k's own planned actions (its release, its join) are left:
        faults are the world's, the others' actions it must notice through its sensors.
        Idempotent: the view of a view is itself."""
        if not 1 <= k <= self.robot_count:
            raise ValueError(f"robot must be 1..{self.robot_count}, got {k}")
        if self._view_robot == k:
            return self
        rb = self.robots
        defaults = rb.defaults.model_copy(update={"truth": None})
        update = {"defaults": defaults, "ring_radius_m": self._ring_radius_m()}
        if rb.items:
            nominal = defaults.model_dump(exclude_unset=True)
            items = []
            for j, r in enumerate(rb.items, start=1):
                if j == k:
                    items.append(self.robot(k).model_copy(update={"truth": None}))
                    continue
                seen = {f: getattr(r, f) for f in ("start_m", "attached") if f in r.model_fields_set}
                items.append(Robot(**{**nominal, **seen}))
            update["items"] = items
        events = [ev for ev in self.events if isinstance(ev, (ReleaseEvent, JoinEvent)) and ev.robot == k]
        view = self.model_copy(update={
            "robots": rb.model_copy(update=update), "events": events,
            "payload": self.payload.model_copy(update={"truth": None})})
        view._view_robot = k
        return view

    @property
    def view_robot(self) -> Optional[int]:
        """k when this mission is robot k's view (robot_view), else None."""
        return self._view_robot

    def _ring_radius_m(self) -> float:
        """The ring layout's radius (robots.ring_radius_m, default 0.6 x robot 1's nominal cable)."""
        return self.robots.ring_radius_m or 0.6 * self.robot(1).cable_length_m

    def platform(self, name: str) -> Platform:
        for p in self.world.platforms:
            if p.name == name:
                return p
        raise KeyError(name)

    def robot_start_positions(self):
        """(N, 3) ENU start positions (robot centres, on the ground unless `start_m` says
        otherwise): explicit `start_m`, else the `robots.layout` around the payload start."""
        import numpy as np

        n = self.robot_count
        px, py, pz = self.payload.start_m
        out = np.zeros((n, 3))
        if self.robots.layout == "disc":
            # Vogel (sunflower) spiral: area per robot ~ spacing^2, nearest distance ~ spacing.
            k = np.arange(n) + 0.5
            r = self.robots.spacing_m * np.sqrt(k / np.pi) * 1.05
            a = k * np.pi * (3.0 - np.sqrt(5.0))
        else:
            radius = self._ring_radius_m()
            r = np.full(n, radius)
            a = 2.0 * np.pi * np.arange(n) / n
        out[:, 0] = px + r * np.cos(a)
        out[:, 1] = py + r * np.sin(a)
        out[:, 2] = pz
        for k, rb in enumerate(self.robots_all()):
            if rb.start_m is not None:
                out[k] = rb.start_m
        return out


def _sets(truth: Optional[BaseModel]) -> bool:
    return truth is not None and any(v is not None for v in truth.model_dump().values())


def _fold_truth(r: Robot) -> Robot:
    """`r` with its truth values in place of the nominal ones and no truth left."""
    if r.truth is None:
        return r
    over = {f: v for f, v in r.truth.model_dump().items() if v is not None}
    return r.model_copy(update={**over, "truth": None})
