"""`swarmlift sitl MISSION --autopilot px4` (real time): an unmodified pymavlink client on PX4's
offboard port 14540+N arms, takes off to 2.5 m, lands; SIGTERM stops everything and writes the
world's summary (SWARMLIFT_PX4)."""
from __future__ import annotations

import json
import signal
import time

from pymavlink import mavutil

from tests.test_px4_support import px4_processes_in, px4_runtime_or_skip, px4_workdir_prefix, start_sitl_px4

M = mavutil.mavlink
NAN = float("nan")


def _until_ready(proc) -> list[str]:
    """The sitl process's output lines up to its "ready" line (fails if it ends before)."""
    lines: list[str] = []
    while not lines or lines[-1].strip() != "ready":
        line = proc.stdout.readline()
        assert line, "".join(lines)
        lines.append(line)
    return lines


def test_sitl_px4_serves_a_plain_mavlink_client(tmp_path):
    rt = px4_runtime_or_skip()
    proc = start_sitl_px4(tmp_path, rt, 120, ("--summary", "summary.json"))
    try:
        lines = _until_ready(proc)
        port = int(next(ln for ln in lines if "offboard API udp" in ln).split("offboard API udp ")[1].split()[0])
        c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245)
        home = c.recv_match(type="HOME_POSITION", blocking=True, timeout=60)
        assert home is not None, "no HOME_POSITION within 60 s"
        c.target_system = home.get_srcSystem()
        assert c.target_system == 1
        deadline = time.monotonic() + 20
        while not c.motors_armed() and time.monotonic() < deadline:
            c.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            c.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        assert c.motors_armed()
        c.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, NAN, 0, 0, NAN, NAN, NAN, home.altitude * 1e-3 + 2.5)
        top, deadline = 0.0, time.monotonic() + 40
        while time.monotonic() < deadline and top < 2.3:
            m = c.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1)
            if m is not None:
                top = max(top, m.relative_alt * 1e-3)
        assert 2.3 <= top < 3.0
        c.mav.command_long_send(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, NAN, NAN, NAN, NAN)
        deadline = time.monotonic() + 40
        while c.motors_armed() and time.monotonic() < deadline:
            c.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        assert not c.motors_armed(), "still armed 40 s after LAND"
        c.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert "stopped (SIGTERM)" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert not px4_processes_in(px4_workdir_prefix(s["px4_instances"][0]))     # this run's instance only
    assert s["offboard_ports"] == [port]
    assert s["armed"] == [False]                         # landed and disarmed before SIGTERM
    assert s["robot_pos_m"][0][2] < 0.5                  # on the ground again
    assert s["max_payload_altitude_m"] < 0.5             # the free robot never lifted the payload
    assert s["sim_time_s"] > 20 and s["realtime_factor"] > 0.2


def test_sitl_px4_says_when_px4_dies_and_keeps_the_summary(tmp_path):
    """A PX4 that dies under `swarmlift sitl --autopilot px4` ends the run with one line and exit
    code 1; the --summary is still written (no traceback)."""
    import os
    rt = px4_runtime_or_skip()
    proc = start_sitl_px4(tmp_path, rt, 120, ("--summary", "summary.json"))
    try:
        lines = _until_ready(proc)
        n = int(next(ln for ln in lines if "PX4 instance" in ln).split("PX4 instance ")[1].split(",")[0])
        time.sleep(2.0)
        victims = px4_processes_in(px4_workdir_prefix(n))
        assert victims
        for pid in victims:
            os.kill(pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, out
    assert "stopped (PX4 stopped answering)" in out and "Traceback" not in out, out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["px4_instances"] == [n] and s["sim_time_s"] > 0
    assert not px4_processes_in(px4_workdir_prefix(n))
