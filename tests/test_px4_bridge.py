"""The PX4 bridge: sensor messages and units, the motor map, the airframe file, finding the runtime
(no PX4 needed), and on real PX4 (SWARMLIFT_PX4): lockstep time, what PX4 reads back from our
sensors (its HIGHRES_IMU / SCALED_PRESSURE / GPS_RAW_INT on the offboard link), clean shutdown."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pymavlink import mavutil

from sim.airframe import load_airframe
from sim.px4.hil import HilNoise, HilSensors, isa_pressure_hpa, rotor_map
from sim.px4.params import AIRFRAME_ID, AIRFRAME_NAME, airframe_file, hover_thrust
from sim.px4.runtime import MAX_INSTANCE, InstanceClaims, Px4NotFound, build_shim, find_px4, instance_free
from sim.px4.session import Px4Sim, hil_rng
from sim.world import World
from tests.test_px4_support import (Px4Client, free_robot_mission, pid_running, px4_processes_in,
                               px4_runtime_or_skip, run_until)

G = 9.81


def expected_lat_lon_e7(home, pos_enu):
    """Flat-earth lat/lon (1e-7 deg) of an ENU offset from home, computed independently."""
    r = 6378137.0
    lat = home.lat_deg + math.degrees(pos_enu[1] / r)
    lon = home.lon_deg + math.degrees(pos_enu[0] / (r * math.cos(math.radians(home.lat_deg))))
    return lat * 1e7, lon * 1e7


# ---------------------------------------------------------------- no PX4 needed
def test_rotor_map_matches_px4_quad_x_order():
    af = load_airframe("quadrotor")
    assert rotor_map(af.rotor_positions_m(), af.rotor_spin_dirs()).tolist() == [0, 1, 2, 3]
    # a world whose rotors were listed in another order gets the permutation
    perm = [2, 0, 3, 1]
    assert rotor_map(af.rotor_positions_m()[perm], af.rotor_spin_dirs()[perm]).tolist() == perm
    with pytest.raises(ValueError, match="spins opposite"):
        rotor_map(af.rotor_positions_m(), -af.rotor_spin_dirs())


def test_sensors_at_rest_read_px4_units():
    m = free_robot_mission()
    with World(m, seed=1, autopilot=None) as w:
        w.step(100)
        truth = w.state()
        hs = HilSensors(m.home, m.world.gravity_m_s2, np.random.default_rng(0), HilNoise.quiet())
        s, gp = hs.sensors(truth), hs.gps(truth)
    z = truth.robot_pos_m[0, 2]
    assert s.accel_frd[0] == pytest.approx([0.0, 0.0, -m.world.gravity_m_s2], abs=0.05)   # FRD: up is -z
    assert np.abs(s.gyro_frd[0]).max() < 1e-3
    assert s.mag_frd[0] == pytest.approx([0.015, -0.216, 0.425], abs=1e-3)  # yaw 0: nose east
    assert s.pressure_alt_m[0] == pytest.approx(m.home.alt_m + z)
    assert s.abs_pressure_hpa[0] == pytest.approx(955.96, abs=0.05)          # ISA at 488 m
    lat, lon = expected_lat_lon_e7(m.home, truth.robot_pos_m[0])
    assert gp.lat_e7[0] == pytest.approx(lat, abs=1) and gp.lon_e7[0] == pytest.approx(lon, abs=1)
    assert abs(gp.lat_e7[0] - m.home.lat_deg * 1e7) < 200     # the ring start is ~1.2 m from home
    assert gp.alt_mm[0] == round((m.home.alt_m + z) * 1000)
    assert gp.vel_ned_cm_s[0].tolist() == [0, 0, 0] and gp.cog_cdeg[0] == 65535


def test_mag_and_gps_follow_heading_and_position():
    """A body yawed to face north reads the field with x along north; 10 m north/east moves lat/lon."""
    m = free_robot_mission()
    with World(m, seed=1, autopilot=None) as w:
        truth = w.state()
    hs = HilSensors(m.home, G, np.random.default_rng(0), HilNoise.quiet())
    # identity quaternion: FLU body x = ENU east -> FRD x east, y south, z down
    truth.robot_quat_xyzw[0] = [0, 0, 0, 1]
    assert hs.sensors(truth).mag_frd[0] == pytest.approx([0.015, -0.216, 0.425], abs=1e-9)
    c = math.sqrt(0.5)
    truth.robot_quat_xyzw[0] = [0, 0, c, c]          # yaw +90 deg ENU: nose north
    assert hs.sensors(truth).mag_frd[0] == pytest.approx([0.216, 0.015, 0.425], abs=1e-9)
    truth.robot_pos_m[0] = [10.0, 10.0, 5.0]
    truth.robot_vel_m_s[0] = [1.0, 2.0, 0.5]         # east 1, north 2, up 0.5
    gp = hs.gps(truth)
    assert (gp.lat_e7[0] - m.home.lat_deg * 1e7) * 1e-7 * math.radians(1) * 6378137 == pytest.approx(10, abs=0.02)
    assert gp.vel_ned_cm_s[0].tolist() == [200, 100, -50]
    assert gp.cog_cdeg[0] == round(math.degrees(math.atan2(1, 2)) * 100)
    assert hs.sensors(truth).abs_pressure_hpa[0] == pytest.approx(isa_pressure_hpa(m.home.alt_m + 5.0))


def test_sensor_noise_is_seeded():
    m = free_robot_mission()
    with World(m, seed=1, autopilot=None) as w:
        truth = w.state()
    a = HilSensors(m.home, G, hil_rng(5)).sensors(truth).accel_frd
    b = HilSensors(m.home, G, hil_rng(5)).sensors(truth).accel_frd
    c = HilSensors(m.home, G, hil_rng(6)).sensors(truth).accel_frd
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.01 < np.abs(a - HilSensors(m.home, G, hil_rng(5), HilNoise.quiet()).sensors(truth).accel_frd).max() < 0.5


def test_airframe_file_sets_hover_thrust_and_x_mixer():
    af = load_airframe("quadrotor")
    text = airframe_file(af, 2.6)
    assert "set MIXER quad_x" in text and ". ${R}etc/init.d/rc.mc_defaults" in text
    assert hover_thrust(af, 2.6) == pytest.approx(2.6 * 9.81 / 88.128, rel=1e-3)
    assert f"param set MPC_THR_HOVER {round(hover_thrust(af, 2.6), 4):.6g}" in text
    assert "param set COM_OF_LOSS_T 1" in text


def test_find_px4_says_what_is_missing(tmp_path, monkeypatch):
    monkeypatch.delenv("SWARMLIFT_PX4", raising=False)
    with pytest.raises(Px4NotFound, match="SWARMLIFT_PX4"):
        find_px4()
    with pytest.raises(Px4NotFound, match="bin/px4"):
        find_px4(tmp_path)


def test_instance_claims_never_hand_out_a_number_twice():
    """Two flights that start together each get their own instance numbers: a claimed number is
    not free for a second claim (here in the same process, another open of the claim file, as
    another process would see it) until it is released."""
    free = [n for n in range(MAX_INSTANCE + 1) if instance_free(n)]
    if len(free) < 4:
        pytest.skip(f"needs 4 free PX4 instance numbers, {len(free)} free (PX4 runs beside the tests)")
    a = InstanceClaims(2)
    try:
        b = InstanceClaims(2)
        try:
            assert len(a.numbers) == len(b.numbers) == 2 and not set(a.numbers) & set(b.numbers)
            assert a.numbers == sorted(a.numbers) and b.numbers == sorted(b.numbers)
        finally:
            b.release()
        with pytest.raises(RuntimeError, match=r"need 11 free PX4 instance numbers, could claim \[.*claimed by another"):
            InstanceClaims(MAX_INSTANCE + 2)
        c = InstanceClaims(1)          # b's numbers are free again; a's still held
        try:
            assert c.numbers[0] not in a.numbers
        finally:
            c.release()
    finally:
        a.release()
    import fcntl
    from sim.px4.runtime import CLAIM_PATH
    for n in a.numbers:                                  # released: another claimant can take them now
        with open(CLAIM_PATH.format(n=n), "a+") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)


def test_shim_links_modules_and_adds_the_airframe(tmp_path):
    rt_dir = tmp_path / "rt"
    (rt_dir / "bin").mkdir(parents=True)
    (rt_dir / "etc" / "init.d-posix" / "airframes").mkdir(parents=True)
    (rt_dir / "etc" / "mixers").mkdir()
    px4 = rt_dir / "bin" / "px4"
    px4.write_text("#!/bin/sh\n")
    px4.chmod(0o755)
    (rt_dir / "bin" / "px4-commander").write_text("px4")       # a flattened symlink
    (rt_dir / "bin" / "px4-alias.sh").write_text("#!/bin/sh\n")
    (rt_dir / "etc" / "init.d-posix" / "rcS").write_text("")
    (rt_dir / "etc" / "init.d-posix" / "airframes" / "10016_iris").write_text("")
    rt = find_px4(rt_dir)
    wd = tmp_path / "wd"
    wd.mkdir()
    exe = build_shim(rt, wd, AIRFRAME_ID, AIRFRAME_NAME, "x\n")
    assert exe.resolve() == px4.resolve()
    assert (wd / "bin" / "px4-commander").resolve() == px4.resolve()
    frames = wd / "rootfs_etc" / "init.d-posix" / "airframes"
    assert sorted(p.name for p in frames.iterdir()) == ["10016_iris", f"{AIRFRAME_ID}_{AIRFRAME_NAME}"]
    assert (wd / "rootfs_etc" / "mixers").resolve() == (rt_dir / "etc" / "mixers").resolve()


# ---------------------------------------------------------------- real PX4
@pytest.fixture(scope="module")
def px4_sim():
    rt = px4_runtime_or_skip()
    sim = Px4Sim(free_robot_mission(), seed=3, px4=rt.root)
    client = Px4Client(sim.offboard_ports[0])
    try:
        yield sim, client
    finally:
        client.close()
        sim.close()


def test_px4_clock_is_the_sensor_timestamp(px4_sim):
    sim, client = px4_sim
    sim.step(300)                                   # past boot: PX4 answers every step
    ln = sim.links[0]
    for _ in range(25):
        t_us = sim.bridge.t_us
        sim.step()
        assert ln.actuator_time_us == t_us          # PX4 ran exactly to our timestamp
    assert ln.stats.intervals_us.get(115) == 5000.0  # PX4 asked for HIL_STATE_QUATERNION at 200 Hz
    # wall time passing without sensor steps does not move PX4's clock
    before = ln.actuator_time_us
    time.sleep(1.0)
    ln.pump()
    assert ln.actuator_time_us == before
    t_us = sim.bridge.t_us
    sim.step()
    assert ln.actuator_time_us == t_us == before + 4000


def test_px4_reads_our_sensors(px4_sim):
    sim, client = px4_sim
    client.set_interval(mavutil.mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 50)
    client.set_interval(mavutil.mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 10)
    m = sim.mission
    ok = run_until(sim, client, lambda: all(k in client.last for k in ("HIGHRES_IMU", "GPS_RAW_INT", "HEARTBEAT")),
                   max_sim_s=10.0)
    assert ok, f"PX4 sent {sorted(client.last)}"
    sim.step(50)
    client.pump()
    imu, gps = client.last["HIGHRES_IMU"], client.last["GPS_RAW_INT"]
    assert imu.zacc == pytest.approx(-m.world.gravity_m_s2, abs=0.3)        # FRD, at rest
    assert abs(imu.xacc) < 0.3 and abs(imu.yacc) < 0.3
    assert max(abs(imu.xgyro), abs(imu.ygyro), abs(imu.zgyro)) < 0.03
    # we send hPa (HIL_SENSOR); this PX4 streams its baro in Pa in HIGHRES_IMU.abs_pressure
    assert imu.abs_pressure == pytest.approx(95596.0, abs=5.0)               # ISA at 488 m AMSL
    assert imu.pressure_alt == pytest.approx(m.home.alt_m, abs=1.0)
    assert math.hypot(imu.xmag, imu.ymag) == pytest.approx(math.hypot(0.216, 0.015), abs=0.02)
    assert gps.fix_type >= 3 and gps.satellites_visible == 12
    lat, lon = expected_lat_lon_e7(m.home, sim.world.state().robot_pos_m[0])
    assert gps.lat == pytest.approx(lat, abs=30) and gps.lon == pytest.approx(lon, abs=50)   # ~0.3 m
    assert gps.alt == pytest.approx((m.home.alt_m + sim.world.state().robot_pos_m[0, 2]) * 1000, abs=100)
    assert client.last["HEARTBEAT"].get_srcSystem() == sim.instance_numbers[0] + 1
    assert not sim.bridge.armed[0] and np.all(sim.links[0].controls[:4] == 0.0)   # disarmed: motors off


def test_px4_stops_cleanly_also_after_an_exception():
    rt = px4_runtime_or_skip()
    pids, dirs = [], []
    with pytest.raises(ZeroDivisionError):
        with Px4Sim(free_robot_mission(), seed=3, px4=rt.root) as sim:
            pids, dirs = sim.pids, [str(i.workdir) for i in sim.instances]
            sim.step(50)
            assert all(pid_running(p) for p in pids)
            1 / 0
    assert pids and not any(pid_running(p) for p in pids)
    assert not any(px4_processes_in(d) for d in dirs)
