"""VehicleEndpoint unit tests against a small fake AutopilotBank (the bank contract in
docs/ARCHITECTURE.md), driven in lockstep through a MemoryTransport with a pymavlink peer."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from protocol import frames
from mission.schema import Home
from sim.autopilot.api import (PX4_CUSTOM_MODE, CommandResult, FlightMode, LandedState,
                               VehicleEstimate)
from sim.mavlink.endpoint import VehicleEndpoint
GRIPPER_ACTUATION_S = 0.2                 # FakeParams' PD_GRIPPER_TO
from protocol.constants import SIM_GNSS_EPOCH_UNIX_S as GNSS_EPOCH_UNIX_S, STANDARD_GRAVITY_M_S2
from protocol.transport import MemoryTransport
from sim.mavlink.transport import check_port_plan, px4_sitl_ports

M = mavlink
HOME = Home(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)


class FakeParams:
    DEFS = {"MIS_TAKEOFF_ALT": (2.5, 0.0, 1000.0, False), "COM_OF_LOSS_T": (1.0, 0.0, 60.0, False),
            "COM_OBL_RC_ACT": (0, 0, 7, True), "MAV_SYS_ID": (1, 1, 250, True),
            "SYS_FAILURE_EN": (0, 0, 1, True), "PD_GRIPPER_TO": (0.2, 0.0, 60.0, False)}

    class _Info:
        def __init__(self, is_int):
            self.is_int = is_int

    def __init__(self):
        self.values = {k: float(v[0]) for k, v in self.DEFS.items()}

    def names(self):
        return list(self.DEFS)

    def get(self, name):
        return self.values[name]

    def info(self, name):
        return self._Info(self.DEFS[name][3])

    def set(self, name, value):
        _, lo, hi, _ = self.DEFS[name]
        if not (math.isfinite(value) and lo <= value <= hi):
            return False
        self.values[name] = float(value)
        return True


class _EstimateArrays:
    """The bank's batched estimate arrays (`AutopilotBank.est`): views of FakeBank's own arrays,
    so tests set a vehicle's state with e.g. `bank.pos[0] = ...`."""

    def __init__(self, bank):
        self._bank = bank

    pos_m = property(lambda s: s._bank.pos)
    vel_m_s = property(lambda s: s._bank.vel)
    acc_m_s2 = property(lambda s: s._bank.acc)
    quat_wxyz = property(lambda s: s._bank.quat)
    rates_rad_s = property(lambda s: s._bank.rates)


class FakeNav:
    """Records what the mission protocol stores (`sim.mavlink.mission_protocol.MissionStore`)."""

    def __init__(self):
        self.items, self.fence, self.rally, self.current, self.reached = [], None, [], 0, []

    count = property(lambda self: len(self.items))
    mission_state = property(lambda self: 2 if self.items else 1)

    def set_mission(self, items, current=0):
        self.items, self.current = list(items), current

    def set_fence(self, fence):
        self.fence = fence

    def set_rally(self, points_m):
        self.rally = list(points_m)

    def set_current(self, seq):
        if not 0 <= seq < len(self.items):
            return False
        self.current = seq
        return True

    def pop_reached(self):
        out, self.reached = self.reached, []
        return out


