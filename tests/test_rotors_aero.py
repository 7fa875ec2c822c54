"""Rotor model (lag, k_f w^2, yaw torque, saturation, failures) and drag against the local wind."""
import math

import numpy as np
import pytest

from mission.loader import parse_mission
from sim.aero import AIR_DENSITY_KG_M3, DragModel
from sim.airframe import load_airframe
from sim.rotors import RotorBank
from sim.world import World

AF = load_airframe("quadrotor")
G = 9.81


def test_motor_lag_first_order_and_saturation():
    dt = 0.002
    rb = RotorBank(AF, 2, dt)
    rb.set_commands(np.array([[1.0] * 4, [2.0, -1.0, np.nan, 0.25]]))
    steps = int(round(AF.motor_time_constant_s / dt))
    for _ in range(steps):
        rb.step()
    frac = 1 - math.exp(-steps * dt / AF.motor_time_constant_s)
    assert rb.speed_rad_s[0, 0] == pytest.approx(AF.max_rotor_speed_rad_s * frac, rel=1e-9)
    for _ in range(2000):
        rb.step()
    assert rb.speed_rad_s[1, 0] == pytest.approx(AF.max_rotor_speed_rad_s)   # cmd 2 saturates at w_max
    assert rb.speed_rad_s[1, 1] == 0.0 and rb.speed_rad_s[1, 2] == 0.0        # negative / NaN -> 0
    assert rb.speed_rad_s[1, 3] == pytest.approx(AF.max_rotor_speed_rad_s * 0.5)  # thrust = cmd * max


def test_thrust_and_yaw_torque_per_rotor():
    rb = RotorBank(AF, 1, 0.002, thrust_scale=np.array([0.8]))
    rb.set_commands(np.array([[0.5, 0.5, 0.5, 0.5]]))
    rb.settle()
    wr = rb.step()[0]
    t_max = 0.8 * AF.k_f * AF.max_rotor_speed_rad_s ** 2
    assert wr[2] == pytest.approx(4 * 0.5 * t_max, rel=1e-12)                # F_z = sum k_f w^2
    assert np.allclose(wr[[0, 1, 3, 4, 5]], 0.0, atol=1e-12)                  # balanced
    rb.set_commands(np.array([[0.5, 0.5, 0.3, 0.3]]))                        # CCW rotors (1, 2) faster
    rb.settle()
    wr = rb.step()[0]
    w2 = rb.speed_rad_s[0] ** 2
    assert wr[5] == pytest.approx(-0.8 * AF.k_m * (w2[0] + w2[1] - w2[2] - w2[3]), rel=1e-12)
    assert wr[5] < 0                                                          # yaws clockwise (ENU)
    rb.set_commands(np.array([[0.6, 0.4, 0.4, 0.6]]))                        # right side (1, 4) faster
    rb.settle()
    assert rb.step()[0][3] < 0                                                # rolls right: tau_x < 0


def test_motor_failure_spins_down():
    rb = RotorBank(AF, 1, 0.002)
    rb.set_commands(np.full((1, 4), 0.5))
    rb.settle()
    rb.fail(0, 3)
    for _ in range(500):
        rb.step()
    rb.set_commands(np.full((1, 4), 0.5))     # commands cannot revive it
    rb.step()
    assert rb.speed_rad_s[0, 2] < 1e-3 * AF.max_rotor_speed_rad_s
    assert rb.speed_rad_s[0, 0] == pytest.approx(AF.max_rotor_speed_rad_s * math.sqrt(0.5))
    with pytest.raises(ValueError):
        rb.fail(0, 5)


def test_drag_model_formulas():
    m = parse_mission({"name": "d", "payload": {"mass_kg": 3.0, "size_m": [0.4, 0.3, 0.2]}, "robots": {"count": 1}})
    dm = DragModel(AF, 1, m.payload)
    v = np.array([[4.0, 0.0, -2.0], [3.0, 0.0, 0.0]])
    f = dm.body_force(v, np.array([2.0]))
    sp = math.hypot(4.0, 2.0)
    cda = np.array(AF.body_drag_area_m2)
    assert f[0, 0] == pytest.approx(-0.5 * AIR_DENSITY_KG_M3 * cda[0] * 4.0 * sp - AF.rotor_drag_coefficient * 2.0 * 4.0)
    assert f[0, 2] == pytest.approx(+0.5 * AIR_DENSITY_KG_M3 * cda[2] * 2.0 * sp)   # no rotor drag along z
    assert f[1, 0] == pytest.approx(-0.5 * AIR_DENSITY_KG_M3 * 1.05 * 0.3 * 0.2 * 9.0)  # payload C_d A v^2/2


