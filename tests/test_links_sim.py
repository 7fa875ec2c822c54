"""The links against the real simulated vehicle: sim.world.World (PyBullet + the PX4-style
autopilot bank) behind sim.mavlink.endpoint.VehicleEndpoint.

- lockstep over a memory pipe (what `swarmlift fly` does), checked against ground truth;
- a signed link against a signed endpoint.
`fly_sequence` (arm, takeoff, offboard acceleration, hold, land) is shared with
tests/test_links_sitl.py, which flies it in real time over UDP with both implementations.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from flightstack.link import open_link
from mission.loader import parse_mission

World = pytest.importorskip("sim.world").World
from sim.mavlink.endpoint import VehicleEndpoint  # noqa: E402
from protocol.transport import MemoryTransport  # noqa: E402
from pymavlink.dialects.v20.common import MAVLink  # noqa: E402
from mission.schema import Home  # noqa: E402

TAKEOFF_M = 1.0
ACC_EAST = 0.8


def _mission():
    with open("mission/hover_short.yaml") as f:
        d = yaml.safe_load(f)
    d["robots"]["count"] = 1
    d["physics_rate_hz"] = 250.0        # no cable in the loop (released): a stiff step is not needed
    return parse_mission(d)


def _world():
    m = _mission()
    w = World(m, seed=3)
    w.release_cable(0)                  # fly free: this is about the link, not the payload
    return m, w


def fly_sequence(link, clock, advance, slack=1.0):
    """The shared sequence. clock() -> now_s; advance() lets time pass (and polls nothing);
    timeouts are multiplied by `slack` (real time on a loaded machine: the world lags the clock)."""
    t = link.telemetry
    out = {}

    def wait(cond, timeout_s, what, each=None):
        t_end = clock() + timeout_s * slack
        while clock() < t_end:
            link.poll(clock())
            if each is not None:
                each()
            if cond():
                return
            advance()
        raise AssertionError(f"timed out waiting for {what}: mode={t.mode} pos={t.position_m} landed={t.landed}")

    def command(fn, *args, each=None, **kw):
        pc = fn(clock(), *args, **kw)
        wait(lambda: pc.done, 5.0, pc.name, each=each)
        assert pc.ok, pc
        return pc

    def accelerate():                   # acceleration + heading hold, as the Agent streams it
        link.send_setpoint(clock(), acceleration_m_s2=(ACC_EAST, 0.0, 0.0), yaw_rad=out["yaw0_rad"])

    wait(lambda: t.armable and t.home_geodetic is not None and t.landed == "ON_GROUND", 10.0, "ready")
    t_settle = clock() + 0.5            # let the estimator converge before taking the start point
    wait(lambda: clock() >= t_settle, 2.0, "settle")
    out["start_m"] = t.position_m.copy()
    w_, x_, y_, z_ = t.quaternion_wxyz
    out["yaw0_rad"] = math.atan2(2 * (w_ * z_ + x_ * y_), 1 - 2 * (y_ * y_ + z_ * z_))
    out["phases_s"] = [clock()]
    command(link.command_arm)
    command(link.command_takeoff, altitude_m=TAKEOFF_M)
    # PX4: the takeoff altitude is above home (the ground), not above the start point of the CoM
    wait(lambda: t.mode == "HOLD" and abs(t.position_m[2] - TAKEOFF_M) < 0.1, 15.0, "takeoff")
    out["phases_s"].append(clock())
    out["takeoff_alt_m"] = float(t.position_m[2])
    t_stream = clock() + 0.5
    wait(lambda: clock() >= t_stream, 2.0, "setpoint stream", each=accelerate)
    command(link.command_offboard, each=accelerate)
    # HEARTBEAT (1 Hz, as PX4) is what reports the mode: it can lag the ack by up to 1 s
    wait(lambda: t.mode == "OFFBOARD", 2.0, "OFFBOARD in the heartbeat", each=accelerate)
    v0, t0 = t.velocity_m_s.copy(), clock()
    wait(lambda: clock() >= t0 + 1.0, 3.0, "offboard acceleration", each=accelerate)
    out["offboard_dv_m_s"] = (t.velocity_m_s - v0) / (clock() - t0) * 1.0
    out["phases_s"].append(clock())
    out["offboard_mode"] = t.mode
    w_, x_, y_, z_ = t.quaternion_wxyz
    out["offboard_yaw_err_rad"] = abs(math.remainder(
        math.atan2(2 * (w_ * z_ + x_ * y_), 1 - 2 * (y_ * y_ + z_ * z_)) - out["yaw0_rad"], 2 * math.pi))
    command(link.command_hold)
    wait(lambda: t.mode == "HOLD" and np.linalg.norm(t.velocity_m_s) < 0.3, 6.0, "hold")
    command(link.command_land)
    wait(lambda: t.landed == "ON_GROUND" and not t.armed, 20.0, "landed and disarmed")
    out["phases_s"].append(clock())
    out["end_m"] = t.position_m.copy()
    return out


def _check(out, lockstep=True):
    assert abs(out["takeoff_alt_m"] - TAKEOFF_M) < 0.15
    assert out["offboard_mode"] == "OFFBOARD"
    dv = out["offboard_dv_m_s"]                                          # per second of OFFBOARD
    if lockstep:                        # seconds of the clock are seconds of simulated physics
        assert 0.6 * ACC_EAST < dv[0] < 1.3 * ACC_EAST and abs(dv[1]) < 0.25 and abs(dv[2]) < 0.25
    else:                               # wall clock: the world may run slower; direction only
        assert dv[0] > 0.1 and abs(dv[1]) < 0.5 * dv[0] and abs(dv[2]) < 0.5 * dv[0]   # east = ENU x
    assert out["offboard_yaw_err_rad"] < 0.1                             # heading held
    assert abs(out["end_m"][2] - out["start_m"][2]) < 0.1


@pytest.mark.timeout(120)
def test_lockstep_memory_link_flies_the_simulated_vehicle():
    m, w = _world()
    veh_end, comp_end = MemoryTransport.pair()
    ep = VehicleEndpoint(0, w.autopilot, veh_end, m.home, lambda i, release: None)
    link = open_link("memory://", 1, transport=comp_end)
    steps = int(round(m.physics_rate_hz / 50))
    truth_err = []

    def advance():
        w.step(steps)
        ep.update(w.t_s)
        s = w.state()
        if np.all(np.isfinite(link.telemetry.position_m)):     # none before the estimator has run
            truth_err.append(np.linalg.norm(link.telemetry.position_m[:2] - s.robot_pos_m[0, :2]))
    try:
        ep.update(w.t_s)
        out = fly_sequence(link, lambda: w.t_s, advance)
    finally:
        link.close()
        w.close()
    _check(out)
    # the link's ENU position is the autopilot's (noisy) estimate of the true ENU position
    assert np.median(truth_err) < 0.1
    assert ep.stats.rx_bad_frames == 0 and ep.stats.setpoints_rejected == 0


@pytest.mark.timeout(60)
def test_signed_link_against_the_signed_endpoint():
    """Same key: commands go through (the link adopts the vehicle's signing clock, which runs on
    simulated GNSS time); another key: nothing is accepted in either direction."""
    key = bytes(range(1, 33))
    results = {}
    for name, link_key in (("same", key), ("other", bytes(32))):
        m, w = _world()
        veh_end, comp_end = MemoryTransport.pair()
        ep = VehicleEndpoint(0, w.autopilot, veh_end, m.home, lambda i, release: None, signing_key=key)
        link = open_link("memory://", 1, transport=comp_end, signing_key=link_key, signing_timestamp=0)
        pc = None
        for k in range(60):             # 1.2 s at 50 Hz
            ep.update(w.t_s)
            link.poll(w.t_s)
            if k == 30:
                pc = link.command_hold(w.t_s)
            w.step(5)
        results[name] = (link.connected, pc.ok, ep.stats.rx_bad_signature, link.stats["bad_packets"])
        link.close()
        w.close()
    assert results["same"][:2] == (True, True) and results["same"][2] == 0
    connected, ok, ep_bad, link_bad = results["other"]
    assert not connected and not ok and ep_bad > 0 and link_bad > 50


# --- the vehicle's fast telemetry path against the reference computations -------------------------
_HOME = Home(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)


def _same_floats(a, b):
    """Equal, NaN equal to NaN (element-wise through lists/tuples)."""
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same_floats(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (a != a and b != b)
    return a == b


def test_axis_maps_convert_exactly_like_mission_frames():
    """The hot paths apply protocol.frames' vector conversions as signed axis maps read off the
    unit vectors; same floats (signed zeros, NaN, inf) as calling frames itself."""
    from protocol.frames import ENU_NED, apply_axes, axis_map
    from protocol import frames
    from sim.mavlink import snapshot
    rng = np.random.default_rng(6)
    vals = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e-300, -7.25]
    for fn, amap in ((frames.enu_to_ned, ENU_NED), (frames.ned_to_enu, ENU_NED),
                     (frames.flu_to_frd, snapshot.FLU_FRD), (frames.frd_to_flu, snapshot.FLU_FRD)):
        assert axis_map(fn) == amap
        for _ in range(200):
            v = [float(rng.choice(vals)) if rng.random() < 0.3 else float(rng.normal(0, 100)) for _ in range(3)]
            ours, ref = apply_axes(amap, v), fn(np.array(v)).tolist()
            assert np.array_equal(np.array(ours), np.array(ref), equal_nan=True)
            assert [math.copysign(1, c) for c in ours] == [math.copysign(1, c) for c in ref]


def _reference_rows(bank, i, home):
    """Vehicle i's NED/FRD telemetry quantities computed the plain way (protocol.frames' numpy
    functions, a rotation matrix, geodetic from frames) from `bank.estimate(i)`."""
    from protocol.constants import STANDARD_GRAVITY_M_S2
    from protocol import frames
    from sim.mavlink.snapshot import MAG_NED_GAUSS
    e = bank.estimate(i)
    w, x, y, z = e.quaternion_wxyz
    r_body_to_world = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    specific_force = e.acceleration_m_s2 + [0.0, 0.0, STANDARD_GRAVITY_M_S2]
    q_ned = frames.quat_enu_flu_to_ned_frd(np.asarray(e.quaternion_wxyz))
    qw, qx, qy, qz = q_ned
    pos = e.position_m
    geo = frames.enu_to_geodetic(pos, home.lat_deg, home.lon_deg, home.alt_m) if np.all(np.isfinite(pos)) else [math.nan] * 3
    return {"pos_ned": frames.enu_to_ned(pos), "vel_ned": frames.enu_to_ned(e.velocity_m_s), "q_ned": q_ned,
            "rates_frd": frames.flu_to_frd(e.body_rates_rad_s),
            "acc_frd": frames.flu_to_frd(r_body_to_world.T @ specific_force),
            "mag_frd": frames.flu_to_frd(r_body_to_world.T @ frames.ned_to_enu(np.array(MAG_NED_GAUSS))),
            "euler": [math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy)),
                      math.asin(2 * (qw * qy - qz * qx)), math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))],
            "geo": geo}


def test_swarm_snapshot_matches_the_plain_computation():
    """Endpoints on a real AutopilotBank share one compiled pass over its estimate arrays per
    tick: it matches the plain per-vehicle computation to rounding (a sign, axis, gravity or
    frame error is off by far more), at a small and a large swarm size."""
    from sim.airframe import load_airframe
    from sim.autopilot.bank import AutopilotBank
    from sim.mavlink.telemetry import TelemetryEncoder
    af = load_airframe("quadrotor")
    names = ("t_s", "pos_ned", "vel_ned", "q_ned", "euler", "rates_frd", "acc_frd", "mag_frd", "geo")
    checked = 0
    for n in (7, 130):
        bank = AutopilotBank(n, af, 0.004, np.random.default_rng(0), np.ones(n), np.full(n, af.mass_kg), 0.02, 488.0)
        rng = np.random.default_rng(8)
        mav = MAVLink(None, 1, 1)
        for t in (0.5, 0.52):
            e = bank.est
            e.pos_m, e.vel_m_s, e.acc_m_s2, e.rates_rad_s = (rng.normal(0, 5, (n, 3)) for _ in range(4))
            q = rng.normal(0, 1, (n, 4))
            e.quat_wxyz = q / np.linalg.norm(q, axis=1, keepdims=True)
            e.pos_m[3, 1] = math.nan                             # a lost estimate: geodetic NaN
            encs = [TelemetryEncoder(mav, i + 1, _HOME, bank, i) for i in range(n)]
            snaps = [enc.snapshot(t) for enc in encs]
            for i in range(0, n, max(1, n // 10)):
                ref = _reference_rows(bank, i, _HOME)
                got = {k: getattr(snaps[i], k) for k in names}
                assert got["t_s"] == t
                for k in names[1:]:
                    if i == 3 and k == "geo":
                        assert np.all(np.isnan(got[k]))
                        continue
                    np.testing.assert_allclose(np.asarray(got[k], dtype=float), np.asarray(ref[k], dtype=float),
                                               rtol=1e-12, atol=1e-12, err_msg=f"vehicle {i} {k}")
                    checked += 1
    assert checked > 100
