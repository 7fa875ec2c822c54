"""Conformance with real clients against `swarmlift sitl` (a subprocess, UDP on 127.0.0.1):

- MAVSDK 4.x, unmodified (vehicle 1, offboard port): discovers a PX4 autopilot, reads position,
  attitude, armed, flight mode, landed state; sets MIS_TAKEOFF_ALT, arms, takes off, flies one
  leg with set_acceleration_ned (a PD loop on its own telemetry) and one with
  set_position_velocity_acceleration_ned, stops offboard into HOLD, lands, disarms, releases the
  gripper (the sensor port then reports the cable unhooked).
- pymavlink's mavutil (vehicle 2): the same flight with raw messages, checking every COMMAND_ACK.
- A ground-station listener on the GCS port sees both vehicles' heartbeats and positions.
- Without a world (fast): the PX4 UDP port scheme and peer learning with raw sockets, and
  mavutil's signing against a signed endpoint.
Both flights run at once (threads) to bound the wall time; the world runs as fast as it can
up to --speed 2. Tolerances are stated where they are checked.
"""
from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time
import traceback
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from protocol.messages import SensorFrame
from protocol import frames
from sitl_process import running_sitl, wait_for
from sim.mavlink.endpoint import VehicleEndpoint
from sim.mavlink.transport import UdpTransport, px4_sitl_ports
from test_mavlink_endpoint import HOME as HOME_CFG, FakeBank

pytestmark = pytest.mark.timeout(240)
ROOT = Path(__file__).resolve().parent.parent
BASE = 20000 + (os.getpid() % 1500) * 10
START = {1: (1.0, -0.5, 0.0), 2: (-1.0, 0.5, 0.0)}
HOME = (47.397742, 8.545594, 488.0)
MISSION = f"""
name: conformance
seed: 11
physics_rate_hz: 250          # the lowest rates the schema allows: halves the CPU per sim second
autopilot_rate_hz: 125
home: {{lat_deg: {HOME[0]}, lon_deg: {HOME[1]}, alt_m: {HOME[2]}}}
world: {{wind: {{speed_m_s: 0.0, turbulence: none}}}}
payload: {{mass_kg: 0.5, size_m: [0.2, 0.2, 0.1]}}
robots:
  list:
    - {{start_m: [{START[1][0]}, {START[1][1]}, 0.0], attached: true, cable_length_m: 2.02}}
    - {{start_m: [{START[2][0]}, {START[2][1]}, 0.0], attached: false}}
"""
LEG_M = 1.0            # commanded leg length
LEG_TOL_M = 0.25       # acceptance: final position within this of the target




class _Listener(threading.Thread):
    """Collects datagrams on a UDP port (GCS or sensor port)."""

    def __init__(self, port, parse):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.parse, self.items, self.stop = parse, [], False

    def run(self):
        while not self.stop:
            try:
                data, _ = self.sock.recvfrom(65535)
            except OSError:
                continue
            try:
                self.items += self.parse(data)
            except Exception:
                pass

    def close(self):
        self.stop = True
        self.join(2)
        self.sock.close()


