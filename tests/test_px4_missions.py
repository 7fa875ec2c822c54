"""The paper's missions on real PX4 (docs/PX4.md, "Missions on PX4"): the PX4 start-up time base
(mission/timebase.py), the gripper on the companion link (sim/px4/gripper.py), and on real PX4
(SWARMLIFT_PX4) a three-robot carry and five_robots_terrace meeting their criteria; tools/bench_px4.py's
--duration check."""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from mission import MISSION_DIR
from mission.loader import load_mission, parse_mission, read_yaml
from mission.timebase import shift_time_base
from sim.px4.gripper import GripperTap
from sim.px4.session import PX4_STARTUP_ALLOWANCE_S
from swarmlift.fly import fly
from tests.test_px4_support import px4_left_by_run, px4_runtime_or_skip


def test_time_base_shift_moves_every_absolute_time_and_nothing_else():
    d = read_yaml(MISSION_DIR / "unplug_and_play.yaml")
    d["world"]["wind"]["gusts"] = [{"t_s": 30.0, "duration_s": 2.0}]
    m = parse_mission(d)
    s = shift_time_base(m, 11.0)
    assert s.duration_s == 111.0 and s.controller.transport_start_s == 26.0
    assert [e.t_s for e in s.events] == [51.0] and s.events[0].robot == 2
    assert s.world.wind.gusts[0].t_s == 41.0 and s.world.wind.gusts[0].duration_s == 2.0
    assert s.goals == m.goals and s.robots == m.robots and s.payload == m.payload
    assert s.controller.model_copy(update={"transport_start_s": 15.0}) == m.controller
    assert shift_time_base(m, 0.0) is m
    with pytest.raises(ValueError, match="shift_s"):
        shift_time_base(m, -1.0)


def _command(sysid: int, action: int, cmd: int = M.MAV_CMD_DO_GRIPPER) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=191)
    return M.MAVLink_command_long_message(sysid, 1, cmd, 0, 1, action, 0, 0, 0, 0, 0).pack(mav)


class _Sink:
    def __init__(self):
        self.sent = []

    def write(self, data):
        self.sent.append(data)

    def read_datagrams(self, max_bytes=None):
        return [b"from px4"]

    def close(self):
        pass


def test_gripper_tap_acts_once_on_the_stack_s_do_gripper_and_passes_every_frame():
    calls, inner = [], _Sink()
    tap = GripperTap(inner, 3, calls.append)
    hb = M.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(M.MAVLink(None, srcSystem=3, srcComponent=191))
    frames = [hb, _command(3, M.GRIPPER_ACTION_RELEASE), _command(3, M.GRIPPER_ACTION_RELEASE),
              _command(4, M.GRIPPER_ACTION_GRAB), _command(3, M.GRIPPER_ACTION_GRAB, M.MAV_CMD_DO_SET_SERVO),
              _command(3, M.GRIPPER_ACTION_GRAB)]
    for f in frames:
        tap.write(f)
    assert calls == [True, False]                    # retried release once; other robot / command ignored
    assert inner.sent == frames and tap.read() == b"from px4"


@pytest.mark.slow
def test_three_robot_carry_lower_release_on_px4(tmp_path):
    """carry_short (3 robots, 1.5 kg, 5 m east, lowered and released) on three real PX4
    autopilots, unmodified: the time base shift and the gripper tap make it meet its criteria."""
    rt = px4_runtime_or_skip()
    s = fly(load_mission(MISSION_DIR / "carry_short.yaml"), tmp_path / "run", progress=False,
            autopilot="px4", px4=rt.root)
    assert s["success"], s["failed_criteria"]
    assert s["time_base_shift_s"] == PX4_STARTUP_ALLOWANCE_S
    assert s["delivered"] and s["released"] and s["delivery_error_m"] < 1.0
    assert s["collisions"] == 0 and not s["payload_dropped"] and s["max_payload_altitude_m"] > 2.5
    opened = [e for e in s["events"] if e["type"] == "gripper_open"]
    assert sorted(e["robot"] for e in opened) == [1, 2, 3]
    assert not px4_left_by_run(tmp_path / "run")


@pytest.mark.slow
def test_five_robots_terrace_on_px4_lands_clear_of_the_terrace_edges(tmp_path):
    """The paper's flight on five real PX4 autopilots (299 s wall at 1-min load 16-51): delivered onto the terrace,
    released, and every robot lands clear of the terrace's edges (no contact)."""
    rt = px4_runtime_or_skip()
    m = load_mission(MISSION_DIR / "five_robots_terrace.yaml")
    s = fly(m, tmp_path / "run", progress=False, autopilot="px4", px4=rt.root)
    assert s["success"], s["failed_criteria"]
    assert s["delivered"] and s["released"] and s["delivery_error_m"] < 1.5
    assert s["collisions"] == 0 and not s["payload_dropped"]
    assert not px4_left_by_run(tmp_path / "run")


@pytest.mark.parametrize("value", ["nan", "0"])
def test_bench_px4_refuses_a_bad_duration_in_one_line(value):
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parents[1] / "tools" / "bench_px4.py"
    r = subprocess.run([sys.executable, str(tool), "--instances", "1", "--duration", value],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln and not ln.startswith("pybullet build time")]
    assert lines == [f"bench_px4: --duration: must be > 0 and <= 36000, got {float(value)}"]
    assert r.stdout == ""