class FakeBank:
    """Records calls; a vehicle that arms, switches modes and reports a settable estimate
    (the endpoint's bank contract, `sim.mavlink.endpoint.EndpointBank`)."""

    def __init__(self, n=1):
        self.n = n
        self.params = [FakeParams() for _ in range(n)]
        self.armed = np.zeros(n, bool)
        self.mode = np.full(n, FlightMode.MANUAL)
        self.landed_state = np.full(n, LandedState.ON_GROUND)
        self.failsafe = np.zeros(n, bool)
        self.estimate_valid = True
        self.calls: list[tuple] = []
        self.setpoints: list[tuple] = []
        self.attitudes: list[tuple] = []
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.acc = np.zeros((n, 3))
        self.quat = np.tile([1.0, 0, 0, 0], (n, 1))
        self.rates = np.zeros((n, 3))
        self.est = _EstimateArrays(self)
        self.status_text: list[list[tuple[int, str]]] = [[] for _ in range(n)]
        self.navs = [FakeNav() for _ in range(n)]

    def nav(self, i):
        return self.navs[i]

    def armable(self, i):
        return not self.failsafe[i] and bool(np.all(np.isfinite(self.pos[i])))

    def pop_status_text(self, i):
        out, self.status_text[i] = self.status_text[i], []
        return out

    def arm(self, i, force=False):
        self.calls.append(("arm", i, force))
        self.armed[i] = True
        return CommandResult.ACCEPTED

    def disarm(self, i, force=False):
        self.calls.append(("disarm", i, force))
        if self.landed_state[i] != LandedState.ON_GROUND and not force:
            return CommandResult.DENIED
        self.armed[i] = False
        return CommandResult.ACCEPTED

    def takeoff(self, i, altitude_m):
        self.calls.append(("takeoff", i, altitude_m))
        if not self.armed[i]:
            return CommandResult.DENIED
        self.mode[i] = FlightMode.TAKEOFF
        return CommandResult.ACCEPTED

    def land(self, i):
        self.calls.append(("land", i))
        self.mode[i] = FlightMode.LAND
        return CommandResult.ACCEPTED

    def hold(self, i):
        self.calls.append(("hold", i))
        self.mode[i] = FlightMode.LOITER
        return CommandResult.ACCEPTED

    def set_mode(self, i, mode):
        self.calls.append(("set_mode", i, mode))
        if mode == FlightMode.OFFBOARD and not self.setpoints:
            return CommandResult.DENIED
        self.mode[i] = mode
        return CommandResult.ACCEPTED

    def set_offboard_setpoint(self, i, sp, t_s):
        self.setpoints.append((i, sp, t_s))

    def set_offboard_attitude(self, i, sp, t_s):
        self.attitudes.append((i, sp, t_s))
        return CommandResult.ACCEPTED

    def set_manual_control(self, i, x, y, z, r, t_s):
        self.calls.append(("manual_control", i, x, y, z, r))
        return CommandResult.ACCEPTED

    def reposition(self, i, target_m, yaw_rad=math.nan, speed_m_s=math.nan):
        self.calls.append(("reposition", i, tuple(target_m), yaw_rad, speed_m_s))
        return CommandResult.ACCEPTED

    def orbit(self, i, radius_m, velocity_m_s, yaw_behaviour, center_m, alt_m):
        self.calls.append(("orbit", i, radius_m, velocity_m_s, yaw_behaviour, tuple(center_m), alt_m))
        return CommandResult.ACCEPTED

    def change_speed(self, i, speed_type, speed_m_s):
        self.calls.append(("change_speed", i, speed_type, speed_m_s))
        return CommandResult.ACCEPTED

    def estimate(self, i):
        return VehicleEstimate(t_s=0.0, position_m=self.pos[i].copy(), velocity_m_s=self.vel[i].copy(),
                               acceleration_m_s2=self.acc[i].copy(), quaternion_wxyz=self.quat[i].copy(),
                               body_rates_rad_s=self.rates[i].copy(), armed=bool(self.armed[i]),
                               mode=FlightMode(int(self.mode[i])), landed_state=LandedState(int(self.landed_state[i])),
                               thrust_setpoint=0.4, failsafe=bool(self.failsafe[i]))


class Peer:
    """A pymavlink GCS/companion (sysid 245) on the other end of a memory pipe."""

    def __init__(self, transport, key=None, sysid=245):
        self.tr = transport
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=190)
        self.mav.robust_parsing = True
        if key:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = 1
        self.rx: list = []

    def write(self, b):
        self.tr.write(b)

    def poll(self):
        msgs = [m for m in (self.mav.parse_buffer(self.tr.read()) or []) if m.get_type() != "BAD_DATA"]
        self.rx += msgs
        return msgs

    def of(self, mtype):
        return [m for m in self.rx if m.get_type() == mtype]

    def command(self, cmd, *p, target=1, comp=1):
        p = list(p) + [0.0] * (7 - len(p))
        self.mav.command_long_send(target, comp, cmd, 0, *p)


def make(n=1, index=0, **kw):
    bank = FakeBank(n)
    veh, peer_end = MemoryTransport.pair()
    grips = []
    ep = VehicleEndpoint(index, bank, veh, HOME, gripper=lambda i, rel: grips.append((i, rel)), **kw)
    return bank, ep, Peer(peer_end, key=kw.get("signing_key")), grips


def run(ep, peer, t0, dur, dt=0.004):
    t = t0
    for _ in range(int(round(dur / dt))):
        ep.update(t)
        peer.poll()
        t += dt
    return t


