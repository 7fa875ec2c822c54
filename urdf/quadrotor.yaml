# Airframe parameters of the swarmlift quadrotor (the paper's class: a ~650 mm quad carrying
# 2 kg of stable payload, with LiDAR, fisheye camera, GNSS and companion computer).
# The URDF beside this file (quadrotor.urdf) carries the same mass and inertia; sim/airframe.py
# loads this file and checks the two agree.
mass_kg: 2.6            # frame 1.1 kg + 4 motors/ESCs/props 0.6 + 6S 5 Ah battery 0.65 + MID360 0.27 + computer/GNSS 0.2 (typical 650 mm class build)
inertia_kg_m2: [0.060, 0.060, 0.110]   # solid-box estimate for the mass distribution above (arms + battery)
arm_length_m: 0.325     # motor axis to centre: 650 mm wheelbase, X configuration
k_f: 2.72e-5            # thrust coefficient N/(rad/s)^2: 22 N per rotor at 900 rad/s (15x5 prop on a 4114 400 kV motor, 6S, manufacturer thrust table)
k_m: 4.35e-7            # yaw torque coefficient N m/(rad/s)^2: k_m/k_f = 0.016 m, typical for 15" props
motor_time_constant_s: 0.033   # first-order motor lag, measured on similar 4114 motors (30-40 ms)
max_rotor_speed_rad_s: 900.0   # ~8600 rpm at full throttle on 6S
min_rotor_speed_rad_s: 120.0   # idle when armed (PX4 PWM_MIN idle)
rotor_drag_coefficient: 0.12   # rotor (induced) drag N/(m/s) per rotor per unit thrust fraction, linear in airspeed
body_drag_area_m2: [0.06, 0.06, 0.12]  # C_d*A of the body per axis (m^2) for quadratic drag
cable_attach_offset_m: [0.0, 0.0, -0.12]  # cable hook under the body, FLU
collision_radius_m: 0.45  # prop tip envelope radius used for robot-robot collision counting
