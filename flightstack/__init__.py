"""The per-robot flight stack a companion computer runs: mission goals, ruckig reference,
local perception, the dissipative outer loop, acceleration setpoints over MAVLink.
Per robot: plan.py (what the stack derives from the mission, built once) feeds the reference,
the outer loop and agent.py (tick: poll -> perceive -> phase machine; manoeuvres.py).

Rule: nothing here imports `sim` or reads simulator ground truth. Inputs are this robot's
autopilot link (`flightstack.link`) and its own sensor messages (`protocol.messages`).
"""
