"""The mission's `controller` section (pydantic): the outer loop's type, gains and additions, the
baselines' gains, the robot capability the flight stack is told, and the take-off. Documented for
users in `mission/README.md`; `mission.schema` re-exports every name."""
from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import Field, StrictBool, model_validator

from protocol.constants import SIM_GNSS_EPOCH_UNIX_S
from mission.schema_base import OffWord, _Strict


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
    sep_full_envelopes: Optional[float] = Field(None, ge=0, le=5, description="the separation damper at full strength at this many of the robot's own prop-envelope diameters (2 x vehicle_half_width_m, the nominal airframe; 1: where the envelopes touch) instead of kernels.SEP_ENVELOPE_FRACTION x the design spacing (a property of the ring, not of the robot); default 0: the latter (CONTROL.md \"A neighbour in HOLD\")")
    k_bearing: Optional[float] = Field(None, ge=0, description="N/rad: tangential pull back to the robot's design azimuth around the perceived payload (restores the ring's rotation; default 0: off)")
    follow_speed_m_s: Optional[float] = Field(None, ge=0, description="m/s: a neighbour this much off the reference velocity is faded out of the node springs (to 0 at twice it; default 0: off)")
    climb_fade_m: Optional[float] = Field(None, ge=0, le=5, description="m: the tension admittance's climb (an under-loaded or slack cable) fades out as the perceived payload rises above its reference, gone at this much above it (a thrown payload slackens the cables, and climbing after it keeps them slack; default 0: off)")
    k_radius: Optional[float] = Field(None, ge=0, le=200, description="N/m: radial pull to the design hook radius around the perceived payload while it hangs (unknown cable lengths otherwise scale the ring's radius; default 0: off)")
    pull_change_tau_s: Optional[float] = Field(None, ge=0, le=60, description="s: changes of the robot's vertical cable pull (own load cell) are fed forward, fading with this time constant: the autopilot's hover-thrust estimate carries only the steady pull it has learned, so a cable that unloads does not make the robot climb (default 0: off)")
    pull_rise_share: Optional[float] = Field(None, ge=0, le=1, description="pull_change_tau_s: share of a growing pull that is fed forward (default 1; 0: only an unloading cable is fed, the robot gives way to a snatch as without the term)")
    unload_inward_ratio: Optional[float] = Field(None, ge=0, le=1, description="while the robot's vertical cable pull (own load cell) is below this share of the slow pull its autopilot has learned (the pull_change_tau_s low-pass, 3 s without it), the node-robot spring's and damper's horizontal push towards the payload axis fades out (gone 0.25 below it); the vertical part stays: a robot climbing on an unloading cable is pulled back down, not in (default 0: off)")
    unload_inward_vz_m_s: Optional[float] = Field(None, ge=0, le=5, description="m/s: unload_inward_ratio acts only while the payload hangs and the reference's vertical speed (the node layer's) is below this, i.e. not in the lift-off, the lift and the lowering (default 0: always)")
    node_drop_floor_m: Optional[float] = Field(None, ge=0, le=3, description="m: a hook less than this above the payload point the nodes use gets its virtual node on the node layer, out along its horizontal offset as if it hung this far above (the paper's formula puts the node below a hook that is below the payload point, and the node-robot spring pulls the robot down: after a motor failure the payload sinks, the survivors dragged below its reference altitude dive and release; default 0: off)")
    k_payload: Optional[float] = Field(None, ge=0, le=100, description="N/m: horizontal pull along the perceived payload's error to its reference (low-passed, kernels.PAYLOAD_PULL_TAU_S) while it hangs, capped at half the robot's capability (the formation's translation is otherwise held only by the centre springs; default 0: off)")
    radius_nodes_incl: Optional[float] = Field(None, ge=0, le=1, description="radius_nodes: the virtual nodes from the hooks' horizontal offset at fixed drops, so the node springs hold each hook's radius from the payload, not its cable's direction (unknown cable lengths otherwise scale the ring); the own hook's radius is min(design radius, this x the own cable as own_cable_slot measured it; the nominal before), its height follows its cable (default 0: off; CONTROL.md \"A ring that keeps its radius\")")
    node_rate_drop_share: Optional[float] = Field(None, ge=0, le=1.5, description="the virtual nodes' horizontal velocity (the paper's dq_i in the node dampers, the friction and the node-robot damper c_i) taken with the drop h_i - h_{n+1} floored at this share of the design drop (own: its own design v_i; neighbours: the nominal): a hook below its design drop otherwise moves its node sideways by rel (h_c - h_p) / dz^2 per m/s of its own climb, the damper c_i answers it, and behind the link and autopilot latency the vertical loop rings (CONTROL.md \"The vertical loop that rings\"; default 0: off; the nodes themselves unchanged)")
    yield_climb_m_s: Optional[float] = Field(None, ge=0, le=5, description="m/s: the tension admittance's climb (its yield falling: the own cable pulled less than its planned share) at most this fast; a cable that goes slack otherwise asks for (its tension) / k_yield of climb (0.8-1.7 m on the faults ring) within ~0.5 s and the robot climbs into its own slack cable (CONTROL.md \"The vertical loop that rings\"; default 0: off; sinking under a harder pull is not bounded)")
    sep_blind_scale: Optional[float] = Field(None, ge=0, le=5, description="the separation barrier against a neighbour "
        "above this robot and outside that neighbour's LiDAR view (this robot below the nominal sensors.lidar_fov_deg's "
        "lower edge seen from it: it cannot see this robot, its own barrier does not act) scaled by this (2: both "
        "robots' shares; default 0: off, as 1; CONTROL.md \"The upper robot that cannot see\")")
    sep_blind_down_share: Optional[float] = Field(None, ge=0, le=1, description="with sep_blind_scale: this share of "
        "the added barrier pushes the robot straight down (away from the neighbour above that cannot see it) instead "
        "of sideways (default 0)")
    node_rest_map: Optional[float] = Field(None, ge=0, le=1, description="> 0: on (mapped_rest_lengths): each node-node spring rests at the node-layer length of a hook pair one design hook spacing apart at that edge's place, mapped through the design cable lines, instead of one node-layer rest length for all edges, and each node's centre rest length absorbs the node springs' radial residual at the design, so the designed layout is an equilibrium; on swarm_500's disc the one rest length (5.75 m) compresses every inner edge (2.3-3.8 m) and the compressed lattice buckles (CONTROL.md \"A disc's node springs\"; default 0: off)")
    node_edge_fade: Optional[float] = Field(None, ge=0, le=1, description="> 0: on, with node_rest_map: each node-node spring's weight (not its damper's) falls linearly from 1 at the hooks' rest spacing to 0 at the perception range (a neighbour entering the range otherwise adds a step of attraction, and a disc that contracts draws more neighbours into range; CONTROL.md \"A disc's node springs\"; default 0: off)")
    cable_anchor_share: Optional[float] = Field(None, ge=0, le=1, description="> 0: on: while the camera does not see the payload (beyond its range) and the own low-passed cable tension is at least this share of its nominal, the load-share integral's payload-altitude anchor takes the payload hook's altitude along the own cable (own hook + the own nominal cable along the load cell's pull direction); without it an unseen payload's altitude is not anchored at all (swarm_500: 40 m cables, camera range 25 m; CONTROL.md \"The unseen payload's altitude\"; default 0: off)")
    neighbour_hold_s: Optional[float] = Field(None, ge=0, description="s: a neighbour whose LiDAR track was lost is held (fading) this long (0: off)")
    vz_band_m_s: Optional[float] = Field(None, ge=0, le=5, description="m/s: while hooked on, the law's vertical acceleration is clipped so that the robot's vertical speed is pulled back into this band around the node layer's (the reference's) with time constant kernels.VZ_BAND_TAU_S (a robot that climbs after its node on a short or slack cable snatches the payload up; default 0: off)")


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
    pull_change_feedforward: StrictBool = True
    unload_inward_gate: StrictBool = True
    low_hook_node: StrictBool = True
    payload_pull: StrictBool = True
    radius_nodes: StrictBool = True
    mapped_rest_lengths: StrictBool = True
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
    sep_share: Optional[float] = Field(None, ge=0, le=2, description="the dissipative law's separation barrier (controller.gains k_sep, c_sep, sep_fraction, sep_z_weight, sep_full_envelopes, on the robot's own LiDAR tracks) flown by the formation baseline at this share, as a force on its nominal mass (default 0: off; CONTROL.md \"A neighbour in HOLD\")")
    follow_speed_m_s: Optional[float] = Field(None, ge=0, description="m/s: a tracked neighbour this much off the reference velocity (an autopilot in HOLD) fades out of the consensus terms (to 0 at twice it), as the dissipative law's follow_filter (default 0: off)")


