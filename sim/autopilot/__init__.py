"""PX4-style autopilot, one module per job (commander, position control, attitude control,
rate control, mixer, hover-thrust estimator, state estimator, parameters), vectorised across
all vehicles of a world with numpy (struct of arrays, one row per vehicle)."""
