"""PX4-compatible MAVLink 2 vehicle side: `endpoint.VehicleEndpoint` (one per simulated vehicle)
over `transport.UdpTransport` (PX4 SITL ports) or `transport.MemoryTransport` (lockstep).
See docs/MAVLINK.md."""
