# Airframe parameters of the swarmlift quadrotor (the paper's class: a ~650 mm quad carrying
# 2 kg of stable payload, with LiDAR, fisheye camera, GNSS and companion computer).
# The URDF beside this file (quadrotor.urdf) carries the same mass and inertia; sim/bodies.py
# checks the two agree when it loads the URDF. Capability check: max thrust 4 x 22 N = 88 N;
# hovering with its own 2.6 kg needs 29 % of it, with the paper's 2 kg payload share 51 %
# (PX4 wants hover <= ~60 % for attitude authority): "2 kg stable payload per robot".
mass_kg: 2.6            # frame 1.1 kg + 4 motors/ESCs/props 0.6 + 6S 5 Ah battery 0.65 + Livox MID-360 0.27 (datasheet 265 g) + computer/GNSS 0.2 (typical 650 mm class build)
inertia_kg_m2: [0.060, 0.060, 0.110]   # point masses/boxes for the build above (motors at 0.325 m, arms as rods, battery box) give ~0.05/0.05/0.09; rounded up for wiring, landing gear and GNSS mast
arm_length_m: 0.325     # motor axis to centre: 650 mm wheelbase, X configuration
k_f: 2.72e-5            # thrust coefficient N/(rad/s)^2: 22 N per rotor at 900 rad/s (15x5 prop on a 4114 400 kV motor, 6S, manufacturer thrust table ~2.2 kgf)
k_m: 4.35e-7            # yaw torque coefficient N m/(rad/s)^2: k_m/k_f = 0.016 m, typical for 15" props (0.01-0.02 m in published rotor tables)
motor_time_constant_s: 0.033   # first-order motor lag, measured on similar 4114 motors (30-40 ms)
max_rotor_speed_rad_s: 900.0   # ~8600 rpm: 400 kV x 22.2 V nominal 6S x ~0.95 loaded
min_rotor_speed_rad_s: 120.0   # idle when armed (PX4 PWM_MIN idle)
rotor_drag_coefficient: 0.12   # rotor (induced, "H-force") drag N/(m/s) per rotor per unit thrust fraction, linear in airspeed: 0.14 N/(m/s) at hover
body_drag_area_m2: [0.06, 0.06, 0.12]  # C_d*A of the body per axis (m^2) for quadratic drag: ~0.05 m^2 side area x C_d 1.1; ~0.1 m^2 top (without prop discs) x 1.2
cable_attach_offset_m: [0.0, 0.0, -0.12]  # cable hook under the body, FLU (gripper below the battery)
collision_radius_m: 0.52  # prop-tip envelope: arm 0.325 m + 15" prop radius 0.19 m; robot-robot collision counting (centres closer than 1.04 m)
