"""`swarmlift fly --autopilot px4`: the companion link's GNSS clock rewrite and origin echo (no PX4
needed), the CLI's error without a runtime, and on real PX4 (SWARMLIFT_PX4) a short one-robot
flight through the unchanged flight stack with its ULog kept in the report folder."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from protocol.constants import SIM_GNSS_EPOCH_UNIX_S
from sim.px4.gnss_clock import GnssClockTransport, rewrite_system_time
from swarmlift.cli import main
from swarmlift.fly import fly
from tests.test_px4_support import free_robot_mission, px4_left_by_run, px4_runtime_or_skip


def _frames(*msgs, signed=False) -> bytes:
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    if signed:
        mav.signing.secret_key = b"k" * 32
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = 1
    return b"".join(m.pack(mav) for m in msgs)


def _parse(data: bytes):
    mav = M.MAVLink(None)
    return mav.parse_buffer(data) or []


def test_system_time_is_rewritten_and_other_frames_pass():
    hb = M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    data = _frames(hb, M.MAVLink_system_time_message(1_800_000_000_000_000, 1234), hb)
    out = _parse(rewrite_system_time(data, 1_735_689_612_500_000))
    assert [m.get_type() for m in out] == ["HEARTBEAT", "SYSTEM_TIME", "HEARTBEAT"]
    assert out[1].time_unix_usec == 1_735_689_612_500_000 and out[1].time_boot_ms == 1234   # CRC checked by the parser
    assert rewrite_system_time(_frames(hb), 5) == _frames(hb)


def test_system_time_with_zero_time_is_expanded():
    """PX4 before its clock is set sends time_unix_usec 0: MAVLink 2 truncates those zero bytes."""
    data = _frames(M.MAVLink_system_time_message(0, 0))
    assert data[1] < 12                                         # truncated payload
    out = _parse(rewrite_system_time(data, 42))
    assert len(out) == 1 and out[0].time_unix_usec == 42


def test_signed_and_broken_input_passes_unchanged():
    signed = _frames(M.MAVLink_system_time_message(7, 1), signed=True)
    assert rewrite_system_time(signed, 99) == signed
    assert rewrite_system_time(b"\x01\x02junk", 99) == b"\x01\x02junk"
    half = _frames(M.MAVLink_system_time_message(7, 1))[:-3]
    assert rewrite_system_time(half, 99) == half


class _Datagrams:
    def __init__(self, chunks):
        self.chunks, self.sent = list(chunks), []

    def read_datagrams(self, max_bytes=None):
        out, self.chunks = self.chunks, []
        return out

    def write(self, data):
        self.sent.append(data)

    def close(self):
        pass


def test_clock_transport_stamps_simulated_gnss_time_and_notes_the_origin():
    inner = _Datagrams([_frames(M.MAVLink_system_time_message(1, 1)),
                        _frames(M.MAVLink_gps_global_origin_message(473977420, 85455940, 488000))])
    tr = GnssClockTransport(inner, lambda: 12.5)
    out = _parse(tr.read())
    assert out[0].time_unix_usec == (SIM_GNSS_EPOCH_UNIX_S + 12.5) * 1e6
    assert tr.origin_e7() == (473977420, 85455940, 488000)
    tr.write(b"x")
    assert inner.sent == [b"x"]


def test_fly_cli_without_px4_runtime_is_bad_input(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("SWARMLIFT_PX4", raising=False)
    assert main(["fly", "hover_short", "--autopilot", "px4", "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "SWARMLIFT_PX4" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_fly_cli_px4_quiescence_without_px4_is_bad_input(capsys, tmp_path):
    assert main(["fly", "hover_short", "--px4-quiescence", "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == ["swarmlift fly: --px4-quiescence needs --autopilot px4"]
    assert not (tmp_path / "o").exists()
    with pytest.raises(ValueError, match="px4_quiescence needs autopilot='px4'"):
        fly(free_robot_mission(10.0), None, px4_quiescence=True)


def test_fly_one_free_robot_on_px4(tmp_path):
    """The stack flies PX4 through take-off, offboard acceleration setpoints and the lift/hold
    reference. transport_start_s 9 s, on PX4's time base 14 s (PX4_STARTUP_ALLOWANCE_S): PX4's
    take-off ends at ~7-9 s (EKF2's home before t = 0 by the boot, spool-up and MPC_TKO_RAMP_T)."""
    rt = px4_runtime_or_skip()
    m = free_robot_mission(21.0, success={"require_delivery": False}, controller={"transport_start_s": 9.0})
    s = fly(m, tmp_path / "run", progress=False, autopilot="px4", px4=rt.root)
    out = tmp_path / "run"
    assert s.get("error") is None and s["sim_time_s"] >= 26.0 and s["collisions"] == 0
    phases = [e["text"] for e in s["events"] if e["type"] == "stack" and " -> " in e["text"]]
    assert phases == ["init -> arming", "arming -> takeoff", "takeoff -> offboard_start", "offboard_start -> transport"]
    # the simulator sets PX4's EKF origin as MAVLink source 254/190: the stack sees PX4 acknowledge
    # another source and says so (its only warning)
    warnings = [e["text"] for e in s["events"] if e["type"] == "stack" and e["text"].startswith("warning")]
    assert all("254/190" in w for w in warnings), warnings
    with open(out / "timeseries.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["entity"] == "robot1"]
    t = np.array([float(r["t_s"]) for r in rows])
    pos = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows])
    ref = np.array([[float(r[k] or "nan") for k in ("ref_x_m", "ref_y_m", "ref_z_m")] for r in rows])
    assert pos[0, 2] < 0.3 and np.nanmax(ref[:, 2]) > 3.5            # the lift goal raises the robot's reference
    late = t > 20.0                                                 # holding at the lifted reference
    assert np.abs(pos[late] - ref[late]).max() < 0.3
    ulogs = list((out / "px4").glob("px4-*.ulg"))
    assert len(ulogs) == 1 and ulogs[0].stat().st_size > 100_000
    assert json.loads((out / "summary.json").read_text())["robot_count"] == 1
    assert not px4_left_by_run(out)


