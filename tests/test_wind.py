"""Wind field: steady wind, Beaufort, Dryden statistics and spectra, gusts, frozen field, determinism."""
import math

import numpy as np
import pytest
import scipy.signal

from mission.schema import Gust, Wind
from sim.wind import (KT_M_S, WindField, beaufort_speed_m_s, dryden_low_altitude, dryden_psd,
                      steady_wind_m_s)

FS_HZ = 50.0
H_M = 3.048          # 10 ft: shortest scales, so 2000 s holds ~900 u correlation times


def test_steady_wind_direction_is_towards_compass():
    east = steady_wind_m_s(Wind(speed_m_s=5.0, direction_deg=90.0, turbulence="none"))
    north = steady_wind_m_s(Wind(speed_m_s=5.0, direction_deg=0.0, turbulence="none"))
    sw = steady_wind_m_s(Wind(speed_m_s=2.0, direction_deg=225.0, turbulence="none"))
    np.testing.assert_allclose(east, [5.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(north, [0.0, 5.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(sw, [-math.sqrt(2), -math.sqrt(2), 0.0], atol=1e-12)


def test_beaufort_uses_band_midpoint():
    assert beaufort_speed_m_s(4) == pytest.approx(6.7)
    assert beaufort_speed_m_s(0) == pytest.approx(0.1)
    assert beaufort_speed_m_s(6) == pytest.approx(12.3)
    w = WindField(Wind(beaufort=4, direction_deg=0.0, turbulence="none"), np.random.default_rng(0), 0.02)
    v = w.sample(12.3, np.array([[0.0, 0.0, 5.0], [30.0, -4.0, 20.0]]))
    np.testing.assert_allclose(v, [[0.0, 6.7, 0.0]] * 2, atol=1e-12)


def test_dryden_low_altitude_constants():
    # Hand-computed from MIL-F-8785C: h = 100 ft -> L_u = 100 / 0.2593^1.2 = 505.2 ft, sigma_u/sigma_w = 1.716.
    w20 = 30.0 * KT_M_S
    (lu, lv, lw), (su, sv, sw) = dryden_low_altitude(100 * 0.3048, w20)
    assert lu / 0.3048 == pytest.approx(505.17, rel=1e-3)
    assert lv == lu and lw / 0.3048 == pytest.approx(100.0)
    assert sw == pytest.approx(0.1 * w20) and su / sw == pytest.approx(1.7158, rel=1e-4)
    # 0.177 + 0.000823 * 1000 = 1: the model joins the medium-altitude one (L = h, sigma_u = sigma_w).
    (lu, _, lw), (su, _, sw) = dryden_low_altitude(1000 * 0.3048, w20)
    assert lu == pytest.approx(lw) and su == pytest.approx(sw)
    # Below 10 ft the scales are clamped.
    assert dryden_low_altitude(0.5, w20)[0][0] == pytest.approx(dryden_low_altitude(3.048, w20)[0][0])


@pytest.fixture(scope="module")
def long_series():
    """2000 s at 50 Hz of moderate turbulence on a 10 m/s wind towards 30 deg, at 10 ft."""
    cfg = Wind(speed_m_s=10.0, direction_deg=30.0, turbulence="moderate")
    field = WindField(cfg, np.random.default_rng(7), 1.0 / FS_HZ, ref_altitude_m=H_M)
    n = int(2000 * FS_HZ)
    pos = np.array([[0.0, 0.0, H_M]])
    v = np.array([field.sample(k / FS_HZ, pos)[0] for k in range(n)])
    uvw = np.stack([v @ field.e_u, v @ field.e_v, v[:, 2]], axis=1)
    return field, uvw


def test_turbulence_mean_and_std_match_spec(long_series):
    field, uvw = long_series
    sig = field.sigmas_m_s(H_M)[0]
    w20 = 30 * KT_M_S
    assert sig[2] == pytest.approx(0.1 * w20) and sig[0] == pytest.approx(0.1 * w20 * 1.96298, rel=1e-4)
    assert uvw[:, 0].mean() == pytest.approx(10.0, rel=0.10)
    assert abs(uvw[:, 1].mean()) < 0.10 * sig[1]
    assert abs(uvw[:, 2].mean()) < 0.10 * sig[2]
    np.testing.assert_allclose(uvw.std(axis=0), sig, rtol=0.10)


def test_turbulence_psd_follows_dryden(long_series):
    field, uvw = long_series
    sig = field.sigmas_m_s(H_M)[0]
    lengths = field.length_scales_m
    v = field.airspeed_m_s
    for k, comp in enumerate("uvw"):
        f, pxx = scipy.signal.welch(uvw[:, k] - uvw[:, k].mean(), fs=FS_HZ, nperseg=4096)
        for f0 in (0.1, 0.3, 1.0, 3.0):
            band = (f > f0 / 1.25) & (f < f0 * 1.25)
            measured = pxx[band].mean()
            expected = dryden_psd(f[band], lengths[k], sig[k], v, comp).mean()
            assert measured == pytest.approx(expected, rel=0.25), (comp, f0)
    # High-frequency roll-off of u: -20 dB/decade (first-order filter).
    f, pxx = scipy.signal.welch(uvw[:, 0], fs=FS_HZ, nperseg=4096)
    band = (f > 1.0) & (f < 8.0)
    slope = np.polyfit(np.log10(f[band]), 10 * np.log10(pxx[band]), 1)[0]
    assert slope == pytest.approx(-20.0, abs=2.0)


def test_no_turbulence_is_constant():
    field = WindField(Wind(speed_m_s=3.0, direction_deg=90.0, turbulence="none"), np.random.default_rng(1), 0.01)
    v = np.array([field.sample(k * 0.01, np.zeros((2, 3)))[0] for k in range(500)])
    assert np.ptp(v, axis=0).max() == 0.0 and v[0, 0] == pytest.approx(3.0)


def test_one_minus_cosine_gust_shape_and_peak():
    cfg = Wind(speed_m_s=2.0, direction_deg=90.0, turbulence="none",
               gusts=[Gust(t_s=5.0, duration_s=2.0, amplitude_m_s=(0.0, 3.0, -1.0))])
    field = WindField(cfg, np.random.default_rng(0), 0.01)
    p = np.zeros((1, 3))
    ts = np.arange(0.0, 10.0, 0.01)
    gy = np.array([field.sample(t, p)[0, 1] for t in ts])
    assert gy.max() == pytest.approx(3.0, abs=1e-9) and ts[gy.argmax()] == pytest.approx(6.0, abs=0.011)
    assert field.sample(5.5, p)[0, 1] == pytest.approx(1.5, abs=1e-9)           # half-way up
    assert field.sample(6.0, p)[0] == pytest.approx([2.0, 3.0, -1.0], abs=1e-9)  # steady + peak
    assert abs(field.sample(4.99, p)[0, 1]) < 1e-12 and abs(field.sample(7.01, p)[0, 1]) < 1e-12
    # Symmetric pulse.
    assert field.sample(5.3, p)[0, 1] == pytest.approx(field.sample(6.7, p)[0, 1], abs=1e-9)


def test_determinism_and_call_pattern_independence():
    cfg = Wind(beaufort=4, direction_deg=45.0, turbulence="light")
    pos = np.array([[0.0, 0.0, 10.0], [3.0, 1.0, 12.0]])
    a = WindField(cfg, np.random.default_rng(42), 0.002)
    b = WindField(cfg, np.random.default_rng(42), 0.002)
    c = WindField(cfg, np.random.default_rng(43), 0.002)
    fine = [a.sample(k * 0.002, pos) for k in range(3000)]          # every physics step
    coarse = [b.sample(k * 0.002, pos) for k in range(0, 3000, 250)]  # only now and then
    np.testing.assert_array_equal(np.array(fine[::250]), np.array(coarse))
    other = np.array([c.sample(k * 0.002, pos) for k in range(0, 3000, 250)])
    assert np.abs(other - np.array(coarse)).max() > 0.1


def test_frozen_field_downwind_sees_it_later_and_altitude_scales():
    cfg = Wind(speed_m_s=5.0, direction_deg=0.0, turbulence="severe")  # towards +y
    field = WindField(cfg, np.random.default_rng(3), 0.02)
    steady = field.steady_m_s
    lag_s = 2.0
    up = np.array([[0.0, 0.0, 10.0]])
    down = np.array([[0.0, 5.0 * lag_s, 10.0]])  # 10 m downwind
    for t in (10.0, 17.3, 25.0):
        np.testing.assert_allclose(field.sample(t + lag_s, down), field.sample(t, up), atol=1e-9)
    # Same along-wind coordinate, two altitudes: horizontal turbulence in the ratio of the sigmas.
    low, high = np.array([[4.0, 0.0, 3.0]]), np.array([[4.0, 0.0, 60.0]])
    ratio = field.sigmas_m_s(3.0)[0, 0] / field.sigmas_m_s(60.0)[0, 0]
    assert ratio > 1.2
    d_low, d_high = field.sample(30.0, low)[0] - steady, field.sample(30.0, high)[0] - steady
    np.testing.assert_allclose(d_low[:2], ratio * d_high[:2], rtol=1e-9)
    assert d_low[2] == pytest.approx(d_high[2])   # sigma_w = 0.1 W20 at every altitude


def test_sample_is_vectorised_and_finite():
    field = WindField(Wind(speed_m_s=6.0, turbulence="moderate"), np.random.default_rng(5), 0.002)
    rng = np.random.default_rng(0)
    pos = rng.uniform([-300, -300, 0], [300, 300, 80], size=(501, 3))  # beyond the frozen span too
    v = field.sample(1.0, pos)
    assert v.shape == (501, 3) and np.isfinite(v).all()
    single = np.array([field.sample(1.0, pos[i:i + 1])[0] for i in (0, 250, 500)])
    np.testing.assert_allclose(v[[0, 250, 500]], single)


def test_compiled_sample_matches_reference_formulation():
    """sample()'s fused kernel equals turbulence_uvw * sigmas -> ENU + steady + gust (1e-12)."""
    cfg = Wind(speed_m_s=6.0, direction_deg=30.0, turbulence="moderate",
               gusts=[Gust(t_s=1.0, duration_s=2.0, amplitude_m_s=[1.0, -2.0, 0.5])])
    w = WindField(cfg, np.random.default_rng(3), 0.02)
    rng = np.random.default_rng(4)
    for t in (0.0, 0.02, 1.5, 7.3, 33.0):
        pos = rng.uniform([-300, -300, -1], [300, 300, 400], (40, 3))
        ref = (w.turbulence_uvw(t, pos @ w.e_u) * w.sigmas_m_s(pos[:, 2])) @ w._uvw_to_enu + w.steady_m_s + w.gust_m_s(t)
        got = w.sample(t, pos)
        assert np.abs(got - ref).max() <= 1e-12 * np.abs(ref).max()