class LeaderBaselineGains(_Strict):
    """Gains of the payload-leader baseline (baselines.py LeaderGains; None: its default)."""
    k_p: Optional[float] = Field(None, ge=0)
    k_d: Optional[float] = Field(None, ge=0)
    k_e: Optional[float] = Field(None, ge=0)
    tension_ff: Optional[float] = Field(None, ge=0, le=1)
    ff_tau_s: Optional[float] = Field(None, gt=0)
    ff_vertical: Optional[float] = Field(None, ge=0, le=1)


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
    warm_rest_length: StrictBool = Field(
        False, description="warm_handover: the node-robot spring starts at rest whatever the robot's offset from its "
        "nominal slot (the part beyond the tension admittance's range goes into the node-robot rest length, the "
        "own_cable_slot channel, and is kept until own_cable_slot measures the cable; the admittance starts at zero "
        "yield) instead of the admittance's integral alone, capped at its range")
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
        if self.warm_rest_length and not self.warm_handover:
            raise ValueError("warm_rest_length needs warm_handover: true")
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


class DeliveryControl(_Strict):
    """`controller.delivery`: each robot trims its own copy of the reference onto where its own camera
    sees the payload while the reference is slow (flightstack/reference_centring.py, docs/CONTROL.md
    "Delivery centring"). Off by default; on, it acts the same on every outer loop."""
    centre_tau_s: Optional[float] = Field(
        None, gt=0, le=60, description="s: integral time of the trim: while the goal is goto / hold / lower, the "
        "reference's horizontal speed is at most centre_speed_m_s, the robot carries in TRANSPORT with a fresh own "
        "state and sees the payload, its reference (q_0 and the payload point) moves against the perceived payload's "
        "low-passed offset from the planned payload point at offset / centre_tau_s; otherwise the trim is held "
        "(None: off)")
    centre_filter_s: float = Field(
        1.5, gt=0, le=20, description="s: low-pass of the perceived offset before it is integrated (the payload's "
        "swing: ~3.5 s period on 3.5 m cables)")
    centre_max_m: float = Field(1.5, gt=0, le=5, description="m: largest horizontal trim")
    centre_speed_m_s: float = Field(
        0.25, ge=0, le=5, description="m/s: the trim integrates only while the reference's horizontal speed is at "
        "most this (the goto's end, holds, the lowering; a payload lagging a moving reference is not an offset)")
    descend_max_m: float = Field(
        0.0, ge=0, le=5, description="m: with centring on, the altitude is trimmed too, downwards only, by at most "
        "this much: a payload hanging above its reference is lowered further instead of released in the air "
        "(0: horizontal only)")

    @model_validator(mode="after")
    def _switches_that_act(self):
        if self.centre_tau_s is None and self.descend_max_m > 0:
            raise ValueError("descend_max_m needs centre_tau_s (delivery centring on)")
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
    offboard_reentry_fast: StrictBool = Field(
        False, description="with offboard_reentry: when the own state telemetry comes back after a gap longer than PX4's "
        "COM_OF_LOSS_T (1 s: no setpoint can have arrived either, so the autopilot holds), command OFFBOARD "
        "after one streamed setpoint instead of waiting for a heartbeat (1 Hz) to show the HOLD and "
        "streaming 0.5 s (PX4 v1.12's commander makes offboard available at the first fresh setpoint; "
        "CONTROL.md \"A neighbour in HOLD\")")
    offboard_reentry_warm: StrictBool = Field(
        False, description="with offboard_reentry: the outer loop takes the robot back warm after an autopilot hold "
        "(as PX4's flight tasks start from the present state on a mode switch): until OFFBOARD is accepted its "
        "fast state starts each step from the own present state (the load-share integral matched to the present "
        "node-robot distance, the filters re-seeded) with the slow integrals (vertical hold, wind, centre) as they "
        "were when the hold began, and it is not reset when the heartbeat confirms OFFBOARD "
        "(CONTROL.md \"The law's re-entry after a hold\")")
    ekf_origin: Annotated[Literal["off", "check", "set"], OffWord] = Field(
        "off", description="before arming: off = trust the autopilot's EKF origin; check = arm only while its "
        "GPS_GLOBAL_ORIGIN is within ekf_origin_tolerance_m of the mission home; set = send SET_GPS_GLOBAL_ORIGIN "
        "(the mission home) until it is, then as check (docs/REAL_HARDWARE.md)")
    ekf_origin_tolerance_m: float = Field(
        0.05, ge=0.01, le=100, description="m: largest distance (3-D) between the autopilot's EKF origin and the "
        "mission home that ekf_origin check/set accept (at least 0.01: GPS_GLOBAL_ORIGIN carries whole 1e-7 deg, "
        "up to ~7 mm off a home between them)")
    fall_release_speed_m_s: Optional[float] = Field(
        3.0, gt=0, description="a robot whose own estimate sinks faster than this (for FALL_DETECT_S) while it "
        "carries opens its gripper, so a failed robot does not hang on the payload (None: never)")
    fall_release_tilt_deg: Optional[float] = Field(
        None, gt=0, lt=180, description="a robot whose own attitude (ATTITUDE_QUATERNION) is tilted more than this "
        "(for FALL_DETECT_S) while it carries opens its gripper too: a motor out rolls the vehicle over well before it "
        "sinks at fall_release_speed_m_s (None: off)")
    fall_release_thrust_share: Optional[float] = Field(
        None, gt=0, le=2, description="a robot sinking at fall_release_speed_m_s keeps its cable while it is upright "
        "(tilt below 45 deg) and its own vertical thrust, m (a_z + g) - F_z from its IMU (HIGHRES_IMU) and load cell, "
        "carries at least this share of its weight: a healthy vehicle pulled down by its cable, not a failing one "
        "(docs/CONTROL.md \"Healthy robots that let go\"; None: off)")
    takeoff_slack_m: float = Field(0.35, ge=0, description="take-off this far below the taut-cable altitude")
    takeoff: TakeoffControl = TakeoffControl()
    delivery: DeliveryControl = DeliveryControl()

    @model_validator(mode="after")
    def _paper_has_no_additions(self):
        if self.type == "dissipative_paper" and "additions" in self.model_fields_set:
            raise ValueError("controller.additions: dissipative_paper is the paper's law without additions; "
                             "switch additions with type dissipative")
        if self.fall_release_thrust_share is not None and self.fall_release_speed_m_s is None:
            raise ValueError("fall_release_thrust_share needs fall_release_speed_m_s (it only keeps a cable "
                             "that descent would release)")
        return self
