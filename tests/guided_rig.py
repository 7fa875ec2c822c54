"""A lockstep rig for raw-MAVLink tests of one simulated vehicle: World (PyBullet + the PX4-style
autopilot) behind a VehicleEndpoint on a memory pipe, driven by a pymavlink encoder/parser as
a ground station would. Time advances only in `run` (50 Hz client ticks); truth is read from
the world for the assertions."""
from __future__ import annotations

import math

import numpy as np
import yaml
from pymavlink.dialects.v20 import common as M

from mission.loader import parse_mission
from protocol.transport import MemoryTransport
from sim.mavlink.endpoint import VehicleEndpoint
from sim.world import World

GCS_SYS, GCS_COMP = 255, 190
CLIENT_HZ = 50.0


class _Writer:
    def __init__(self, transport):
        self.transport = transport

    def write(self, data):
        self.transport.write(bytes(data))


class Rig:
    def __init__(self, seed: int = 3):
        with open("mission/hover_short.yaml") as f:
            d = yaml.safe_load(f)
        d["robots"]["count"] = 1
        d["physics_rate_hz"] = 250.0
        self.mission = m = parse_mission(d)
        self.w = World(m, seed=seed)
        self.w.release_cable(0)
        self.bank = self.w.autopilot
        veh, self.comp = MemoryTransport.pair()
        self.ep = VehicleEndpoint(0, self.bank, veh, m.home, lambda i, release: None)
        self.home = m.home
        self.tx = M.MAVLink(_Writer(self.comp), srcSystem=GCS_SYS, srcComponent=GCS_COMP)
        self.rx = M.MAVLink(None, srcSystem=GCS_SYS, srcComponent=GCS_COMP)
        self.rx.robust_parsing = True
        self.acks: list = []
        self.heartbeat = None
        self.mission_msgs: list = []           # every MISSION_* message, in order
        self.steps = int(round(m.physics_rate_hz / CLIENT_HZ))
        self.ep.update(self.w.t_s)

    @property
    def t(self) -> float:
        return self.w.t_s

    def tick(self, each=None) -> None:
        if each is not None:
            each()
        self.w.step(self.steps)
        self.ep.update(self.w.t_s)
        for msg in self.rx.parse_buffer(self.comp.read()) or []:
            kind = msg.get_type()
            if kind == "COMMAND_ACK":
                self.acks.append(msg)
            elif kind == "HEARTBEAT":
                self.heartbeat = msg
            elif kind.startswith("MISSION_"):
                self.mission_msgs.append(msg)

    def run(self, seconds: float, each=None, until=None) -> bool:
        """Advance `seconds` of simulated time (each(): called before every tick, e.g. to stream
        setpoints); stops early and returns True once until() holds."""
        for _ in range(int(round(seconds * CLIENT_HZ))):
            self.tick(each)
            if until is not None and until():
                return True
        return until is None

    def command(self, cmd: int, *params, frame=None, each=None) -> int:
        """COMMAND_LONG (frame None) or COMMAND_INT (params 5, 6 as ints): the final ack's result."""
        p = list(params) + [math.nan if frame is None else 0] * (7 - len(params))
        self.acks.clear()
        if frame is None:
            self.tx.command_long_send(1, 1, cmd, 0, *p)
        else:
            self.tx.command_int_send(1, 1, frame, cmd, 0, 0, *p[:4], int(p[4]), int(p[5]), float(p[6]))
        ok = self.run(3.0, each=each, until=lambda: any(a.command == cmd and a.result != M.MAV_RESULT_IN_PROGRESS
                                                      for a in self.acks))
        assert ok, f"no ack for command {cmd}"
        return [a.result for a in self.acks if a.command == cmd][-1]

    def set_mode(self, main: int, sub: int = 0, each=None) -> int:
        return self.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub, each=each)

    # --- truth ------------------------------------------------------------------------------
    def pos(self) -> np.ndarray:
        return self.w.state().robot_pos_m[0].copy()

    def vel(self) -> np.ndarray:
        return self.w.state().robot_vel_m_s[0].copy()

    def quat_xyzw(self) -> np.ndarray:
        return self.w.state().robot_quat_xyzw[0].copy()

    def yaw_enu(self) -> float:
        x, y, z, w = self.quat_xyzw()
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def geo(self, enu) -> tuple[float, float, float]:
        from protocol.frames import enu_to_geodetic
        return enu_to_geodetic(enu, self.home.lat_deg, self.home.lon_deg, self.home.alt_m)

    def take_off(self, alt_m: float) -> None:
        assert self.run(2.0, until=lambda: bool(self.bank.armable(0)))
        assert self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert self.command(M.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                            self.home.alt_m + alt_m) == M.MAV_RESULT_ACCEPTED
        from sim.autopilot.api import FlightMode
        assert self.run(20.0, until=lambda: self.bank.mode[0] == FlightMode.LOITER)
        self.run(2.0)
