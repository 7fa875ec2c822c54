"""A small scripted PX4-like MAVLink peer for the link tests: it speaks MAVLink 2 with pymavlink
on the other end of a memory pipe (or UDP loopback), sends what PX4 sends (HEARTBEAT with PX4
custom modes, LOCAL_POSITION_NED, ATTITUDE_QUATERNION, HIGHRES_IMU, SYSTEM_TIME, ...) and answers
COMMAND_LONGs from a script."""
from __future__ import annotations


from pymavlink.dialects.v20 import common as M

from flightstack.link import open_link
from protocol import px4_modes
from protocol.transport import MemoryTransport

SYSID = 3
HOME = (47.397742, 8.545594, 488.0)


class FakePx4:
    """Scripted autopilot: `script[cmd]` is a list of responses, one per received COMMAND_LONG
    with that id; each response is a list of MAV_RESULTs to send back ([] = stay silent)."""

    def __init__(self, transport, sysid=SYSID, signing_key=None):
        self.mav = M.MAVLink(transport, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.transport = transport
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = 1
        self.script: dict[int, list] = {}
        self.received: list = []            # every decoded message from the link
        self.commands: list = []            # COMMAND_LONGs received
        self.armed, self.mode = False, px4_modes.custom_mode(px4_modes.MAIN_MANUAL)

    def pump(self):
        for m in self.mav.parse_buffer(self.transport.read()) or []:
            if m.get_msgId() < 0:
                continue
            self.received.append(m)
            if m.get_type() == "COMMAND_LONG":
                self.commands.append(m)
                todo = self.script.get(m.command)
                results = todo.pop(0) if todo else [M.MAV_RESULT_ACCEPTED]
                for r in results:
                    self.mav.command_ack_send(m.command, r, 50 if r == M.MAV_RESULT_IN_PROGRESS else 0, 0,
                                              m.get_srcSystem(), m.get_srcComponent())

    def heartbeat(self, base_mode=None, custom_mode=None):
        base = (px4_modes.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if self.armed else 0)) if base_mode is None else base_mode
        self.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                self.mode if custom_mode is None else custom_mode, M.MAV_STATE_STANDBY)

    def of_type(self, name):
        return [m for m in self.received if m.get_type() == name]


def _pair(**link_kw):
    vehicle_end, peer_end = MemoryTransport.pair()
    px4 = FakePx4(vehicle_end, signing_key=link_kw.pop("px4_key", None))
    link = open_link("memory://", SYSID, transport=peer_end, **link_kw)
    return px4, link


def _exchange(px4, link, t):
    link.poll(t)
    px4.pump()
    link.poll(t)
