"""MAV_CMD_INJECT_FAILURE (SYS_FAILURE_EN) and MAV_CMD_DO_GRIPPER as PX4 v1.14 answers them, on
the simulated vehicles (sim/autopilot/failure_injection.py, sim/mavlink/gripper.py).

- the result table on fakes (no world): DENIED while SYS_FAILURE_EN = 0, UNSUPPORTED for the
  units and types PX4 does not handle, ACCEPTED otherwise, and what each does to the world;
- one lockstep flight driven by raw pymavlink over the robot's own MAVLink pipe: refused
  injections leave the vehicles unharmed; GNSS OFF / WRONG / STUCK change GPS_RAW_INT and the
  estimate as documented; the gripper opens the hook in a carry (tension -> 0 N) with PX4's acks;
  a motor OFF stops that rotor and the vehicle falls.
- MAVSDK's failure plugin against the UDP (sitl) swarm: refused before SYS_FAILURE_EN is set,
  then SUCCESS for a motor OFF that stops the rotor; its gripper plugin as against PX4.
"""
from __future__ import annotations

import math
import os
import struct
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mission.loader import parse_mission
from protocol.mav_enums import MavResult
from sim.autopilot.failure_injection import FailureInjector
from sim.swarm import SimulatedSwarm

HOME_ALT_M = 488.0
MISSION = {
    "name": "failure_injection", "seed": 5, "duration_s": 60.0,
    "physics_rate_hz": 250, "autopilot_rate_hz": 125,
    "home": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": HOME_ALT_M},
    "world": {"wind": {"speed_m_s": 0.0, "turbulence": "none"}},
    "payload": {"mass_kg": 0.5, "size_m": [0.2, 0.2, 0.1]},
    "robots": {"list": [{"start_m": [0.0, 0.0, 0.0], "attached": True, "cable_length_m": 1.5},
                        {"start_m": [4.0, 0.0, 0.0], "attached": False}]},
}
G = 9.80665


# --------------------------------------------------------------------------- result table (fakes)
class _Params:
    def __init__(self, enabled):
        self.v = {"SYS_FAILURE_EN": float(enabled)}

    def get(self, name):
        return self.v[name]


class _World:
    def __init__(self):
        self.calls = []

    def fail_motor(self, i, motor, by):
        self.calls.append(("fail", i, motor))

    def restore_motor(self, i, motor, by):
        self.calls.append(("restore", i, motor))

    def cut_link(self, i, cut, by):
        self.calls.append(("cut" if cut else "link ok", i))


class _Gnss:
    def __init__(self):
        self.gnss_fault = np.zeros(2, dtype=np.int64)

    def set_gnss_fault(self, i, t):
        self.gnss_fault[i] = t


MOTOR, GPS, LINK = M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL


@pytest.mark.parametrize("unit, ftype, inst, result, calls, gnss", [
    (MOTOR, M.FAILURE_TYPE_OFF, 0, MavResult.ACCEPTED, [("fail", 1, None)], 0),
    (MOTOR, M.FAILURE_TYPE_OFF, 3, MavResult.ACCEPTED, [("fail", 1, 3)], 0),
    (MOTOR, M.FAILURE_TYPE_OFF, 7, MavResult.ACCEPTED, [], 0),           # an ESC this airframe lacks
    (MOTOR, M.FAILURE_TYPE_OFF, 9, MavResult.ACCEPTED, [], 0),           # PX4: accepted, nothing happens
    (MOTOR, M.FAILURE_TYPE_OK, 2, MavResult.ACCEPTED, [("restore", 1, 2)], 0),
    (MOTOR, M.FAILURE_TYPE_OK, 0, MavResult.ACCEPTED, [("restore", 1, None)], 0),
    (MOTOR, M.FAILURE_TYPE_OK, 9, MavResult.UNSUPPORTED, [], 0),
    (MOTOR, M.FAILURE_TYPE_WRONG, 1, MavResult.ACCEPTED, [], 0),         # ESC telemetry only
    (MOTOR, M.FAILURE_TYPE_STUCK, 1, MavResult.UNSUPPORTED, [], 0),
    (MOTOR, M.FAILURE_TYPE_GARBAGE, 1, MavResult.UNSUPPORTED, [], 0),
    (GPS, M.FAILURE_TYPE_OFF, 0, MavResult.ACCEPTED, [], M.FAILURE_TYPE_OFF),
    (GPS, M.FAILURE_TYPE_STUCK, 0, MavResult.ACCEPTED, [], M.FAILURE_TYPE_STUCK),
    (GPS, M.FAILURE_TYPE_WRONG, 1, MavResult.ACCEPTED, [], M.FAILURE_TYPE_WRONG),
    (GPS, M.FAILURE_TYPE_GARBAGE, 0, MavResult.UNSUPPORTED, [], 0),
    (GPS, M.FAILURE_TYPE_INTERMITTENT, 0, MavResult.UNSUPPORTED, [], 0),
    (LINK, M.FAILURE_TYPE_OFF, 0, MavResult.ACCEPTED, [("cut", 1)], 0),
    (LINK, M.FAILURE_TYPE_OK, 0, MavResult.ACCEPTED, [("link ok", 1)], 0),
    (LINK, M.FAILURE_TYPE_DELAYED, 0, MavResult.UNSUPPORTED, [], 0),
    (M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_OFF, 0, MavResult.UNSUPPORTED, [], 0),
    (M.FAILURE_UNIT_SYSTEM_BATTERY, M.FAILURE_TYPE_OFF, 0, MavResult.UNSUPPORTED, [], 0),
    (77, M.FAILURE_TYPE_OFF, 0, MavResult.UNSUPPORTED, [], 0),
    (math.nan, M.FAILURE_TYPE_OFF, 0, MavResult.UNSUPPORTED, [], 0),
])
def test_result_table_as_px4(unit, ftype, inst, result, calls, gnss):
    world, g = _World(), _Gnss()
    inj = FailureInjector([_Params(1), _Params(1)], world, g)
    assert inj.inject(1, unit, ftype, inst) == result
    assert world.calls == calls and g.gnss_fault.tolist() == [0, gnss]