def test_hover_short_on_three_px4_instances(tmp_path):
    """The paper's smallest carry on three real PX4 autopilots: hover_short unmodified (on PX4's
    time base its transport starts at 14 s instead of 9 s, after PX4's take-off)."""
    from mission import MISSION_DIR
    from mission.loader import load_mission
    rt = px4_runtime_or_skip()
    s = fly(load_mission(MISSION_DIR / "hover_short.yaml"), tmp_path / "run", progress=False, autopilot="px4",
            px4=rt.root)
    assert s["duration_s"] == 27.0 and s["time_base_shift_s"] == 5.0
    assert s["success"], s["failed_criteria"]
    assert s["max_payload_altitude_m"] > 1.8 and s["collisions"] == 0 and not s["payload_dropped"]
    assert s["tension_balance"] < 1.3
    assert all(r["tension_n"]["mean"] > 3.0 for r in s["robots"])          # each carries its share
    assert len(list((tmp_path / "run" / "px4").glob("px4-*.ulg"))) == 3


def test_stack_sets_the_ekf_origin_of_a_px4_the_swarm_left_alone(tmp_path):
    """Real hardware's start: the swarm sends no SET_GPS_GLOBAL_ORIGIN (set_origin=False), so
    EKF2's origin is the robot's first fix, 1.2 m east of the home (its ring slot); the stack with
    `controller.ekf_origin: set` moves it to the mission home before arming and then flies in the
    mission frame (truth within 0.3 m of its reference, as in the free-robot flight above; with
    `off` it flew up to 2.06 m off it, with `check` it never armed: docs/REAL_HARDWARE.md)."""
    rt = px4_runtime_or_skip()
    from swarmlift.fly import px4_swarm_factory
    m = free_robot_mission(21.0, success={"require_delivery": False},
                           controller={"transport_start_s": 9.0, "ekf_origin": "set"})
    s = fly(m, tmp_path / "run", progress=False, autopilot="px4",
            make_swarm=px4_swarm_factory(rt.root, tmp_path / "ulogs" / "px4", set_origin=False))
    assert s.get("error") is None and s["collisions"] == 0
    texts = [e["text"] for e in s["events"] if e["type"] == "stack"]
    far = [t for t in texts if "setting it to the home (SET_GPS_GLOBAL_ORIGIN)" in t]
    ok = [t for t in texts if t.startswith("EKF origin") and t.endswith("from the mission home: ok")]
    assert ok and texts.index(ok[0]) < texts.index("init -> arming"), texts
    # the first answer is the first fix's origin (the ring slot, 1.2 m from the home) unless PX4's
    # answer after EKF2 moved it arrived in the same poll (the link decodes the newest only)
    assert all(1.0 < float(f.split(" is ")[1].split(" m ")[0]) < 1.5 for f in far), far
    assert float(ok[0].split("EKF origin ")[1].split(" m ")[0]) < 0.02
    with open(tmp_path / "run" / "timeseries.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["entity"] == "robot1"]
    t = np.array([float(r["t_s"]) for r in rows])
    pos = np.array([[float(r[k]) for k in ("x_m", "y_m", "z_m")] for r in rows])
    ref = np.array([[float(r[k] or "nan") for k in ("ref_x_m", "ref_y_m", "ref_z_m")] for r in rows])
    late = t > 20.0
    assert np.nanmax(ref[:, 2]) > 3.5 and np.abs(pos[late] - ref[late]).max() < 0.3
    assert not px4_left_by_run(tmp_path / "ulogs")