def _mavlink_parser():
    mav = M.MAVLink(None, 250, 190)
    mav.robust_parsing = True
    return lambda data: [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    path = tmp_path_factory.mktemp("sitl") / "conformance.yaml"
    path.write_text(MISSION)
    gcs = _Listener(BASE + 10, _mavlink_parser())
    sensors = _Listener(BASE + 1000, lambda d: [SensorFrame.from_json(d)])
    gcs.start()
    sensors.start()
    try:
        with running_sitl(path, BASE, speed=2, start_timeout_s=90) as (proc, lines):
            yield {"proc": proc, "lines": lines, "gcs": gcs, "sensors": sensors}
    finally:
        gcs.close()
        sensors.close()


def _mavsdk_flight(port, res):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.gripper import Gripper, GripperResult
    from mavsdk.plugins.offboard import AccelerationNed, Offboard, PositionNedYaw, VelocityNedYaw
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpin://127.0.0.1:{port}")
    s = m.first_autopilot(30.0)
    res["discovered"] = s is not None
    from mavsdk import Autopilot
    res["autopilot"], res["sysid"] = Autopilot(s.autopilot_type()).name, s.get_system_id()
    tel, act, off, grip = Telemetry(s), Action(s), Offboard(s), Gripper(s)
    res["armable"] = bool(wait_for(lambda: tel.health().is_armable, 30))
    pos, att = tel.position(), tel.attitude_euler()
    res["start"] = dict(lat=pos.latitude_deg, lon=pos.longitude_deg, rel_alt=pos.relative_altitude_m,
                        yaw=att.yaw_deg, roll=att.roll_deg, armed=tel.armed(), mode=tel.flight_mode().name,
                        landed=tel.landed_state().name)
    from mavsdk.plugins.param import Param
    act.set_takeoff_altitude(1.5)
    res["takeoff_alt"] = act.get_takeoff_altitude()
    prm = Param(s)
    prm.set_param_float("MPC_LAND_SPEED", 1.5)          # PX4 param through MAVSDK's param plugin
    res["land_speed"] = prm.get_param_float("MPC_LAND_SPEED")
    act.arm()
    res["armed"] = bool(wait_for(tel.armed, 10))
    act.takeoff()
    res["climbed"] = bool(wait_for(lambda: tel.position().relative_altitude_m > 1.2 and tel.in_air(), 60))
    res["hold_after_takeoff"] = bool(wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 60))
    p0 = tel.position_velocity_ned().position
    res["p0"] = (p0.north_m, p0.east_m, p0.down_m)
    target = (p0.north_m + LEG_M, p0.east_m, p0.down_m)

    def pv():
        x = tel.position_velocity_ned()
        return (x.position.north_m, x.position.east_m, x.position.down_m), (
            x.velocity.north_m_s, x.velocity.east_m_s, x.velocity.down_m_s)

    # leg 1: acceleration setpoints from a PD loop on MAVSDK's own telemetry
    off.set_acceleration_ned(AccelerationNed(0.0, 0.0, 0.0))
    time.sleep(0.5)                  # MAVSDK now streams it at 20 Hz; the autopilot wants >= 2 Hz first
    off.start()
    res["offboard_mode"] = bool(wait_for(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 10))
    settled_since, deadline = None, time.monotonic() + 60
    while time.monotonic() < deadline:
        p, v = pv()
        a = [max(-2.5, min(2.5, 2.0 * (t - x) - 2.6 * vx)) for t, x, vx in zip(target, p, v)]
        off.set_acceleration_ned(AccelerationNed(*a))
        err = math.dist(p, target)
        settled_since = (settled_since or time.monotonic()) if err < 0.1 and math.hypot(*v) < 0.15 else None
        if settled_since and time.monotonic() - settled_since > 0.3:
            break
        time.sleep(0.02)
    res["leg1_target"], res["leg1_end"] = target, pv()[0]
    # leg 2: position + velocity + acceleration setpoint 1 m east
    target2 = (target[0], target[1] + LEG_M, target[2])
    off.set_position_velocity_acceleration_ned(PositionNedYaw(*target2, 0.0), VelocityNedYaw(0.0, 0.0, 0.0, 0.0),
                                               AccelerationNed(0.0, 0.0, 0.0))
    wait_for(lambda: math.dist(pv()[0], target2) < 0.15 and math.hypot(*pv()[1]) < 0.2, 60)
    res["leg2_target"], res["leg2_end"] = target2, pv()[0]
    off.stop()
    res["hold_after_offboard"] = bool(wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 10))
    act.land()
    res["landing_seen"] = bool(wait_for(lambda: tel.flight_mode() == FlightMode.LAND, 10))
    res["landed"] = bool(wait_for(lambda: tel.landed_state() == LandedState.ON_GROUND, 90))
    try:
        act.disarm()
    except Exception as err:         # already auto-disarmed (COM_DISARM_LAND) is fine too
        res["disarm_error"] = str(err)
    res["disarmed"] = bool(wait_for(lambda: not tel.armed(), 30))
    results = []
    grip.release_async(1, lambda r, _ud: results.append(r))
    wait_for(lambda: GripperResult.SUCCESS in results, 20)
    res["gripper_results"] = [r.name for r in results]
    res["released_t"] = time.monotonic()
    m.destroy() if hasattr(m, "destroy") else None