def test_disabled_is_denied_and_does_nothing():
    world, g = _World(), _Gnss()
    inj = FailureInjector([_Params(0), _Params(1)], world, g)
    for unit in (MOTOR, GPS, LINK, 77):
        assert inj.inject(0, unit, M.FAILURE_TYPE_OFF, 0) == MavResult.DENIED
    assert world.calls == [] and not g.gnss_fault.any()


def test_gps_raw_int_fields_under_each_fault():
    g = _Gnss()
    inj = FailureInjector([_Params(1), _Params(1)], _World(), g)
    fields = (1, 6, 473977420, 85455940, 488000, 70, 110, 0, 65535, 22, 488000, 20, 40, 50, 0, 0)
    assert inj.gps_raw_int(0, fields) == fields
    g.gnss_fault[0] = M.FAILURE_TYPE_OFF
    assert inj.gps_raw_int(0, fields) is None                       # no fix: not streamed
    g.gnss_fault[0] = M.FAILURE_TYPE_WRONG
    f = inj.gps_raw_int(0, fields)
    assert (f[2] - fields[2], f[3] - fields[3], f[4] - fields[4], f[10] - fields[10]) == (10**7, 10**7, 100000, -100000)


# --------------------------------------------------------------------------- one lockstep flight
class _Peer:
    """A raw pymavlink client (sysid 245) on robot k's own MAVLink pipe."""

    def __init__(self, transport, target):
        self.tr, self.target = transport, target
        self.mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
        self.mav.robust_parsing = True
        self.rx = []

    def send(self, msg):
        self.tr.write(msg.pack(self.mav))

    def command(self, cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        self.send(self.mav.command_long_encode(self.target, 1, cmd, 0, *p))

    def poll(self):
        data = self.tr.read()
        if data:
            self.rx += [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]

    def acks(self, cmd):
        return [(a.result, a.progress) for a in self.rx if a.get_type() == "COMMAND_ACK" and a.command == cmd]

    def count(self, mtype):
        return sum(1 for m in self.rx if m.get_type() == mtype)

    def last(self, mtype):
        return [m for m in self.rx if m.get_type() == mtype][-1]


def _run(sw, peers, seconds, until=None):
    t_end = sw.t_s + seconds
    while sw.t_s < t_end - 1e-9:
        sw.begin_tick()
        for p in peers:
            p.poll()
        sw.end_tick()
        if until is not None and until():
            return True
    return until is None


@pytest.fixture(scope="module")
def flight():
    """Robot 1 carries the payload (1.5 m cable) at 3 m; robot 2 waits on the ground. Each
    step's numbers are recorded for the tests below."""
    rec = {}
    with SimulatedSwarm.lockstep(parse_mission(MISSION)) as sw:
        p1, p2 = _Peer(sw.companion_transport(0), 1), _Peer(sw.companion_transport(1), 2)
        peers = [p1, p2]
        inj = M.MAV_CMD_INJECT_FAILURE
        _run(sw, peers, 0.5)
        rec["robot2_z0"] = float(sw.truth().robot_pos_m[1, 2])
        # refused: disabled (PX4 default SYS_FAILURE_EN = 0), then unknown unit / unsupported type
        p2.command(inj, MOTOR, M.FAILURE_TYPE_OFF, 0)
        _run(sw, peers, 0.1)
        rec["disabled"] = p2.acks(inj)
        one = struct.unpack("<f", struct.pack("<i", 1))[0]                 # PX4's bytewise INT32
        p2.send(p2.mav.param_set_encode(2, 1, b"SYS_FAILURE_EN", one, M.MAV_PARAM_TYPE_INT32))
        p1.send(p1.mav.param_set_encode(1, 1, b"SYS_FAILURE_EN", one, M.MAV_PARAM_TYPE_INT32))
        _run(sw, peers, 0.1)
        p2.command(inj, 77, M.FAILURE_TYPE_OFF, 0)
        _run(sw, peers, 0.1)
        p2.command(inj, MOTOR, M.FAILURE_TYPE_STUCK, 1)
        _run(sw, peers, 0.1)
        rec["refused"] = p2.acks(inj)
        rec["robot2_unharmed"] = (not sw.world.rotors.failed.any(), int(sw.world.autopilot.est.gnss_fault.sum()))
        # robot 1: arm, take off to 3 m (AMSL in COMMAND_LONG, as PX4): the payload hangs
        p1.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        _run(sw, peers, 0.1)
        p1.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME_ALT_M + 3.0)
        _run(sw, peers, 12.0, until=lambda: sw.truth().robot_pos_m[0, 2] > 2.8 and sw.truth().payload_pos_m[2] > 0.6)
        _run(sw, peers, 3.0)
        st = sw.truth()
        rec["carry"] = (float(st.robot_pos_m[0, 2]), float(st.payload_pos_m[2]), float(st.tension_n[0]))
        # GNSS OFF: GPS_RAW_INT stops, the estimate dead-reckons; OK: back
        est = sw.world.autopilot.est
        n0 = p1.count("GPS_RAW_INT")
        p1.command(inj, GPS, M.FAILURE_TYPE_OFF, 0)
        _run(sw, peers, 2.0)
        rec["gnss_off"] = (p1.acks(inj)[-1], p1.count("GPS_RAW_INT") - n0, p1.count("GLOBAL_POSITION_INT"),
                           float(np.linalg.norm(est.pos_m[0] - sw.truth().robot_pos_m[0])))
        p1.command(inj, GPS, M.FAILURE_TYPE_OK, 0)
        _run(sw, peers, 1.5)
        n1 = p1.count("GPS_RAW_INT")
        rec["gnss_ok"] = (p1.acks(inj)[-1], n1 - n0)
        # WRONG: GPS_RAW_INT 1 deg off the position estimate (GLOBAL_POSITION_INT)
        p1.command(inj, GPS, M.FAILURE_TYPE_WRONG, 0)
        _run(sw, peers, 1.5)
        raw, gpi = p1.last("GPS_RAW_INT"), p1.last("GLOBAL_POSITION_INT")
        rec["gnss_wrong"] = (p1.acks(inj)[-1], (raw.lat - gpi.lat) * 1e-7, (raw.lon - gpi.lon) * 1e-7,
                             (raw.alt - gpi.alt) * 1e-3)
        # STUCK: the estimate holds the frozen fix
        p1.command(inj, GPS, M.FAILURE_TYPE_STUCK, 0)
        _run(sw, peers, 0.2)
        held = est.pos_m[0].copy()
        _run(sw, peers, 1.0)
        rec["gnss_stuck"] = (p1.acks(inj)[-1], float(np.abs(est.pos_m[0] - held).max()))
        p1.command(inj, GPS, M.FAILURE_TYPE_OK, 0)
        _run(sw, peers, 2.0)
        # gripper release in the carry: PX4's acks, the hook opens, the cable goes slack
        g = M.MAV_CMD_DO_GRIPPER
        p1.command(g, 1, M.GRIPPER_ACTION_RELEASE)
        _run(sw, peers, 0.1)
        rec["grip_first"] = (p1.acks(g), float(sw.truth().tension_n[0]))
        _run(sw, peers, 0.4)
        st = sw.truth()
        rec["grip_done"] = (p1.acks(g), bool(st.attached[0]), float(st.tension_n[0]))
        _run(sw, peers, 2.0)
        # motor 1 OFF: its rotor stops, the vehicle falls / rolls away
        st = sw.truth()
        z0 = float(st.robot_pos_m[0, 2])
        w0 = st.rotor_speed_rad_s[0].copy()
        p1.command(inj, MOTOR, M.FAILURE_TYPE_OFF, 1)
        _run(sw, peers, 1.0)
        st = sw.truth()
        q = st.robot_quat_xyzw[0]
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (q[0] ** 2 + q[1] ** 2)))))
        rec["motor"] = (p1.acks(inj)[-1], w0.tolist(), st.rotor_speed_rad_s[0].tolist(),
                        z0 - float(st.robot_pos_m[0, 2]), tilt)
        rec["robot2_end"] = (sw.world.rotors.failed[1].tolist(), float(sw.truth().robot_pos_m[1, 2]),
                             int(est.gnss_fault[1]))
        # robot 2's MAVLink signal OFF over its only link: the link goes dead both ways (the ack too)
        n_hb, n_ack = p2.count("HEARTBEAT"), len(p2.acks(inj))
        p2.command(inj, LINK, M.FAILURE_TYPE_OFF, 0)
        _run(sw, peers, 0.1)
        n_hb_cut = p2.count("HEARTBEAT")
        p2.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)                    # lost on the way
        _run(sw, peers, 2.0)
        rec["link_off"] = (len(p2.acks(inj)) - n_ack, p2.count("HEARTBEAT") - n_hb_cut, n_hb_cut - n_hb,
                           bool(sw.world.autopilot.armed[1]), sw.companion_transport(1).open)
        rec["log"] = [e.log_entry() for e in sw.event_log()]
    print(rec)
    return rec