def acks(peer, cmd):
    return [(a.result, a.progress) for a in peer.of("COMMAND_ACK") if a.command == cmd]


def test_heartbeat_fields_and_px4_modes():
    bank, ep, peer, _ = make(n=3, index=2)
    run(ep, peer, 0.0, 0.01)
    hb = peer.of("HEARTBEAT")[0]
    assert hb.get_srcSystem() == 3 and hb.get_srcComponent() == 1
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY and hb.custom_mode == 1 << 16
    for mode, word in [(FlightMode.OFFBOARD, 6 << 16), (FlightMode.LOITER, (4 << 16) | (3 << 24)),
                       (FlightMode.TAKEOFF, (4 << 16) | (2 << 24)), (FlightMode.LAND, (4 << 16) | (6 << 24))]:
        assert PX4_CUSTOM_MODE[mode] == word
    bank.armed[2], bank.mode[2] = True, FlightMode.OFFBOARD
    t = run(ep, peer, 0.01, 1.0)
    hb = peer.of("HEARTBEAT")[-1]
    assert hb.custom_mode == 6 << 16 and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_ACTIVE
    bank.failsafe[2] = True
    run(ep, peer, t, 1.0)
    assert peer.of("HEARTBEAT")[-1].system_status == M.MAV_STATE_CRITICAL
    assert any(b"Failsafe" in s.text.encode() if isinstance(s.text, str) else b"Failsafe" in s.text
               for s in peer.of("STATUSTEXT"))


def test_default_rates_and_set_message_interval():
    bank, ep, peer, _ = make()
    t = run(ep, peer, 0.0, 2.0)
    count = lambda name: len(peer.of(name))
    assert count("HEARTBEAT") == 2
    assert count("LOCAL_POSITION_NED") == 100 and count("ATTITUDE_QUATERNION") == 100   # 50 Hz
    assert count("HIGHRES_IMU") == 100 and count("GLOBAL_POSITION_INT") == 100
    for name in ("SYS_STATUS", "EXTENDED_SYS_STATE", "SYSTEM_TIME", "GPS_RAW_INT", "HOME_POSITION",
                 "BATTERY_STATUS", "VFR_HUD"):
        assert count(name) >= 1, name
    peer.rx.clear()
    peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100000)   # 10 Hz
    peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, -1)              # off
    peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)                                    # unknown id
    t = run(ep, peer, t, 1.0)
    assert acks(peer, M.MAV_CMD_SET_MESSAGE_INTERVAL) == [(0, 0), (0, 0), (CommandResult.DENIED, 0)]
    assert 10 <= count("LOCAL_POSITION_NED") <= 11 and count("HIGHRES_IMU") == 0
    peer.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    peer.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, 0)               # default
    peer.rx.clear()
    run(ep, peer, t, 1.0)
    assert peer.of("MESSAGE_INTERVAL")[0].interval_us == 100000
    assert 49 <= count("HIGHRES_IMU") <= 51


def test_constructor_rates_and_gcs_profile():
    bank = FakeBank()
    a, a_peer = MemoryTransport.pair()
    g, g_peer = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, [a, g], HOME, rates_hz={"LOCAL_POSITION_NED": 10, M.MAVLINK_MSG_ID_VFR_HUD: 0})
    onboard, gcs = Peer(a_peer), Peer(g_peer)
    for k in range(250):
        ep.update(k * 0.004)
        onboard.poll()
        gcs.poll()
    assert len(onboard.of("LOCAL_POSITION_NED")) == 10 and len(gcs.of("LOCAL_POSITION_NED")) == 10
    assert not onboard.of("VFR_HUD") and not gcs.of("HIGHRES_IMU")            # 0 Hz: off; normal profile: off
    assert len(onboard.of("ATTITUDE")) == 50 and len(gcs.of("ATTITUDE")) == 15
    with pytest.raises(ValueError, match="cannot stream"):
        VehicleEndpoint(0, bank, a, HOME, rates_hz={"NO_SUCH_MESSAGE": 5})


