"""Real PX4 firmware in the loop: the world as PX4's simulator (bridge.py: the simulator MAVLink
API over TCP 4560+N, lockstep), PX4 SITL processes (runtime.py), swarmlift's airframe for PX4
(params.py) and the sensor messages (hil.py). docs/PX4.md."""
