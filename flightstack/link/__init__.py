"""Autopilot links: one interface (`base.AutopilotLink`), two implementations chosen by URL
(`open_link`): pymavlink (memory:// for lockstep, udp://, udpin://, serial://) and MAVSDK 4.x
(mavsdk+udp://... for a real PX4 in real time)."""

from protocol.transport import ByteTransport

from .base import AutopilotLink, ForeignSource, LinkTelemetry, PendingCommand
from .factory import open_link

__all__ = ["AutopilotLink", "ForeignSource", "LinkTelemetry", "PendingCommand", "ByteTransport", "open_link"]