def test_position_attitude_imu_time_conversions():
    bank, ep, peer, _ = make()
    bank.pos[0], bank.vel[0] = [1.0, 2.0, 3.0], [0.5, -0.25, 1.0]
    yaw_enu = 0.3                                           # nose 0.3 rad north of east
    bank.quat[0] = [math.cos(yaw_enu / 2), 0, 0, math.sin(yaw_enu / 2)]
    run(ep, peer, 10.0, 0.01)
    lp = peer.of("LOCAL_POSITION_NED")[0]
    assert (lp.x, lp.y, lp.z) == pytest.approx((2.0, 1.0, -3.0)) and (lp.vx, lp.vy, lp.vz) == pytest.approx((-0.25, 0.5, -1.0))
    gp = peer.of("GLOBAL_POSITION_INT")[0]
    lat, lon, alt = frames.enu_to_geodetic([1.0, 2.0, 3.0], HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
    assert (gp.lat, gp.lon, gp.alt, gp.relative_alt) == (round(lat * 1e7), round(lon * 1e7), 491000, 3000)
    assert gp.hdg == round(math.degrees(math.pi / 2 - yaw_enu) * 100)
    att = peer.of("ATTITUDE")[0]
    assert att.yaw == pytest.approx(math.pi / 2 - yaw_enu, abs=1e-6) and abs(att.roll) < 1e-6
    q = peer.of("ATTITUDE_QUATERNION")[0]
    assert (q.q1, q.q2, q.q3, q.q4) == pytest.approx(tuple(frames.quat_enu_flu_to_ned_frd(bank.quat[0])), abs=1e-6)
    imu = peer.of("HIGHRES_IMU")[0]
    assert (imu.xacc, imu.yacc, imu.zacc) == pytest.approx((0.0, 0.0, -STANDARD_GRAVITY_M_S2), abs=1e-5)   # at rest: -g in FRD (PX4 CONSTANTS_ONE_G)
    st = peer.of("SYSTEM_TIME")[0]
    assert st.time_unix_usec == (GNSS_EPOCH_UNIX_S + 10) * 1_000_000 and st.time_boot_ms == 10000
    home = peer.of("HOME_POSITION")[0]
    assert (home.latitude, home.longitude, home.altitude) == (473_977_420, 85_455_940, 488_000)
    es = peer.of("EXTENDED_SYS_STATE")[0]
    assert (es.vtol_state, es.landed_state) == (M.MAV_VTOL_STATE_MC, M.MAV_LANDED_STATE_ON_GROUND)
    ss = peer.of("SYS_STATUS")[0]
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_GPS
    assert peer.of("GPS_RAW_INT")[0].fix_type >= 3


@pytest.mark.parametrize("q_enu, roll, pitch", [
    ((math.cos(0.1), math.sin(0.1), 0.0, 0.0), 0.2, 0.0),     # +0.2 rad about FLU x: left side up = right wing down
    ((math.cos(0.1), 0.0, math.sin(0.1), 0.0), 0.0, -0.2),    # +0.2 rad about FLU y (left): nose down
])
def test_attitude_signs_roll_pitch(q_enu, roll, pitch):
    bank, ep, peer, _ = make()
    bank.quat[0] = q_enu                                       # facing east
    bank.acc[0] = [0.0, 0.0, 0.0]
    run(ep, peer, 0.0, 0.004)
    att = peer.of("ATTITUDE")[0]
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((roll, pitch, math.pi / 2), abs=1e-5)
    imu = peer.of("HIGHRES_IMU")[0]        # specific force (up) seen in the tilted FRD body
    assert imu.yacc == pytest.approx(-STANDARD_GRAVITY_M_S2 * math.sin(roll), abs=1e-4)
    assert imu.xacc == pytest.approx(STANDARD_GRAVITY_M_S2 * math.sin(pitch), abs=1e-4)


def test_commands_acks_and_targets():
    bank, ep, peer, _ = make()
    peer.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)                 # disarmed: bank denies
    peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
    peer.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)                 # NaN -> MIS_TAKEOFF_ALT
    peer.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 5.0)  # AMSL
    peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, target=2)         # another system: ignored
    peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, comp=154)         # another component: ignored
    peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196, target=0)     # broadcast, forced
    peer.command(31010, 1, 2, 3)                                         # unknown command
    peer.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)                         # AUTO.LOITER
    peer.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 8)                         # AUTO.FOLLOW_TARGET: not here
    peer.command(M.MAV_CMD_NAV_LAND)
    run(ep, peer, 0.0, 0.02)
    assert acks(peer, M.MAV_CMD_NAV_TAKEOFF) == [(CommandResult.DENIED, 0), (0, 0), (0, 0)]
    assert [c for c in bank.calls if c[0] == "takeoff"] == [("takeoff", 0, None)] * 2 + [("takeoff", 0, 5.0)]
    assert [c for c in bank.calls if c[0] == "arm"] == [("arm", 0, False), ("arm", 0, True)]
    assert acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(0, 0), (0, 0)]
    assert acks(peer, 31010) == [(CommandResult.UNSUPPORTED, 0)]
    assert acks(peer, M.MAV_CMD_DO_SET_MODE) == [(0, 0), (CommandResult.UNSUPPORTED, 0)]
    assert acks(peer, M.MAV_CMD_NAV_LAND) == [(0, 0)] and bank.mode[0] == FlightMode.LAND
    ack = peer.of("COMMAND_ACK")[0]
    assert (ack.target_system, ack.target_component) == (245, 190)
    assert ep.stats.ignored_other_target == 2
    # COMMAND_INT takeoff relative altitude frame, and legacy SET_MODE
    peer.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_TAKEOFF, 0, 0,
                              0, 0, 0, math.nan, 0, 0, 7.5)
    peer.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16)   # OFFBOARD without setpoints
    run(ep, peer, 0.02, 0.02)
    assert bank.calls[-2] == ("takeoff", 0, 7.5)
    assert acks(peer, M.MAV_CMD_DO_SET_MODE)[-1] == (CommandResult.DENIED, 0)


