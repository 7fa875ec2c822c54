"""The autopilot's two rates (EKF2_PREDICT_US): navigation modules every nav_every ticks, the
inner loop every tick."""
from __future__ import annotations

import numpy as np
import pytest

from sim.autopilot.bank import AutopilotBank
from tests.autopilot_sim import AF, QuadSim, takeoff


@pytest.mark.parametrize("predict_us, every", [(10000, 3), (8000, 2), (4000, 1)])
def test_navigation_modules_run_at_the_ekf2_rate(predict_us, every):
    """Position control, flight tasks, commander and HTE run every round(EKF2_PREDICT_US / 4 ms)
    ticks (their outputs change only on those ticks, at the rate that implies); the attitude
    and rate loops and the mixer change the motor commands every 250 Hz tick."""
    sim = QuadSim(2)
    bank = AutopilotBank(2, AF, 0.004, np.random.default_rng(5), sim.scale, sim.mass, 0.02, 488.0,
                         imu_noise=True, ekf2_predict_us=predict_us)
    assert bank.nav_every == every and bank.params[0].get("EKF2_PREDICT_US") == predict_us
    bank.update(0.0, sim.state())
    takeoff(sim, bank, 5.0)                                   # in the air, every module active
    ticks, prev, changed_nav, changed_cmd = 500, None, [], []
    k0 = bank._tick
    for k in range(ticks):
        sim.step()
        sim.step()
        cmd = bank.update(sim.t, sim.state()).copy()
        sim.set_cmd(cmd)
        out = (bank.acc_sp_m_s2.copy(), bank.att_sp_wxyz.copy(), bank.est.pos_m.copy(), bank.hte.hover_thrust.copy(),
               cmd)
        if prev is not None:
            changed_nav.append(not all(np.array_equal(a, b) for a, b in zip(out[:4], prev[:4])))
            changed_cmd.append(not np.array_equal(out[4], prev[4]))
        prev = out
    nav_ticks = [(k0 + k) % every == 0 for k in range(1, ticks)]
    assert changed_nav == nav_ticks                           # exactly on its own ticks
    rate_hz = sum(changed_nav) / ((ticks - 1) * 0.004)
    assert rate_hz == pytest.approx(250.0 / every, rel=0.01)
    assert bank.nav_dt_s == pytest.approx(every * 0.004)
    if every == 2:
        assert rate_hz == pytest.approx(1e6 / predict_us, rel=0.01)   # a whole number of ticks
    assert all(changed_cmd)                                   # inner loop: every tick
    with pytest.raises(ValueError):                           # outside PX4's range: refused
        AutopilotBank(1, AF, 0.004, np.random.default_rng(0), np.ones(1), np.ones(1), 0.0, 0.0, ekf2_predict_us=500)
