"""The EKF-origin gate of the INIT phase (`controller.ekf_origin`).

The stack flies in the mission's ENU frame around `home` and takes its own position from
LOCAL_POSITION_NED, whose origin is the autopilot's EKF origin. On real PX4 that is where the
vehicle got its first GNSS fix, so every robot's position would be off by its own start offset.
`check`: arm only once the autopilot's GPS_GLOBAL_ORIGIN lies within
`controller.ekf_origin_tolerance_m` of the mission home. `set`: also send SET_GPS_GLOBAL_ORIGIN
(the mission home) until it does. PX4 answers SET_GPS_GLOBAL_ORIGIN with GPS_GLOBAL_ORIGIN at
once, but with the origin EKF2 had before it handled the command, so the gate asks again
(MAV_CMD_REQUEST_MESSAGE) every ORIGIN_RETRY_S until the answer matches.
"""
from __future__ import annotations

import math
from typing import Optional

from flightstack.link.base import AutopilotLink, PendingCommand
from mission.schema import Mission
from protocol import frames
from protocol.mav_enums import MavResult

ORIGIN_RETRY_S = 1.0     # a new request (and, with `set`, SET_GPS_GLOBAL_ORIGIN) this often until it matches


class OriginGate:
    """Per robot: is the autopilot's EKF origin the mission home? `update(now_s, link)` returns
    True when arming may go on (always with `off`); `state` and `text` say why not."""

    def __init__(self, mission: Mission):
        c = mission.controller
        h = mission.home
        self.mode: str = c.ekf_origin
        self.tolerance_m = float(c.ekf_origin_tolerance_m)
        self.home = (float(h.lat_deg), float(h.lon_deg), float(h.alt_m))
        self.offset_m = math.nan          # distance of the autopilot's origin from the home (NaN: unknown)
        self.state = "ok" if self.mode == "off" else "unknown"   # unknown, none, no_answer, unsupported, far, ok
        self.text = ""
        self.sets_sent = 0                # SET_GPS_GLOBAL_ORIGIN messages sent
        self._next_s = -math.inf
        self._request: Optional[PendingCommand] = None
        self.changed = False              # `text` has a new state since the agent last took it

    def update(self, now_s: float, link: AutopilotLink) -> bool:
        if self.mode == "off":
            return True
        if self.state == "unsupported":                 # the link cannot send the origin: for good
            return False
        origin = link.telemetry.ekf_origin_geodetic
        if origin is not None:
            e, n, u = (float(v) for v in frames.geodetic_to_enu(*origin, *self.home))
            self.offset_m = math.sqrt(e * e + n * n + u * u)
            if self.offset_m <= self.tolerance_m:
                self._set("ok", f"EKF origin {self.offset_m:.3f} m from the mission home: ok")
                return True
        req = self._request
        if origin is None:
            if req is not None and req.done and req.error is not None:     # lost or not possible: asked again
                self._set("no_answer", f"EKF origin unknown ({req.error}): not arming")
            elif req is not None and req.done and req.result == MavResult.DENIED:
                self._set("none", "EKF origin unknown (the autopilot has none yet): not arming")
            else:
                self._set("unknown", "EKF origin unknown (asked GPS_GLOBAL_ORIGIN): not arming")
        else:
            act = "setting it to the home (SET_GPS_GLOBAL_ORIGIN)" if self.mode == "set" else "not arming"
            self._set("far", f"EKF origin ({origin[0]:.7f}, {origin[1]:.7f}, {origin[2]:.3f} m) is "
                             f"{self.offset_m:.3f} m from the mission home (tolerance {self.tolerance_m:g} m): {act}")
        if now_s >= self._next_s:
            self._next_s = now_s + ORIGIN_RETRY_S
            if self.mode == "set":
                if not link.set_ekf_origin(now_s, *self.home):
                    self._set("unsupported", f"{type(link).__name__} cannot send SET_GPS_GLOBAL_ORIGIN: not arming "
                                             f"(controller.ekf_origin set)")
                    return False
                self.sets_sent += 1
            if req is None or req.done:
                self._request = link.request_ekf_origin(now_s)
        return False

    def _set(self, state: str, text: str) -> None:
        if state != self.state or not self.text:
            self.changed = True
        self.state, self.text = state, text

    def take_change(self) -> Optional[str]:
        """The text of a new state (once), else None: the agent notes each state change."""
        if not self.changed:
            return None
        self.changed = False
        return self.text