def _pymavlink_flight(port, res):
    from pymavlink import mavutil
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=246, source_component=190)
    hb = c.wait_heartbeat(timeout=30)
    res["hb"] = (hb.get_srcSystem(), hb.autopilot, hb.type) if hb else None
    sysid = hb.get_srcSystem()

    keep = {"target": None, "sent": 0.0}     # offboard setpoint kept streaming while waiting

    def pump():
        if keep["target"] is not None and time.monotonic() - keep["sent"] >= 0.05:
            c.mav.set_position_target_local_ned_send(0, sysid, 1, M.MAV_FRAME_LOCAL_NED, 3576, *keep["target"],
                                                     0, 0, 0, 0, 0, 0, 0, 0)
            keep["sent"] = time.monotonic()

    def recv(mtype, cond=lambda m: True, timeout=30):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            pump()
            m = c.recv_match(type=mtype, blocking=True, timeout=0.05)
            if m is not None and m.get_srcSystem() == sysid and cond(m):
                return m
        return None

    def command(cmd, *p, want=None):
        """As MAVLink's command protocol (and MAVSDK, QGC) does: resend with the next
        confirmation number when no ack came within 5 s, up to 3 times."""
        p = list(p) + [0.0] * (7 - len(p))
        for confirmation in range(3):
            c.mav.command_long_send(sysid, 1, cmd, confirmation, *p)
            ack = recv("COMMAND_ACK", lambda a: a.command == cmd and (want is None or a.result in want), 5)
            if ack is not None:
                return ack.result
        return None

    c.mav.param_set_send(sysid, 1, b"MIS_TAKEOFF_ALT", 1.5, M.MAV_PARAM_TYPE_REAL32)
    pvl = recv("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    res["param"] = None if pvl is None else (pvl.param_value, pvl.param_type)
    c.mav.param_set_send(sysid, 1, b"MPC_LAND_SPEED", 1.5, M.MAV_PARAM_TYPE_REAL32)     # quicker landing
    recv("PARAM_VALUE", lambda m: m.param_id == "MPC_LAND_SPEED")
    res["unknown"] = command(31000)
    acks = res["acks"] = {}
    wait_for(lambda: (recv("SYS_STATUS", timeout=2).onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK), 30, 0)
    acks["arm"] = command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    acks["takeoff"] = command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
    lp = recv("LOCAL_POSITION_NED", lambda m: m.z < -1.2, 60)
    res["climbed"] = lp is not None
    recv("HEARTBEAT", lambda m: m.custom_mode == (4 << 16) | (3 << 24), 60)     # AUTO.LOITER: takeoff done
    lp = recv("LOCAL_POSITION_NED")
    target = (lp.x, lp.y + LEG_M, lp.z)
    res["target"] = target

    def stream(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pump()
            time.sleep(0.01)
    keep["target"] = target      # the stream runs on while acks and heartbeats are awaited
    stream(1.0)
    acks["offboard"] = command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    res["offboard_denied"] = 0
    if acks["offboard"] == M.MAV_RESULT_DENIED:
        # the stream is judged on the setpoints' arrival (>= 2 Hz, the last one recent): this client
        # thread shares the process with the MAVSDK flight, and one full-suite run saw it stall past
        # 0.5 s; as a ground station would, stream on and ask once more
        res["offboard_denied"] = 1
        stream(1.0)
        acks["offboard"] = command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    res["offboard_hb"] = recv("HEARTBEAT", lambda m: m.custom_mode == 6 << 16, 10) is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        stream(0.25)
        lp = recv("LOCAL_POSITION_NED")
        if math.dist((lp.x, lp.y, lp.z), target) < 0.15 and math.hypot(lp.vx, lp.vy, lp.vz) < 0.2:
            break
    res["end"] = (lp.x, lp.y, lp.z)
    acks["hold"] = command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
    keep["target"] = None
    acks["land"] = command(M.MAV_CMD_NAV_LAND)
    es = recv("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND, 90)
    res["landed"] = es is not None
    acks["disarm"] = command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    c.mav.command_long_send(sysid, 1, M.MAV_CMD_DO_GRIPPER, 0, 1, M.GRIPPER_ACTION_RELEASE, 0, 0, 0, 0, 0)
    first = recv("COMMAND_ACK", lambda a: a.command == M.MAV_CMD_DO_GRIPPER, 10)
    final = recv("COMMAND_ACK", lambda a: a.command == M.MAV_CMD_DO_GRIPPER and a.result != 5, 10)
    res["gripper"] = [None if a is None else a.result for a in (first, final)]
    c.close()


@pytest.fixture(scope="module")
def flights(sitl):
    out = {"mavsdk": {}, "pymavlink": {}}

    def guard(fn, port, res):
        try:
            fn(port, res)
        except Exception:
            res["error"] = traceback.format_exc()
    threads = [threading.Thread(target=guard, args=(_mavsdk_flight, BASE, out["mavsdk"]), daemon=True),
               threading.Thread(target=guard, args=(_pymavlink_flight, BASE + 1, out["pymavlink"]), daemon=True)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(200)
    print({k: {n: v for n, v in r.items() if n != "error"} for k, r in out.items()})
    return out


def test_mavsdk_flies_the_vehicle_as_a_px4_autopilot(flights):
    r = flights["mavsdk"]
    assert "error" not in r, r.get("error")
    assert r["discovered"] and r["sysid"] == 1 and "PX4" in r["autopilot"].upper()
    lat, lon, _ = frames.enu_to_geodetic(START[1], *HOME)
    st = r["start"]
    assert abs(st["lat"] - lat) < 2e-6 and abs(st["lon"] - lon) < 3e-6 and abs(st["rel_alt"]) < 0.3
    assert not st["armed"] and st["landed"] == "ON_GROUND" and st["mode"] == "MANUAL" and abs(st["roll"]) < 2.0
    assert abs(st["yaw"] - 90.0) < 5.0                        # starts facing east (ENU yaw 0)
    assert r["armable"] and r["takeoff_alt"] == pytest.approx(1.5) and r["land_speed"] == pytest.approx(1.5)
    assert r["armed"] and r["climbed"] and r["hold_after_takeoff"] and r["offboard_mode"]
    assert -r["p0"][2] == pytest.approx(1.5, abs=0.3)
    assert math.dist(r["leg1_end"], r["leg1_target"]) < LEG_TOL_M, (r["leg1_end"], r["leg1_target"])
    assert math.dist(r["leg2_end"], r["leg2_target"]) < LEG_TOL_M, (r["leg2_end"], r["leg2_target"])
    assert r["hold_after_offboard"] and r["landing_seen"] and r["landed"] and r["disarmed"]
    # DO_GRIPPER acks IN_PROGRESS then ACCEPTED; MAVSDK reports the first as UNKNOWN, the second as SUCCESS
    assert r["gripper_results"] == ["UNKNOWN", "SUCCESS"]


def test_pymavlink_raw_flight_gets_px4_acks(flights):
    r = flights["pymavlink"]
    assert "error" not in r, r.get("error")
    assert r["hb"] == (2, M.MAV_AUTOPILOT_PX4, M.MAV_TYPE_QUADROTOR)
    assert r["param"] == (1.5, M.MAV_PARAM_TYPE_REAL32) and r["unknown"] == M.MAV_RESULT_UNSUPPORTED
    assert r["acks"] == {k: 0 for k in ("arm", "takeoff", "offboard", "hold", "land", "disarm")}
    assert r["offboard_denied"] <= 1             # a stalled client stream may be refused once, not twice
    assert r["climbed"] and r["offboard_hb"] and r["landed"]
    assert math.dist(r["end"], r["target"]) < LEG_TOL_M, (r["end"], r["target"])
    assert r["gripper"] == [M.MAV_RESULT_IN_PROGRESS, M.MAV_RESULT_ACCEPTED]


def test_gcs_listener_sees_every_vehicle(sitl, flights):
    msgs = list(sitl["gcs"].items)
    for k in (1, 2):
        hbs = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == k]
        gps = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == k
               and m.time_boot_ms >= 500]                                     # after the estimator's start
        assert len(hbs) >= 5 and all(h.autopilot == M.MAV_AUTOPILOT_PX4 for h in hbs), k
        lat, lon, _ = frames.enu_to_geodetic(START[k], *HOME)
        assert abs(gps[0].lat - lat * 1e7) < 30 and abs(gps[0].lon - lon * 1e7) < 40, k
        assert max(g.relative_alt for g in gps) > 1200, k                     # it flew (mm above home)
        assert any(h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for h in hbs), k


def test_sensor_port_streams_frames_and_shows_the_release(sitl, flights):
    wait_for(lambda: (f := sitl["sensors"].items[-1]).tension is not None and not f.tension.attached, 10)
    frames_ = list(sitl["sensors"].items)
    assert len(frames_) > 100
    attached = [f.tension.attached for f in frames_ if f.tension is not None]
    assert attached[0] is True and attached[-1] is False                     # the MAVSDK gripper release
    assert frames_[-1].t_s > frames_[0].t_s


def test_sitl_stops_cleanly_on_sigterm(sitl, flights):
    proc = sitl["proc"]
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0
    time.sleep(0.2)
    assert any("stopped (SIGTERM)" in line for line in sitl["lines"]), sitl["lines"][-5:]
    for port in (BASE + 40, BASE + 41, BASE + 4030):                           # its sockets are closed
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        s.close()


# --- UDP endpoint with real clients, no world (fast) ---------------------------------------

def test_udp_transport_px4_scheme_and_peer_learning():
    base = 30000 + (int(time.time() * 1000) % 5000) * 2
    ports = px4_sitl_ports(0, base)
    api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api.bind(("127.0.0.1", ports.offboard_remote))
    api.settimeout(0.5)
    bank = FakeBank()
    tr = UdpTransport(ports.offboard_local, ports.offboard_remote, name="offboard")
    ep = VehicleEndpoint(0, bank, tr, HOME_CFG)
    try:
        ep.update(0.0)
        data, addr = api.recvfrom(65535)
        assert addr == ("127.0.0.1", ports.offboard_local)
        mav = M.MAVLink(None, 245, 190)
        mav.robust_parsing = True
        msgs = mav.parse_buffer(data)
        assert msgs[0].get_type() == "HEARTBEAT" and msgs[0].autopilot == M.MAV_AUTOPILOT_PX4
        # a client on another port talks first: the vehicle learns it and answers there
        cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        cli.bind(("127.0.0.1", 0))
        cli.settimeout(0.5)
        cmd = mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
        cli.sendto(cmd, ("127.0.0.1", ports.offboard_local))
        time.sleep(0.05)
        ep.update(0.004)
        got = []
        deadline = time.time() + 1.0
        while time.time() < deadline and not any(m.get_type() == "COMMAND_ACK" for m in got):
            got += mav.parse_buffer(cli.recvfrom(65535)[0]) or []
        ack = [m for m in got if m.get_type() == "COMMAND_ACK"][0]
        assert ack.command == M.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == 0 and bank.armed[0]
        assert tr.peer == cli.getsockname()
        cli.close()
    finally:
        ep.close()
        api.close()


def test_mavutil_signing_client_over_udp():
    """pymavlink's mavutil with setup_signing talks to a signed vehicle over UDP; the same client
    unsigned is refused."""
    from pymavlink import mavutil
    key = bytes(range(100, 132))
    bank = FakeBank()
    tr = UdpTransport(0, 9, name="offboard")
    ep = VehicleEndpoint(0, bank, tr, HOME_CFG, signing_key=key)
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{tr.local_port}", source_system=245, source_component=190)
    try:
        t = [0.0]

        def pump(seconds):
            end = time.time() + seconds
            while time.time() < end:
                ep.update(t[0])
                t[0] += 0.004
                time.sleep(0.002)

        def ack_result(timeout=1.0):
            end = time.time() + timeout
            while time.time() < end:
                pump(0.02)
                m = c.recv_match(type="COMMAND_ACK", blocking=False)
                if m is not None:
                    return m.result
            return None

        c.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)   # unsigned
        assert ack_result(0.5) is None and not bank.armed[0] and ep.stats.rx_bad_signature == 1
        c.setup_signing(key, sign_outgoing=True)
        c.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert ack_result() == 0 and bank.armed[0]
        hb, end = None, time.time() + 3.0
        while hb is None and time.time() < end:
            pump(0.05)
            hb = c.recv_match(type="HEARTBEAT", blocking=False)
        # telemetry is signed; the client accepts it once the vehicle has adopted the client's
        # (newer, wall-clock) signing timestamp from the signed command
        assert hb is not None and hb._signed
    finally:
        c.close()
        ep.close()