def test_gripper_answers_as_px4_payload_deliverer():
    """PX4 v1.14 payload_deliverer: closed at start (grab -> ACCEPTED at once), IN_PROGRESS
    (progress 255) then ACCEPTED (progress 0) PD_GRIPPER_TO later, the same action again while
    moving TEMPORARILY_REJECTED, a different one CANCELs the first, a bad action DENIED."""
    bank, ep, peer, grips = make()
    G = M.MAV_CMD_DO_GRIPPER
    peer.command(G, 1, M.GRIPPER_ACTION_GRAB)                          # already closed
    t = run(ep, peer, 0.0, 0.02)
    assert acks(peer, G) == [(CommandResult.ACCEPTED, 0)] and grips == []
    peer.command(G, 1, M.GRIPPER_ACTION_RELEASE)
    t = run(ep, peer, t, 0.1)
    assert acks(peer, G)[1:] == [(CommandResult.IN_PROGRESS, 255)] and grips == []
    peer.command(G, 1, M.GRIPPER_ACTION_RELEASE)                       # retransmission while moving
    t = run(ep, peer, t, GRIPPER_ACTUATION_S)
    assert acks(peer, G)[2:] == [(CommandResult.TEMPORARILY_REJECTED, 0), (CommandResult.ACCEPTED, 0)]
    assert grips == [(0, True)]
    peer.command(G, 1, M.GRIPPER_ACTION_RELEASE)                       # already open: nothing moves
    t = run(ep, peer, t, 0.5)
    assert acks(peer, G)[4:] == [(CommandResult.ACCEPTED, 0)] and grips == [(0, True)]
    peer.command(G, 1, M.GRIPPER_ACTION_GRAB)
    t = run(ep, peer, t, 0.02)
    peer.command(G, 1, M.GRIPPER_ACTION_RELEASE)                       # changes its mind while closing
    t = run(ep, peer, t, 0.5)
    assert acks(peer, G)[5:] == [(CommandResult.IN_PROGRESS, 255), (CommandResult.CANCELLED, 0),
                                  (CommandResult.ACCEPTED, 0)]        # released already: nothing moves
    assert grips == [(0, True)]
    peer.command(G, 1, 7)
    run(ep, peer, t, 0.02)
    assert acks(peer, G)[-1] == (CommandResult.DENIED, 0)


def test_gripper_without_a_gripper_fails_as_px4():
    bank = FakeBank()
    a, b = MemoryTransport.pair()
    ep = VehicleEndpoint(0, bank, a, HOME)
    peer = Peer(b)
    peer.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE)
    run(ep, peer, 0.0, 0.02)
    assert acks(peer, M.MAV_CMD_DO_GRIPPER) == [(CommandResult.FAILED, 0)]


