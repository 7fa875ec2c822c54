"""Mission schema (pydantic). Documented for users in `mission/README.md`.

All positions are in the mission's local frame, ENU metres relative to home
(x east, y north, z up; see `protocol.frames`). Robots are numbered from 1 in the file
(`robot: 2` is the second entry of `robots.list`); MAVLink system id = robot number.
"""
from __future__ import annotations

import json

from typing import Annotated, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, StrictBool, field_validator, model_validator

from protocol.link_model import GilbertElliott, LinkParams

from mission.schema_base import OffWord, Vec2, Vec3, _Strict
from mission.schema_controller import (  # noqa: F401  (re-exported: the controller section)
    HANDOVER_MAX_RISE_M, Controller, ControllerAdditions, ControllerGains, DeliveryControl, FormationBaselineGains,
    LeaderBaselineGains, TakeoffControl)


MIN_START_SEPARATION_M = 0.5     # robot centres closer than this at start overlap (650 mm class airframes)
RATE_RATIO_TOL = 1e-9
MAX_COORD_M = 100_000.0          # positions within 100 km of home (MAVLink float32 local positions keep ~1 cm)
MIN_HOME_ALT_M, MAX_HOME_ALT_M = -500.0, 9000.0     # AMSL: the Dead Sea shore .. above Everest
MAX_EPOCH_UNIX_S = 4_102_444_800.0                 # 2100-01-01: GNSS time fits SYSTEM_TIME comfortably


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
    failure: Annotated[Literal["wrong", "stuck", "off"], OffWord] = "wrong"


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

    def resolved_json(self) -> str:
        """The mission as JSON that parses back to the same robots: each list entry is written
        with the defaults merged in (robot(k)). A plain dump writes every unset field of an
        entry as an explicit value (link_model: null), which, parsed back, overrides the
        defaults (a lossy default link became a perfect one)."""
        data = self.model_dump(mode="json", by_alias=True)
        if self.robots.items:
            data["robots"]["list"] = [self.robot(k).model_dump(mode="json", by_alias=True)
                                      for k in range(1, len(self.robots.items) + 1)]
        return json.dumps(data, indent=2)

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