class SteadyWind:
    def __init__(self, v):
        self.v = np.asarray(v, dtype=float)

    def sample(self, t_s, positions_m):
        return np.tile(self.v, (len(positions_m), 1))


def one_robot(z=20.0, **robot):
    return parse_mission({"name": "one", "payload": {"mass_kg": 3.0, "start_m": [50, 0, 0]},
                          "robots": {"list": [{"start_m": [0, 0, z], "attached": False, **robot}]}})


def test_hover_in_steady_wind_feels_rotor_and_body_drag():
    w = World(one_robot(), autopilot=None, wind=SteadyWind([5.0, 0.0, 0.0]))
    cmd = w.hover_command()
    w.set_motor_commands(cmd, settle=True)
    w.step(25)
    ax = w.state().robot_accel_m_s2[0, 0]
    v = w.state().robot_vel_m_s[0, 0]
    w.close()
    air = v - 5.0
    expected = (-0.5 * AIR_DENSITY_KG_M3 * AF.body_drag_area_m2[0] * air * abs(air)
                - AF.rotor_drag_coefficient * 4 * cmd[0, 0] * air) / AF.mass_kg
    assert ax > 0.3                                   # pushed downwind
    assert ax == pytest.approx(expected, rel=0.02)


def test_falling_robot_quadratic_drag():
    w = World(one_robot(z=80.0), autopilot=None, wind=None)
    w.step(1000)                                       # 2 s of free fall, motors off
    s = w.state()
    w.close()
    vz = s.robot_vel_m_s[0, 2]
    expected = -G + 0.5 * AIR_DENSITY_KG_M3 * AF.body_drag_area_m2[2] * vz * vz / AF.mass_kg
    assert vz < -14.0
    assert s.robot_accel_m_s2[0, 2] == pytest.approx(expected, rel=0.01)
    assert s.robot_accel_m_s2[0, 2] > -G + 0.5        # drag is significant at this speed


class ShearWind:
    """Wind growing with height: u = 0.5 z (m/s)."""

    def __init__(self):
        self.calls = 0

    def sample(self, t_s, positions_m):
        self.calls += 1
        out = np.zeros_like(positions_m)
        out[:, 0] = 0.5 * positions_m[:, 2]
        return out


def test_wind_is_sampled_at_each_body_at_50_hz():
    robots = [{"start_m": [0, 0, 4.0], "attached": False}, {"start_m": [3, 0, 10.0], "attached": False}]
    m = parse_mission({"name": "shear", "payload": {"mass_kg": 3.0, "start_m": [20, 0, 0]}, "robots": {"list": robots}})
    wind = ShearWind()
    w = World(m, autopilot=None, wind=wind)
    w.hold_robots([0, 1])
    w.step(100)                                   # 0.2 s
    s = w.state()
    w.close()
    assert wind.calls == 10
    assert s.wind_m_s[:, 0] == pytest.approx([2.0, 5.0])


@pytest.mark.parametrize("cmd,axis", [([0.32, 0.32, 0.26, 0.26], 2),    # CCW rotors faster: yaw
                                      ([0.32, 0.26, 0.26, 0.32], 0)])   # right rotors faster: roll
def test_applied_torque_turns_the_body_the_right_way(cmd, axis):
    w = World(one_robot(), autopilot=None, wind=None)
    w.set_motor_commands(np.array([cmd]), settle=True)
    tau = w.rotors.step()[0, 3:6]                  # body wrench the world applies (rotor speeds settled)
    w.rotors.settle()
    w.step(25)                                     # 0.05 s
    s = w.state()
    w.close()
    inertia = np.array(AF.inertia_kg_m2)
    expected = tau / inertia * 0.05
    assert expected[axis] < 0                      # clockwise yaw / right roll are negative in FLU
    assert s.robot_omega_rad_s[0, axis] == pytest.approx(expected[axis], rel=0.03)
    others = [k for k in range(3) if k != axis]
    assert np.abs(s.robot_omega_rad_s[0, others]).max() < 0.02 * abs(expected[axis])