def test_request_message_and_capabilities():
    bank, ep, peer, _ = make()
    peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    peer.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    peer.command(M.MAV_CMD_REQUEST_MESSAGE, 395)                        # COMPONENT_INFORMATION: not here
    peer.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    run(ep, peer, 5.0, 0.004)
    av = peer.of("AUTOPILOT_VERSION")
    assert len(av) == 2
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
        assert av[0].capabilities & bit
    assert av[0].flight_sw_version >> 24 == 1
    assert acks(peer, M.MAV_CMD_REQUEST_MESSAGE) == [(0, 0), (0, 0), (CommandResult.DENIED, 0)]
    assert len(peer.of("HOME_POSITION")) >= 2


def test_params_list_read_set_px4_encoding():
    bank, ep, peer, _ = make()
    peer.mav.param_request_list_send(1, 1)
    run(ep, peer, 0.0, 0.004)
    pv = peer.of("PARAM_VALUE")
    assert [p.param_id for p in pv] == bank.params[0].names() and {p.param_count for p in pv} == {len(FakeParams.DEFS)}
    by = {p.param_id: p for p in pv}
    assert by["MIS_TAKEOFF_ALT"].param_type == M.MAV_PARAM_TYPE_REAL32 and by["MIS_TAKEOFF_ALT"].param_value == 2.5
    assert by["MAV_SYS_ID"].param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", by["MAV_SYS_ID"].param_value))[0] == 1   # bytewise
    peer.rx.clear()
    peer.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, M.MAV_PARAM_TYPE_REAL32)
    peer.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 99.0, M.MAV_PARAM_TYPE_REAL32)      # > max 60
    peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 5))[0],
                            M.MAV_PARAM_TYPE_INT32)
    peer.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    peer.mav.param_request_read_send(1, 1, b"", 1)                       # by index
    run(ep, peer, 0.004, 0.004)
    pv = peer.of("PARAM_VALUE")
    assert [(p.param_id, p.param_index) for p in pv] == [("MIS_TAKEOFF_ALT", 0), ("COM_OF_LOSS_T", 1),
                                                         ("COM_OBL_RC_ACT", 2), ("COM_OF_LOSS_T", 1)]
    assert pv[0].param_value == 4.0 and bank.params[0].get("MIS_TAKEOFF_ALT") == 4.0
    assert pv[1].param_value == 1.0 and bank.params[0].get("COM_OF_LOSS_T") == 1.0       # refused: old value
    assert bank.params[0].get("COM_OBL_RC_ACT") == 5.0
    assert ep.params.refused_sets == 1 and len(peer.of("STATUSTEXT")) == 2


@pytest.mark.parametrize("mask, check", [
    (3135, lambda sp: np.allclose(sp.acceleration_m_s2, (2.0, 1.0, 0.5)) and np.all(np.isnan(sp.position_m))
     and np.all(np.isnan(sp.velocity_m_s)) and math.isnan(sp.yaw_rad)),
    (2048, lambda sp: np.allclose(sp.position_m, (20.0, 10.0, 5.0)) and np.allclose(sp.velocity_m_s, (0.2, 0.1, 0.3))
     and np.allclose(sp.acceleration_m_s2, (2.0, 1.0, 0.5)) and sp.yaw_rad == pytest.approx(math.pi / 2 - 0.1)),
    (3576, lambda sp: np.allclose(sp.position_m, (20.0, 10.0, 5.0)) and np.all(np.isnan(sp.acceleration_m_s2))),
    (3527, lambda sp: np.allclose(sp.velocity_m_s, (0.2, 0.1, 0.3)) and np.all(np.isnan(sp.position_m))),
    (1479, lambda sp: np.allclose(sp.velocity_m_s, (0.2, 0.1, 0.3)) and sp.yaw_rate_rad_s == pytest.approx(-0.7)),
])
def test_offboard_type_masks_convert_ned_to_enu(mask, check):
    bank, ep, peer, _ = make()
    peer.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 10.0, 20.0, -5.0,
                                                0.1, 0.2, -0.3, 1.0, 2.0, -0.5, 0.1, 0.7)
    run(ep, peer, 3.0, 0.004)
    assert len(bank.setpoints) == 1 and bank.setpoints[0][2] == 3.0
    assert check(bank.setpoints[0][1])


