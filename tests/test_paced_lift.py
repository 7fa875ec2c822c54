"""The paced lift (controller.takeoff.paced_lift_lead_m): SlotTakeoff's setpoint leads a robot
held by a resting payload by at most the lead, its reference waits for the perceived lift-off
and is re-timed to it (docs/CONTROL.md "Paced lift")."""
import math

import pytest

from flightstack.manoeuvres import SlotTakeoff
from mission.schema import TakeoffControl


def _paced(**kw) -> SlotTakeoff:
    cfg = TakeoffControl(hold_position=True, pretension_fraction=0.3, pretension_speed_m_s=0.1, handover_rise_m=0.5,
                         paced_lift_lead_m=0.2, **kw)
    tk = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02)
    tk.stage, tk.z_sp_m, tk.felt = "hold", 1.5, True
    return tk


def test_paced_lift_waits_for_the_perceived_liftoff_then_re_times_the_reference():
    tk = _paced()
    for k in range(50):                                   # at rest before 9 s: the payload seen at 0.125 m
        tk.setpoint(8.0 + 0.02 * k, [0.0, 0.0, 1.5], 5.0, 0.125, engaged=True, payload_z_m=0.125, vz_m_s=0.0)
    assert tk.reference_delay_s(8.9) == 0.0
    for k in range(100):                                  # 9-11 s: held by the resting payload at 1.5 m
        t = 9.0 + 0.02 * k
        noisy = 0.125 + (0.15 if k % 10 == 0 else 0.0)    # single camera outliers do not count
        sp = tk.setpoint(t, [0.0, 0.0, 1.5], 8.0, 0.125, engaged=True, payload_z_m=noisy, vz_m_s=0.05)
        assert tk.stage == "lift" and not tk.lifted
        assert sp.position_m[2] == pytest.approx(1.7)     # here + lead, however long it waits
        assert sp.velocity_m_s[2] == 0.0
    assert tk.reference_delay_s(11.0) == pytest.approx(2.0)
    n = 0
    while not tk.lifted:                                  # the payload seen 0.3 m up: 0.1 m after ~0.3 s x ln(1.5)
        sp = tk.setpoint(11.0 + 0.02 * n, [0.0, 0.0, 1.53], 11.0, 0.125, engaged=True, payload_z_m=0.425, vz_m_s=0.05)
        n += 1
    assert 5 <= n <= 10 and sp.position_m[2] == pytest.approx(1.53)          # holds where it is
    t_lo = 11.0 + 0.02 * (n - 1)
    assert tk.reference_delay_s(30.0) == pytest.approx(t_lo - 9.0)           # fixed for the rest of the flight
    sp = tk.setpoint(12.0, [0.0, 0.0, 1.6], 11.0, 0.425, engaged=True, payload_z_m=0.4, payload_ref_vz_m_s=0.6)
    assert sp.position_m[2] == pytest.approx(1.53 + 0.3) and sp.velocity_m_s[2] == pytest.approx(0.6)
    assert not tk.done
    tk.setpoint(12.5, [0.0, 0.0, 2.0], 11.0, 0.63, engaged=True, payload_z_m=0.6, payload_ref_vz_m_s=0.8)
    assert tk.done                                        # the re-timed reference rose 0.505 m


def test_paced_lift_own_climb_on_a_taut_cable_or_the_wait_count_as_liftoff():
    tk = _paced()
    tk.setpoint(8.9, [0.0, 0.0, 1.5], 5.0, 0.125, engaged=True)          # payload never seen
    for k in range(10):
        tk.setpoint(9.0 + 0.02 * k, [0.0, 0.0, 1.5], 8.0, 0.125, engaged=True, vz_m_s=0.08)
    assert not tk.lifted                                                 # 0.08 m/s: under 0.12
    seen = _paced()
    seen.setpoint(8.9, [0.0, 0.0, 1.5], 5.0, 0.125, engaged=True, payload_z_m=0.125)
    for k in range(20):                                                  # the payload seen at rest: its word counts
        seen.setpoint(9.0 + 0.02 * k, [0.0, 0.0, 1.5], 8.0, 0.125, engaged=True, payload_z_m=0.125, vz_m_s=0.3)
    assert not seen.lifted
    slack = _paced()
    slack.setpoint(8.9, [0.0, 0.0, 1.5], 5.0, 0.125, engaged=True)
    for k in range(20):                                                  # a slack cable: climbing proves nothing
        slack.setpoint(9.0 + 0.02 * k, [0.0, 0.0, 1.5], 0.5, 0.125, engaged=True, vz_m_s=0.3)
    assert not slack.lifted
    for k in range(20):
        tk.setpoint(9.2 + 0.02 * k, [0.0, 0.0, 1.52], 8.0, 0.125, engaged=True, vz_m_s=0.3)
        if tk.lifted:
            break
    assert tk.lifted and 0.2 < tk.reference_delay_s(20.0) < 0.35          # ~0.1 s x ln(3) after the climb began
    late = _paced(liftoff_wait_max_s=1.0)
    for k in range(60):
        late.setpoint(9.0 + 0.02 * k, [0.0, 0.0, 1.5], 8.0, 0.125, engaged=True)
    assert late.lifted and late.reference_delay_s(20.0) == pytest.approx(1.0)


def test_without_paced_lift_the_reference_is_not_delayed():
    cfg = TakeoffControl(hold_position=True, pretension_fraction=0.3, pretension_speed_m_s=0.1, handover_rise_m=0.5)
    tk = SlotTakeoff(cfg, [0.0, 0.0, 0.05], 1.3, 2.5, 3.0, 9.0, 0.02)
    tk.stage, tk.z_sp_m, tk.felt = "hold", 1.5, True
    tk.setpoint(8.9, [0.0, 0.0, 1.5], 5.0, 0.125, engaged=True, payload_z_m=0.125)
    sp = tk.setpoint(10.0, [0.0, 0.0, 1.5], 8.0, 0.425, engaged=True, payload_z_m=0.125, payload_ref_vz_m_s=0.6)
    assert tk.reference_delay_s(10.0) == 0.0 and not tk.paced
    assert sp.position_m[2] == pytest.approx(1.8) and sp.velocity_m_s[2] == 0.0   # the shared reference's rise


def test_paced_lift_needs_a_pretension():
    from pydantic import ValidationError
    with pytest.raises(ValidationError, match="paced_lift_lead_m needs pretension_fraction"):
        TakeoffControl(hold_position=True, paced_lift_lead_m=0.2)
    with pytest.raises(ValidationError, match="paced_lift_lead_m"):
        TakeoffControl(hold_position=True, pretension_fraction=0.3, paced_lift_lead_m=-1.0)