def test_refused_injections_leave_the_vehicle_unharmed(flight):
    assert flight["disabled"] == [(MavResult.DENIED, 0)]
    assert flight["refused"][1:] == [(MavResult.UNSUPPORTED, 0), (MavResult.UNSUPPORTED, 0)]
    assert flight["robot2_unharmed"] == (True, 0)
    failed, z, gnss = flight["robot2_end"]
    assert failed == [False] * 4 and abs(z - flight["robot2_z0"]) < 0.02 and gnss == 0


def test_carry_then_gnss_faults_as_documented(flight):
    z_robot, z_payload, tension = flight["carry"]
    assert z_robot > 2.7 and z_payload > 0.5 and tension == pytest.approx(0.5 * G, rel=0.25)
    ack, raw_during, gpi, err_m = flight["gnss_off"]
    assert ack == (MavResult.ACCEPTED, 0) and raw_during == 0 and gpi > 0      # GPS_RAW_INT stopped
    assert err_m < 0.5                                                      # 2 s of dead reckoning
    ack, raw_after = flight["gnss_ok"]
    assert ack == (MavResult.ACCEPTED, 0) and raw_after >= 5                # streams again (5 Hz)
    ack, dlat, dlon, dalt = flight["gnss_wrong"]
    assert ack == (MavResult.ACCEPTED, 0)
    assert dlat == pytest.approx(1.0, abs=1e-4) and dlon == pytest.approx(1.0, abs=1e-4)
    assert dalt == pytest.approx(100.0, abs=0.5)
    ack, moved = flight["gnss_stuck"]
    assert ack == (MavResult.ACCEPTED, 0) and moved == 0.0


