"""The per-robot flight stack a companion computer runs: mission goals, ruckig reference,
local perception, the dissipative outer loop, acceleration setpoints over MAVLink.

Rule: nothing here imports `sim` or reads simulator ground truth. Inputs are this robot's
autopilot link (`flightstack.link`) and its own sensor messages (`protocol.messages`).
"""
