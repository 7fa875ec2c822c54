"""Helpers of the PX4-in-the-loop tests (no tests here): the runtime (SWARMLIFT_PX4, skip otherwise), a
one-robot free mission, a pymavlink client on a PX4 instance's offboard port, process checks."""
from __future__ import annotations

import os
import time

import pytest
from pymavlink import mavutil

from mission import MISSION_DIR
from mission.loader import parse_mission, read_yaml
from sim.px4.runtime import ENV_VAR, Px4NotFound, find_px4


def px4_runtime_or_skip():
    """The PX4 runtime of $SWARMLIFT_PX4; the test is skipped (saying why) without one."""
    if not os.environ.get(ENV_VAR):
        pytest.skip(f"no PX4 runtime: set {ENV_VAR}=DIR (a PX4 SITL build with bin/px4 and etc/) to run PX4 tests")
    try:
        return find_px4()
    except Px4NotFound as err:
        pytest.skip(str(err))


def free_robot_mission(duration_s: float = 30.0, **overrides):
    """hover_short with one robot whose cable is not hooked (a free quadrotor; the payload sits)."""
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d["name"] = "px4_free_robot"
    d["robots"] = {"list": [{"attached": False}], "ring_radius_m": 1.2}
    d["duration_s"] = duration_s
    d.update(overrides)
    return parse_mission(d)


def start_sitl_px4(tmp_path, rt, duration_s: float, extra: tuple[str, ...] = ()):
    """`swarmlift sitl --autopilot px4` (real time) on hover_short with one free robot, as a
    subprocess whose output (text, stdout and stderr together) the caller reads; `extra`: more
    command-line arguments."""
    import subprocess
    import sys
    from pathlib import Path

    import yaml
    d = read_yaml(MISSION_DIR / "hover_short.yaml")
    d["robots"] = {"list": [{"attached": False}], "ring_radius_m": 1.2}
    path = tmp_path / "free.yaml"
    path.write_text(yaml.safe_dump(d))
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": str(root), "SWARMLIFT_PX4": str(rt.root)}
    return subprocess.Popen([sys.executable, "-m", "swarmlift.cli", "sitl", str(path), "--autopilot", "px4",
                             "--duration", str(duration_s), "--status-every", "0", *extra], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def pid_running(pid: int) -> bool:
    """True while `pid` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def px4_left_by_run(out_dir) -> list[int]:
    """Pids of px4 processes still running from the instances that flew the flight in out_dir
    (their numbers from the kept ULogs, px4/px4-<N>-*.ulg); other PX4 runs on the machine are not
    this flight's. Fails if the flight kept no ULog (then it cannot tell which instances flew)."""
    from pathlib import Path
    numbers = sorted({int(f.name.split("-")[1]) for f in (Path(out_dir) / "px4").glob("px4-*.ulg")})
    assert numbers, f"no PX4 ULog in {out_dir}/px4: cannot tell which instances flew"
    return [pid for n in numbers for pid in px4_processes_in(px4_workdir_prefix(n))]


def px4_workdir_prefix(n: int) -> str:
    """The path prefix of instance n's working directories (Px4Instance: tempfile.mkdtemp)."""
    import tempfile
    return os.path.join(tempfile.gettempdir(), f"swarmlift-px4-{n}-")


def px4_processes_in(path_prefix: str) -> list[int]:
    """Pids of processes whose working directory lies under path_prefix (our instance dirs)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.readlink(f"/proc/{d}/cwd").startswith(path_prefix):
                    out.append(int(d))
            except OSError:
                pass
    return out


class Px4Client:
    """A MAVLink ground/offboard client (pymavlink) on the UDP port PX4 instance sends to,
    pumped between lockstep steps (non-blocking: never stalls the simulation)."""

    def __init__(self, port: int, mavlink2: bool = False):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
        if mavlink2:                           # pymavlink's default dialect is MAVLink 1 (no mission_type)
            from pymavlink.dialects.v20 import common as v20
            self.conn.mav = v20.MAVLink(self.conn, srcSystem=245, srcComponent=190)
            self.conn.mav.robust_parsing = True
        self.last: dict[str, object] = {}
        self.acks: list = []
        self.texts: list[str] = []
        self.mission_msgs: list = []           # every MISSION_* message, in order (mission protocol tests)

    def pump(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            t = msg.get_type()
            self.last[t] = msg
            if t == "COMMAND_ACK":
                self.acks.append(msg)
            elif t == "STATUSTEXT":
                self.texts.append(msg.text)
            elif t.startswith("MISSION_"):
                self.mission_msgs.append(msg)

    @property
    def target(self) -> int:
        hb = self.last.get("HEARTBEAT")
        return hb.get_srcSystem() if hb is not None else 1

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target, 1, cmd, 0, *p)

    def set_interval(self, msg_id: int, hz: float) -> None:
        self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def close(self) -> None:
        self.conn.close()


def run_until(sim, client: Px4Client, pred, max_sim_s: float, wall_timeout_s: float = 300.0) -> bool:
    """Step the lockstep sim (pumping the client) until pred() or max_sim_s of simulated time."""
    end_t = sim.t_s + max_sim_s
    wall_end = time.monotonic() + wall_timeout_s
    while sim.t_s < end_t and time.monotonic() < wall_end:
        sim.step()
        client.pump()
        if pred():
            return True
    return False