def test_gripper_release_in_a_carry_opens_the_hook_with_px4_acks(flight):
    acks, tension = flight["grip_first"]
    assert acks == [(MavResult.IN_PROGRESS, 255)] and tension > 2.0          # still carrying
    acks, attached, tension = flight["grip_done"]
    assert acks == [(MavResult.IN_PROGRESS, 255), (MavResult.ACCEPTED, 0)]
    assert not attached and tension < 0.05
    opened = [e for e in flight["log"] if e["type"] == "gripper_open"]
    assert [(e["robot"], e["by"]) for e in opened] == [(1, "MAVLink")]


def test_motor_off_stops_the_rotor_and_the_vehicle_falls(flight):
    ack, w_before, w_after, drop_m, tilt_deg = flight["motor"]
    assert ack == (MavResult.ACCEPTED, 0)
    assert w_before[0] > 300.0 and w_after[0] < 1.0                          # rad/s
    assert drop_m > 0.5 or tilt_deg > 45.0, (drop_m, tilt_deg)
    logged = [e for e in flight["log"] if e["type"] == "motor_failure"]
    assert logged == [{"t_s": logged[0]["t_s"], "type": "motor_failure", "robot": 1, "motor": 1, "by": "MAVLink"}]


def test_mavlink_signal_off_cuts_the_robots_link(flight):
    new_acks, hb_after, hb_before, armed, gate_open = flight["link_off"]
    assert new_acks == 0 and hb_after == 0 and not armed and not gate_open
    logged = [e for e in flight["log"] if e["type"] == "link_loss"]
    assert [(e["robot"], e["by"]) for e in logged] == [(2, "MAVLink")]


