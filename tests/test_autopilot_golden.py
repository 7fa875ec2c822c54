"""Golden trajectory of the whole autopilot on the test integrator (tests/autopilot_sim.py).

A scripted 16 s lockstep flight of four vehicles with estimator noise on: arm and takeoff;
offboard position (vehicle 0), velocity + yaw rate (1, carrying +1.5 kg so the HTE learns a
cable share), acceleration (2) setpoints; a gain change in flight; the stream stops for 2
(offboard-loss failsafe) while 0 lands and disarms; vehicle 3 loses motor 1 at 11 s (the mixer
saturates and desaturates). Every `EVERY` ticks the bank's published outputs are stored:
motor commands, the estimate, the position/velocity/acceleration setpoints, attitude and rate
setpoints, collective thrust, hover thrust, mode / landed state / armed.

tests/golden/autopilot_flight.json was recorded from the code before the autopilot's numpy
twins were removed, and re-recorded for PX4's hover-thrust filter and full bumpless transfer
(an intended change; `python -m tests.test_autopilot_golden --record` rewrites it). The check is
at 1e-9: a pure refactor reproduces it (bit for bit, in fact); a real change of a control law,
an estimator draw order, a rate or a parameter default moves these numbers by far more within
a few ticks and breaks it. Re-record only for an intended behaviour change, and say so.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from sim.autopilot.api import FlightMode, OffboardSetpoint
from tests.autopilot_sim import fly, make

GOLDEN = Path(__file__).parent / "golden" / "autopilot_flight.json"
EVERY = 100                     # ticks between samples (0.4 s)
TOL = 1e-9

_FIELDS = ("motor_cmd", "position_m", "velocity_m_s", "acceleration_m_s2", "quaternion_wxyz", "body_rates_rad_s",
           "pos_sp_m", "vel_sp_m_s", "acc_sp_m_s2", "att_sp_wxyz", "rate_sp_rad_s", "thrust_sp", "hover_thrust",
           "mode", "landed_state", "armed")


def _sample(bank) -> dict:
    e = bank.estimates()
    vals = {"motor_cmd": bank.motor_cmd, "position_m": e.position_m, "velocity_m_s": e.velocity_m_s,
            "acceleration_m_s2": e.acceleration_m_s2, "quaternion_wxyz": e.quaternion_wxyz,
            "body_rates_rad_s": e.body_rates_rad_s, "pos_sp_m": bank.pos_sp_m, "vel_sp_m_s": bank.vel_sp_m_s,
            "acc_sp_m_s2": bank.acc_sp_m_s2, "att_sp_wxyz": bank.att_sp_wxyz, "rate_sp_rad_s": bank.rate_sp_rad_s,
            "thrust_sp": bank.thrust_sp, "hover_thrust": bank.hover_thrust, "mode": bank.mode,
            "landed_state": bank.landed_state, "armed": bank.armed}
    return {k: [None if (isinstance(x, float) and math.isnan(x)) else x
                for x in np.asarray(vals[k], dtype=float).ravel().tolist()] for k in _FIELDS}


def run_scenario(tweak=None) -> list[dict]:
    """The scripted flight; tweak(bank), if given, runs right after construction."""
    sim, bank = make(4, seed=7, gnss=0.02, imu_noise=True, extra_mass_kg=[0.0, 1.5, 0.0, 0.0])
    if tweak is not None:
        tweak(bank)
    samples, tick = [], [0]
    failed = {"on": False}
    streams = {0: OffboardSetpoint(position_m=(1.5, -1.0, 3.0)),
               1: OffboardSetpoint(velocity_m_s=(0.6, 0.2, 0.1), yaw_rate_rad_s=0.4),
               2: OffboardSetpoint(acceleration_m_s2=(0.0, 0.8, 0.0))}
    live = {0: True, 1: True, 2: True}

    def each_tick(t):
        for i, sp in streams.items():
            if live[i]:
                bank.set_offboard_setpoint(i, sp, t)

    def run(seconds):
        for _ in range(int(round(seconds / 0.004))):
            fly(sim, bank, 0.004, each_tick)
            if failed["on"]:
                sim.w_cmd[3, 0] = 0.0                 # motor 1 of vehicle 3 dead
            tick[0] += 1
            if tick[0] % EVERY == 0:
                samples.append({"tick": tick[0], **_sample(bank)})

    for i in range(4):
        bank.arm(i)
        bank.takeoff(i, None if i != 3 else 3.0)
    run(5.0)
    for i in range(3):
        assert bank.set_mode(i, FlightMode.OFFBOARD) == 0
    run(2.0)
    bank.land(0)
    bank.params[1].set("MC_ROLL_P", 5.0)
    bank.params[2].set("MPC_XY_VEL_P_ACC", 2.4)
    run(1.0)
    live[2] = False                                   # stream stops: failsafe after COM_OF_LOSS_T
    run(3.0)
    failed["on"] = True
    run(5.0)
    return samples


def _compare(got: list[dict], want: list[dict]) -> None:
    assert [s["tick"] for s in got] == [s["tick"] for s in want]
    for g, w in zip(got, want):
        for k in _FIELDS:
            a = np.array([np.nan if x is None else x for x in g[k]])
            b = np.array([np.nan if x is None else x for x in w[k]])
            np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL, err_msg=f"tick {g['tick']} {k}")


def test_autopilot_reproduces_the_golden_flight():
    want = json.loads(GOLDEN.read_text())
    got = json.loads(json.dumps(run_scenario()))
    _compare(got, want["samples"])
    # the scenario really went through its phases (so the golden numbers cover them)
    modes = {(i, m) for s in got for i, m in enumerate(s["mode"])}
    assert {(0, FlightMode.OFFBOARD), (0, FlightMode.LAND), (2, FlightMode.OFFBOARD), (3, FlightMode.LOITER)} <= modes
    last = got[-1]
    assert last["armed"][0] == 0.0                         # vehicle 0 landed and auto-disarmed
    assert last["mode"][2] == FlightMode.LOITER            # vehicle 2: offboard-loss failsafe hold
    assert last["mode"][1] == FlightMode.OFFBOARD
    assert max(last["motor_cmd"][12:16]) == 1.0            # vehicle 3 on three motors: saturated


def test_golden_check_catches_a_small_change():
    """The 1e-9 check is not vacuous: MPC_Z_VEL_P_ACC 0.1 % higher (4.0 -> 4.004) on one vehicle
    already breaks it."""
    want = json.loads(GOLDEN.read_text())
    got = json.loads(json.dumps(run_scenario(lambda b: b.params[3].set("MPC_Z_VEL_P_ACC", 4.004))))
    try:
        _compare(got, want["samples"])
    except AssertionError as e:
        assert "tick" in str(e)
    else:
        raise AssertionError("a 0.1 % gain change went unnoticed")


if __name__ == "__main__":
    if "--record" in sys.argv:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps({"doc": "tests/test_autopilot_golden.py", "every_ticks": EVERY,
                                      "samples": run_scenario()}, separators=(",", ":")) + "\n")
        print("wrote", GOLDEN)
