"""The simulated world: PyBullet quadrotors, tension-only cables, payload, wind, ground and
platforms (`sim.world`), each aircraft's PX4-style autopilot (`sim.autopilot`), the MAVLink
endpoint in front of it (`sim.mavlink`), and the robots' simulated sensors (`sim.sensors`).

Nothing in `flightstack/` may import this package.
"""