def test_offboard_rejects_nan_absurd_and_wrong_frame():
    bank, ep, peer, _ = make()
    nan = math.nan
    send = peer.mav.set_position_target_local_ned_send
    send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, nan, nan, nan, 0, 0)         # all enabled NaN
    send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, 500.0, 0, 0, 0, 0)           # |acc| > 100
    send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, 2e5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)             # |pos| > 1e5
    send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, math.inf, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    send(0, 1, 1, M.MAV_FRAME_BODY_NED, 3576, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)                # body position
    send(0, 1, 1, M.MAV_FRAME_GLOBAL_INT, 3527, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)              # frame
    send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 4095, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)               # nothing enabled
    send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135 | 512, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0)         # force
    send(0, 7, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0)               # other system
    send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, 1, nan, 1, 0, 0)             # partial NaN: ok
    run(ep, peer, 0.0, 0.004)
    assert ep.stats.setpoints_rejected == 8 and ep.stats.setpoints_accepted == 1
    assert ep.stats.ignored_other_target == 1
    sp = bank.setpoints[0][1]
    assert np.isnan(sp.acceleration_m_s2[0]) and sp.acceleration_m_s2[1] == 1.0


def test_offboard_body_frame_velocity_follows_heading():
    """MAVSDK's set_velocity_body: forward/right/down rotated by the current heading."""
    bank, ep, peer, _ = make()
    yaw_enu = 0.5                                               # nose 0.5 rad north of east
    bank.quat[0] = [math.cos(yaw_enu / 2), 0, 0, math.sin(yaw_enu / 2)]
    peer.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_BODY_NED, 1479, 0, 0, 0,
                                                2.0, 1.0, -0.5, 0, 0, 0, 0, 0.2)   # velocity + yaw rate
    run(ep, peer, 0.0, 0.004)
    sp = bank.setpoints[0][1]
    fwd = np.array([math.cos(yaw_enu), math.sin(yaw_enu)])     # ENU forward; right = (sin, -cos)
    right = np.array([math.sin(yaw_enu), -math.cos(yaw_enu)])
    assert np.allclose(sp.velocity_m_s[:2], 2.0 * fwd + 1.0 * right) and sp.velocity_m_s[2] == pytest.approx(0.5)
    assert np.all(np.isnan(sp.position_m)) and sp.yaw_rate_rad_s == pytest.approx(-0.2)


def test_timesync_answer():
    bank, ep, peer, _ = make()
    peer.mav.timesync_send(0, 123456789)
    peer.mav.timesync_send(55, 42)                                       # a reply, not a request
    run(ep, peer, 2.5, 0.004)
    ts = peer.of("TIMESYNC")
    assert [(m.tc1, m.ts1) for m in ts] == [(2_500_000_000, 123456789)]


def test_signing_refuses_unsigned_and_signs_telemetry():
    key = bytes(range(32))
    bank, ep, peer, _ = make(signing_key=key)
    t = run(ep, peer, 0.0, 0.01)
    assert peer.of("HEARTBEAT") and all(m._signed for m in peer.rx)        # verified with the key
    plain = Peer(peer.tr)                                                   # same pipe, no key
    plain.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    plain.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3135, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0)
    wrong = Peer(peer.tr, key=bytes(32))
    wrong.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    t = run(ep, peer, t, 0.01)
    assert not bank.armed[0] and not bank.setpoints and ep.stats.rx_bad_signature == 3
    peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    run(ep, peer, t, 0.01)
    assert bank.armed[0] and acks(peer, M.MAV_CMD_COMPONENT_ARM_DISARM) == [(0, 0)]
    with pytest.raises(ValueError, match="32 bytes"):
        make(signing_key=b"short")


def test_lockstep_bytes_are_deterministic():
    outs = []
    for _ in range(2):
        bank, ep, peer, _ = make()
        bank.pos[0] = [0.3, -0.2, 1.1]
        peer.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        peer.mav.timesync_send(0, 5)
        data = b""
        for k in range(300):
            ep.update(k * 0.004)
            data += peer.tr.read()
        outs.append(data)
    assert len(outs[0]) > 10000 and outs[0] == outs[1]


def test_port_plan_matches_px4_sitl():
    p = px4_sitl_ports(2)
    assert (p.offboard_remote, p.offboard_local, p.gcs_remote, p.gcs_local, p.sensor) == (14542, 14582, 14550, 18572, 15542)
    check_port_plan(10)
    with pytest.raises(ValueError, match="collides"):
        check_port_plan(11)                                                 # vehicle 11 -> 14550
    check_port_plan(30, gcs_port=14700)

