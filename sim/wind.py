"""Wind field: steady wind, Dryden turbulence (MIL-F-8785C low-altitude model) and 1-cosine gusts.

`WindField(cfg, rng, dt_s).sample(t_s, positions_m)` returns the wind velocity (m/s, ENU, z up)
at each of M positions. One turbulence time series is generated for the whole world (advanced
once per sample time, not per body); bodies differ through their altitude and their position
along the mean wind.

Steady wind
    `cfg.speed_m_s`, or the midpoint of the WMO Beaufort band of `cfg.beaufort` (e.g. Beaufort 4 =
    5.5-7.9 m/s -> 6.7 m/s; Beaufort 12 has no upper bound: its lower bound 32.7 m/s is used).
    It blows TOWARDS compass `cfg.direction_deg` (0 = towards north = +y, 90 = towards east = +x)
    and is uniform in space (no boundary-layer profile).

Turbulence (MIL-F-8785C / MIL-HDBK-1797 low altitude, h < 1000 ft, h clamped to [10, 1000] ft)
    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2            (feet)
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    W20 (wind speed at 20 ft) = 15 / 30 / 45 kt for light / moderate / severe; "none" turns it off.
    u is along the mean wind (horizontal), v horizontal to its left, w up. Shaping filters, driven by
    unit-intensity white noise (V = airspeed through the frozen field = max(|steady wind|, 1 m/s)):
        H_u(s) = sqrt(2 L_u / V) / (1 + (L_u/V) s)
        H_v(s) = sqrt(L_v / V) (1 + sqrt(3) (L_v/V) s) / (1 + (L_v/V) s)^2     (same for w with L_w)
    give unit variance and the Dryden spectra; they are built with scipy.signal.tf2ss and
    discretised exactly for white-noise input (Van Loan: x_k+1 = Ad x_k + chol(Qd) n_k), so the
    sampled process has exactly the continuous process's covariance at the sample times.
    Spatial variation, kept simple: the filters' time constants use the reference altitude
    `ref_altitude_m` (default 10 m); each body's sigmas use its own altitude; and the field is
    frozen (Taylor): a body at along-wind coordinate s sees the series at time t - s/V (s clipped
    to +-`frozen_span_m`), so a downwind robot feels a gust later. There is no decorrelation
    across the wind (bodies side by side see the same turbulence).

Gusts
    Each `cfg.gusts[k]` is a full 1-cosine pulse (the MIL-F-8785C 1-cosine rise, mirrored back
    down so the gust ends): v(t) = A/2 (1 - cos(2 pi (t - t_s) / duration_s)) for
    t_s <= t <= t_s + duration_s, peak A (`amplitude_m_s`, ENU) at mid-duration, same everywhere.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numba import njit
import scipy.signal

from mission.schema import Wind

KT_M_S = 0.514444
FT_M = 0.3048
W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
# WMO Beaufort scale, wind speed bands (m/s, 10 m above ground).
BEAUFORT_BANDS_M_S = ((0.0, 0.2), (0.3, 1.5), (1.6, 3.3), (3.4, 5.4), (5.5, 7.9), (8.0, 10.7),
                      (10.8, 13.8), (13.9, 17.1), (17.2, 20.7), (20.8, 24.4), (24.5, 28.4),
                      (28.5, 32.6), (32.7, 32.7))
MIN_AIRSPEED_M_S = 1.0
_CHUNK = 1024  # filter steps generated per refill (fixed, so the noise stream is call-pattern independent)


@njit(cache=True)
def _sample_kernel(p, e_u, idx_scale, lim, idx_t, buf, sigma_w, uvw_to_enu, base, out):
    """Turbulent wind at positions p (M, 3) into out (M, 3): frozen-field index into the unit
    (u, v, w) series buf (linear interpolation), scaled by the altitude's sigmas, rotated to ENU,
    plus the steady wind + gusts `base`. One compiled pass instead of ~30 small numpy calls
    (the same formulas as `WindField.turbulence_uvw` / `sigmas_m_s`)."""
    top = buf.shape[0] - 1.000001
    for j in range(p.shape[0]):
        s = p[j, 0] * e_u[0] + p[j, 1] * e_u[1] + p[j, 2] * e_u[2]
        idx = min(max(s * idx_scale, -lim), lim) + idx_t
        idx = min(max(idx, 0.0), top)
        i0 = int(idx)
        frac = idx - i0
        h = min(max(p[j, 2] * (1.0 / FT_M), 10.0), 1000.0) * 0.000823 + 0.177
        sig_uv = sigma_w * h ** -0.4
        u = (buf[i0, 0] + (buf[i0 + 1, 0] - buf[i0, 0]) * frac) * sig_uv
        v = (buf[i0, 1] + (buf[i0 + 1, 1] - buf[i0, 1]) * frac) * sig_uv
        w = (buf[i0, 2] + (buf[i0 + 1, 2] - buf[i0, 2]) * frac) * sigma_w
        for c in range(3):
            out[j, c] = u * uvw_to_enu[0, c] + v * uvw_to_enu[1, c] + w * uvw_to_enu[2, c] + base[c]


@njit(cache=True)
def _filter_kernel(ad, x, noise, xs):
    """Shaping-filter recursion x_k+1 = Ad x_k + noise_k, rows of xs (a compiled loop: a refill
    of _CHUNK steps took ~7 ms as numpy calls per step)."""
    m = x.shape[0]
    y = np.empty(m)
    for k in range(noise.shape[0]):
        for i in range(m):
            acc = noise[k, i]
            for j in range(m):
                acc += ad[i, j] * x[j]
            y[i] = acc
        for i in range(m):
            x[i] = y[i]
            xs[k, i] = y[i]


def beaufort_speed_m_s(number: int) -> float:
    """Mean wind speed for a Beaufort number: midpoint of its WMO band."""
    lo, hi = BEAUFORT_BANDS_M_S[int(number)]
    return 0.5 * (lo + hi)


def steady_wind_m_s(cfg: Wind) -> np.ndarray:
    """Steady ENU wind vector (z = 0) from speed or Beaufort and the towards-direction."""
    speed = cfg.speed_m_s if cfg.speed_m_s is not None else (
        beaufort_speed_m_s(cfg.beaufort) if cfg.beaufort is not None else 0.0)
    a = math.radians(cfg.direction_deg)
    return np.array([speed * math.sin(a), speed * math.cos(a), 0.0])


def dryden_low_altitude(h_m, w20_m_s: float):
    """MIL-F-8785C low-altitude scales and intensities at height(s) h_m (metres above ground).
    Returns (L_u, L_v, L_w) in metres and (sigma_u, sigma_v, sigma_w) in m/s (arrays like h_m)."""
    h_ft = np.clip(np.asarray(h_m, dtype=float) / FT_M, 10.0, 1000.0)
    base = 0.177 + 0.000823 * h_ft
    l_uv_m = h_ft / base ** 1.2 * FT_M
    l_w_m = h_ft * FT_M
    sigma_w = 0.1 * w20_m_s * np.ones_like(h_ft)
    sigma_uv = sigma_w / base ** 0.4
    return (l_uv_m, l_uv_m, l_w_m), (sigma_uv, sigma_uv, sigma_w)


def dryden_psd(f_hz, length_m: float, sigma_m_s: float, airspeed_m_s: float, component: str):
    """Analytic one-sided Dryden PSD, (m/s)^2/Hz, integrating over f in [0, inf) to sigma^2."""
    x = 2.0 * np.pi * np.asarray(f_hz, dtype=float) * length_m / airspeed_m_s
    t = length_m / airspeed_m_s
    if component == "u":
        return sigma_m_s ** 2 * 4.0 * t / (1.0 + x ** 2)
    return sigma_m_s ** 2 * 2.0 * t * (1.0 + 3.0 * x ** 2) / (1.0 + x ** 2) ** 2


def _shaping_filters(t_u_s: float, t_v_s: float, t_w_s: float):
    """Unit-variance Dryden shaping filters (time constants L/V) as one block-diagonal state space."""
    blocks = [scipy.signal.tf2ss([math.sqrt(2.0 * t_u_s)], [t_u_s, 1.0])]
    for t in (t_v_s, t_w_s):
        blocks.append(scipy.signal.tf2ss([math.sqrt(t) * math.sqrt(3.0) * t, math.sqrt(t)],
                                         [t * t, 2.0 * t, 1.0]))
    a = scipy.linalg.block_diag(*[b[0] for b in blocks])
    b = scipy.linalg.block_diag(*[b[1] for b in blocks])
    c = scipy.linalg.block_diag(*[b[2] for b in blocks])
    return a, b, c


def _discretise_white_noise(a: np.ndarray, b: np.ndarray, dt_s: float):
    """Exact sampled system for white-noise input (Van Loan): Ad and the process noise Qd."""
    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = b @ b.T
    m[n:, n:] = a.T
    g = scipy.linalg.expm(m * dt_s)
    ad = g[n:, n:].T
    qd = ad @ g[:n, n:]
    return ad, 0.5 * (qd + qd.T)


def _psd_sqrt(q: np.ndarray) -> np.ndarray:
    """Symmetric square root of a PSD matrix (robust when Qd is nearly singular)."""
    w, v = np.linalg.eigh(q)
    return v * np.sqrt(np.clip(w, 0.0, None))


class WindField:
    """Steady wind + Dryden turbulence + 1-cosine gusts; `sample(t_s, positions_m)` -> (M, 3) m/s ENU."""

    def __init__(self, cfg: Wind, rng: np.random.Generator, dt_s: float, *,
                 ref_altitude_m: float = 10.0, frozen_span_m: float = 100.0,
                 airspeed_m_s: float | None = None):
        if dt_s <= 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.cfg = cfg
        self.dt_s = float(dt_s)
        self.steady_m_s = steady_wind_m_s(cfg)
        speed = float(np.linalg.norm(self.steady_m_s))
        a = math.radians(cfg.direction_deg)
        self.e_u = np.array([math.sin(a), math.cos(a), 0.0])         # along the mean wind
        self.e_v = np.array([-self.e_u[1], self.e_u[0], 0.0])        # horizontal, to its left
        self._uvw_to_enu = np.array([self.e_u, self.e_v, [0.0, 0.0, 1.0]])  # rows: u, v, w axes in ENU
        self.airspeed_m_s = float(airspeed_m_s) if airspeed_m_s else max(speed, MIN_AIRSPEED_M_S)
        self.w20_m_s = W20_KT[cfg.turbulence] * KT_M_S
        self.frozen_span_m = float(frozen_span_m)
        self._rng = np.random.default_rng(rng.integers(0, 2 ** 63))  # own stream: no interleaving
        g = sorted(cfg.gusts, key=lambda x: x.t_s)
        self._gust_t0 = np.array([x.t_s for x in g])
        self._gust_d = np.array([x.duration_s for x in g])
        self._gust_a = np.array([x.amplitude_m_s for x in g]).reshape(-1, 3)
        self._gust_t0_list = [float(x.t_s) for x in g]
        self._gust_d_list = [float(x.duration_s) for x in g]
        self.turbulent = self.w20_m_s > 0
        if self.turbulent:
            (l_u, l_v, l_w), _ = dryden_low_altitude(ref_altitude_m, self.w20_m_s)
            self.length_scales_m = (float(l_u), float(l_v), float(l_w))
            v = self.airspeed_m_s
            a_c, b_c, c_c = _shaping_filters(l_u / v, l_v / v, l_w / v)
            self._ad, qd = _discretise_white_noise(a_c, b_c, self.dt_s)
            self._qsqrt = _psd_sqrt(qd)
            self._c = c_c
            p_inf = scipy.linalg.solve_continuous_lyapunov(a_c, -b_c @ b_c.T)
            self._x = _psd_sqrt(0.5 * (p_inf + p_inf.T)) @ self._rng.standard_normal(a_c.shape[0])
            self._lead_s = self.frozen_span_m / v
            self._buf = np.zeros((0, 3))      # unit-variance (u, v, w) series at times t0 + k dt
            self._t0 = -self._lead_s - 2 * self.dt_s
            self._fill_until(self._lead_s)

    # -- turbulence series -------------------------------------------------------------------
    def _generate(self, n: int) -> np.ndarray:
        noise = self._rng.standard_normal((n, self._x.size)) @ self._qsqrt.T
        xs = np.empty((n, self._x.size))
        _filter_kernel(np.ascontiguousarray(self._ad), self._x.copy(), noise, xs)
        self._x = xs[-1].copy()
        return xs @ self._c.T

    def _fill_until(self, t_need_s: float) -> None:
        t_head = self._t0 + (len(self._buf) - 1) * self.dt_s
        if t_head >= t_need_s:
            return
        n_new = int(math.ceil((t_need_s - t_head) / self.dt_s / _CHUNK)) * _CHUNK
        new = np.concatenate([self._generate(_CHUNK) for _ in range(n_new // _CHUNK)])
        # Keep what the most upwind body may still need (2 * lead behind the head) plus margin.
        keep = int(math.ceil(2 * self._lead_s / self.dt_s)) + 4
        buf = np.concatenate([self._buf, new])
        drop = max(0, len(buf) - keep - n_new)
        self._buf = buf[drop:]
        self._t0 += drop * self.dt_s

    def turbulence_uvw(self, t_s: float, along_wind_m: np.ndarray) -> np.ndarray:
        """Unit-variance (u, v, w) turbulence seen at along-wind coordinates (M,) at time t_s."""
        if t_s + self._lead_s + self.dt_s > self._t0 + (len(self._buf) - 1) * self.dt_s:
            self._fill_until(t_s + self._lead_s + self.dt_s)
        # Frozen field: along-wind coordinate s sees time t - s/V (|s| <= frozen_span_m).
        idx = along_wind_m * (-1.0 / (self.airspeed_m_s * self.dt_s))
        lim = self._lead_s / self.dt_s
        np.maximum(idx, -lim, out=idx)
        np.minimum(idx, lim, out=idx)
        idx += (t_s - self._t0) / self.dt_s
        np.maximum(idx, 0.0, out=idx)
        np.minimum(idx, len(self._buf) - 1.000001, out=idx)
        i0 = idx.astype(np.int64)
        frac = (idx - i0)[:, None]
        lo = self._buf[i0]
        return lo + (self._buf[i0 + 1] - lo) * frac

    # -- gusts ---------------------------------------------------------------------------------
    def gust_m_s(self, t_s: float) -> np.ndarray:
        """Sum of the active 1-cosine gusts at t_s, ENU (3,)."""
        out = np.zeros(3)
        for t0, d, a in zip(self._gust_t0_list, self._gust_d_list, self._gust_a):
            if t0 <= t_s <= t0 + d:
                out += 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - t0) / d)) * a
        return out

    # -- public ----------------------------------------------------------------------------------
    def sigmas_m_s(self, altitude_m) -> np.ndarray:
        """(M, 3) turbulence standard deviations (u, v, w) at the given altitudes (m)."""
        h_ft = np.asarray(altitude_m, dtype=float).reshape(-1) * (1.0 / FT_M)
        np.maximum(h_ft, 10.0, out=h_ft)
        np.minimum(h_ft, 1000.0, out=h_ft)
        h_ft *= 0.000823
        h_ft += 0.177
        out = np.empty((h_ft.size, 3))
        sigma_w = 0.1 * self.w20_m_s
        out[:, 2] = sigma_w
        out[:, 0] = sigma_w * h_ft ** -0.4
        out[:, 1] = out[:, 0]
        return out

    def sample(self, t_s: float, positions_m: np.ndarray) -> np.ndarray:
        """Wind velocity (M, 3) m/s ENU at positions (M, 3) ENU metres, time t_s."""
        p = np.asarray(positions_m, dtype=float).reshape(-1, 3)
        base = self.steady_m_s + self.gust_m_s(t_s) if self._gust_t0_list else self.steady_m_s
        if not self.turbulent:
            return np.broadcast_to(base, p.shape).copy()
        if t_s + self._lead_s + self.dt_s > self._t0 + (len(self._buf) - 1) * self.dt_s:
            self._fill_until(t_s + self._lead_s + self.dt_s)
        out = np.empty(p.shape)
        # (u, v, w) in the mean-wind axes -> ENU, plus the steady wind and gusts (see turbulence_uvw)
        _sample_kernel(np.ascontiguousarray(p), self.e_u, -1.0 / (self.airspeed_m_s * self.dt_s),
                       self._lead_s / self.dt_s, (t_s - self._t0) / self.dt_s, self._buf, 0.1 * self.w20_m_s,
                       self._uvw_to_enu, base, out)
        return out
