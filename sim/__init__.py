"""The simulated world: PyBullet quadrotors, tension-only cables, payload, wind, ground and
platforms (`sim.world`), each aircraft's PX4-style autopilot (`sim.autopilot`), the MAVLink
endpoint in front of it (`sim.mavlink`), and the robots' simulated sensors (`sim.sensors`).

It speaks to flight stacks only through the shared contracts in `protocol/` (MAVLink bytes,
sensor messages): it never imports `flightstack/`, and nothing in `flightstack/` imports it.
"""