# --------------------------------------------------------------------------- MAVSDK failure plugin
def test_mavsdk_failure_plugin_disabled_then_motor_off():
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.failure import Failure, FailureError, FailureResult, FailureType, FailureUnit
    from mavsdk.plugins.gripper import Gripper, GripperResult
    from mavsdk.plugins.param import Param

    base = 24000 + (os.getpid() % 700) * 10
    m = dict(MISSION, robots={"list": [{"start_m": [0.0, 0.0, 0.0], "attached": True, "cable_length_m": 1.5}]})
    sw = SimulatedSwarm.sitl(parse_mission(m), base_port=base, gcs_port=base + 5)
    res: dict = {}

    def client():
        try:
            mv = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            mv.add_any_connection(f"udpin://127.0.0.1:{base}")
            s = mv.first_autopilot(30.0)
            fail, prm = Failure(s), Param(s)
            res["param0"] = prm.get_param_int("SYS_FAILURE_EN")
            try:
                fail.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
            except FailureError as err:
                res["before"] = err.result
            prm.set_param_int("SYS_FAILURE_EN", 1)
            res["param"] = prm.get_param_int("SYS_FAILURE_EN")
            fail.destroy()
            fail = Failure(s)                    # its enable() reads SYS_FAILURE_EN = 1
            res["inject"] = fail.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
            try:
                fail.inject(FailureUnit.SENSOR_GYRO, FailureType.OFF, 0)
            except FailureError as err:
                res["gyro"] = err.result
            # gripper.py's calls: grab of the closed hook is ACCEPTED at once (SUCCESS); release is
            # IN_PROGRESS then ACCEPTED, which MAVSDK reports as UNKNOWN then SUCCESS. Its blocking
            # release() returns at the UNKNOWN and crashes on the second ack (docs/MAVLINK.md): async.
            grip = Gripper(s)
            res["grab"] = grip.grab(1)
            results = []
            grip.release_async(1, lambda r, _ud: results.append(r))
            t_end = time.monotonic() + 20
            while GripperResult.SUCCESS not in results and time.monotonic() < t_end:
                time.sleep(0.05)
            res["release"] = [r.name for r in results]
        except Exception as err:                 # reported by the assertions below
            res["error"] = repr(err)
        finally:
            res["done"] = True

    try:
        bank = sw.world.autopilot
        assert bank.params[0].set("COM_DISARM_PRFLT", -1.0)          # stays armed on the ground meanwhile
        assert bank.arm(0) == MavResult.ACCEPTED
        th = threading.Thread(target=client, daemon=True)
        th.start()
        deadline = time.monotonic() + 120
        while not res.get("done") and time.monotonic() < deadline:
            sw.begin_tick()
            sw.end_tick()
            time.sleep(0.004)
        w_idle = sw.truth().rotor_speed_rad_s[0].copy()
        for _ in range(60):
            sw.begin_tick()
            sw.end_tick()
        w_after = sw.truth().rotor_speed_rad_s[0]
        attached = bool(sw.truth().attached[0])
        opened = [e.log_entry() for e in sw.event_log() if e.type == "gripper_open"]
    finally:
        sw.close()
    assert "error" not in res, res
    # refused either by MAVSDK itself (it read SYS_FAILURE_EN = 0: DISABLED, nothing sent) or, if
    # its read had not finished, by the vehicle (DENIED, as PX4's mavlink_receiver)
    assert res["param0"] == 0 and res["before"] in (FailureResult.DISABLED, FailureResult.DENIED)
    assert res["param"] == 1 and res["inject"] == FailureResult.SUCCESS
    assert res["gyro"] == FailureResult.UNSUPPORTED
    assert w_after[0] < 1.0 and min(w_after[1:]) > 10.0, (w_idle, w_after)  # motor 1 stopped, others idle
    assert res["grab"] == GripperResult.SUCCESS and res["release"] == ["UNKNOWN", "SUCCESS"]
    assert not attached and [e["by"] for e in opened] == ["MAVLink"]
