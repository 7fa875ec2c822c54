"""Issue 14's first must-show: `swarmlift sitl MISSION --autopilot px4` on a one-robot mission
(cable not hooked) serves an unmodified MAVSDK client on PX4's offboard port 14540+N, which arms,
takes off, flies offboard position setpoints to within 0.5 m and lands, on real PX4 firmware.

Real time (PX4 paced by the world at 1x), so timeouts are generous; positions are MAVSDK's own
telemetry (PX4's EKF2 estimate). Skipped with the reason without a PX4 runtime (SWARMLIFT_PX4).
"""
from __future__ import annotations

import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from sitl_process import wait_for

from tests.test_px4_support import px4_processes_in, px4_runtime_or_skip, start_sitl_px4

pytest.importorskip("mavsdk")
pytestmark = pytest.mark.timeout(480)
STEP_NED_M = np.array([3.0, 2.0, 0.0])          # the offboard leg from the take-off point


def test_mavsdk_flies_offboard_position_setpoints_on_real_px4(tmp_path):
    rt = px4_runtime_or_skip()
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    proc = start_sitl_px4(tmp_path, rt, 300)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x.rstrip()) for x in proc.stdout], daemon=True).start()
    out = {}
    try:
        assert wait_for(lambda: "ready" in lines or proc.poll() is not None, 120) and proc.poll() is None, \
            "\n".join(lines)
        line = next(ln for ln in lines if "offboard API udp" in ln)
        port = int(line.split("offboard API udp ")[1].split()[0])
        instance = int(line.split("PX4 instance ")[1].split(",")[0])
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        m.add_any_connection(f"udpin://0.0.0.0:{port}")
        s = m.first_autopilot(60.0)
        assert s is not None, f"MAVSDK found no autopilot on udp {port}"
        tel, act, off = Telemetry(s), Action(s), Offboard(s)

        def ned():
            x = tel.position_velocity_ned()
            return (np.array([x.position.north_m, x.position.east_m, x.position.down_m]),
                    np.array([x.velocity.north_m_s, x.velocity.east_m_s, x.velocity.down_m_s]))

        assert wait_for(lambda: tel.health().is_global_position_ok and tel.health().is_home_position_ok, 90), \
            "PX4 reported no global/home position within 90 s"
        act.set_takeoff_altitude(3.0)
        act.arm()
        act.takeoff()
        out["up"] = wait_for(lambda: -ned()[0][2] > 2.6 and tel.flight_mode() == FlightMode.HOLD, 90)
        assert out["up"], "did not reach the take-off altitude in HOLD within 90 s"
        time.sleep(2.0)
        p0 = ned()[0]
        target = p0 + STEP_NED_M
        sp = PositionNedYaw(float(target[0]), float(target[1]), float(target[2]), 0.0)
        off.set_position_ned(sp)                     # PX4 needs a setpoint stream before offboard
        off.start()
        out["offboard"] = wait_for(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 10) is not None
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end:
            off.set_position_ned(sp)
            p, v = ned()
            if np.linalg.norm(p - target) < 0.2 and np.linalg.norm(v) < 0.2:
                break
            time.sleep(0.05)
        for _ in range(20):                          # settle 1 s more on the setpoint
            off.set_position_ned(sp)
            time.sleep(0.05)
        out["err_m"] = float(np.linalg.norm(ned()[0] - target))
        off.stop()
        act.land()
        out["landed"] = wait_for(lambda: not tel.armed(), 90) is not None
        out["final_down_m"] = float(ned()[0][2])
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
    assert out["offboard"], "PX4 did not enter OFFBOARD"
    assert out["err_m"] < 0.5, out
    assert out["landed"] and abs(out["final_down_m"]) < 0.5, out
    assert proc.returncode == 0, "\n".join(lines[-20:])
    assert not px4_processes_in(f"/tmp/swarmlift-px4-{instance}-")     # this flight's instance only
    print(out)
