"""PX4-compatible MAVLink 2 vehicle side: `endpoint.VehicleEndpoint` (one per simulated vehicle)
over `transport.UdpTransport` (PX4 SITL ports) or `protocol.transport.MemoryTransport` (lockstep).
`snapshot` is the NED/FRD view of the autopilot's state, `telemetry` the streams built from it,
`commands`/`params`/`offboard` the inbound protocols. See docs/MAVLINK.md."""
