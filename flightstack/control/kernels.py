"""Compiled (numba) arithmetic of the dissipative outer loop: one call per control step replaces
~150 small numpy calls on 3-vectors, whose fixed overhead - not arithmetic - was ~130 us per step.

`dissipative_step` is `DissipativeController.compute` from the neighbour points on (virtual nodes,
node springs, centre integral, separation, cable-force filter, tension admittance, node-robot
spring, integrals, saturation), operation for operation, so it reproduces the numpy reference
(`dissipative.virtual_nodes`, `node_spring_terms`, `saturate`) bit for bit:
- dot products and `a @ d` over edges are sequential fused multiply-adds (`_fma`, LLVM's fma
  intrinsic: one rounding, no fastmath), which is what numpy/OpenBLAS compute for these small
  strided operands on this machine; einsum's two-term row sums are plain a0*b0 + a1*b1;
- `_py_hypot` is CPython's math.hypot (vector_norm: lossless scaling and squaring, one
  correction step), which libm's hypot (numba's math.hypot) differs from in ~0.6 % of cases;
- `_pmin`/`_pmax` are Python's builtin min/max (the second argument only if strictly smaller /
  larger), `_np_max` numpy's maximum (NaN propagates);
- `_np_sum` is numpy's pairwise sum (8 accumulators from 8 elements on) of the edge weights.
`hold_neighbours` stacks the tracked and the held (lost) neighbours of that law (the formation
baseline's kernels are in baselines.py). tests/test_control.py checks them against the numpy law
(`DissipativeController.compute_numpy`). No fastmath, no parallel; cached next to this file.
"""
from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

# state vector of one controller (DissipativeController._state)
S_HAS_FILT, S_FILT, S_HAS_T, S_T_LAST, S_HOLD_N, S_HOLD_HOR, S_YIELD_I, S_CENTRE, S_SAT = 0, 1, 4, 5, 6, 7, 9, 10, 12
N_STATE = 13
# gains vector (dissipative.GAIN_KEYS order)
G_KIJ, G_CIJ, G_KI, G_CI, G_FC, G_KTRACK, G_CTRACK, G_KYIELD, G_TFF, G_TFFZ, G_TAUHOR, G_KSEP, G_SEPFR = range(13)
# constants vector (DissipativeController._const; the tunables come from dissipative.py's constants)
C_HB, C_RANGE2, C_MEMBER_R2, C_SPACING, C_LIJ0, C_LI00, C_FMAX, C_LI0, C_YRATIO, C_YRATIO_INV, C_MASS, \
    C_THRUST, C_TAN_TILT, C_G, C_MIN_DROP, C_TENSION_TAU, C_YIELD_Z_TAU, C_YIELD_FADE, C_YIELD_TAU, C_MAX_YIELD, \
    C_CLIMB, C_HOLD_TAU, C_CENTRE_TAU, C_CENTRE_MAX, C_HOR_SHARE, C_THR_MAX, C_THR_MIN = range(27)
# output vector: 3-vectors at these offsets, then scalars
O_SPRING_NODES, O_DAMPING_NODES, O_FRICTION, O_SEPARATION, O_SPRING_ROBOT, O_DAMPING_ROBOT, O_TENSION_FF, \
    O_HOLD, O_A_RAW, O_A_SP, O_Q_I = range(0, 33, 3)
O_CENTRE = 33            # 2
O_SCALARS = 35           # k_d, m_eff, l_i, l_i0, yield_m, yield_i_m, tension_n, sum of weights, saturated
N_OUT = 44


def state_field(i: int, n: int = 0, *, kind=float, optional: bool = False) -> property:
    """A property over `self._state[i...]`: a float (n = 0), an (n,) array copy, or with
    `optional` None while the flag at i is 0 and the value at i + 1... otherwise."""
    def get(self):
        st = self._state
        if optional:
            return None if st[i] == 0.0 else (float(st[i + 1]) if n == 1 else st[i + 1:i + 1 + n].copy())
        return st[i:i + n].copy() if n else kind(st[i])

    def put(self, v):
        st = self._state
        if optional:
            st[i] = 0.0 if v is None else 1.0
            if v is not None:
                st[i + 1:i + 1 + n] = v
        elif n:
            st[i:i + n] = v
        else:
            st[i] = float(v)
    return property(get, put)


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c with one rounding (LLVM llvm.fma.f64; exact by definition, not a fastmath
    contraction: the same result on every IEEE machine)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(d, [d, d, d]), "llvm.fma.f64")
        return builder.call(fn, args)
    return sig, codegen


@njit(cache=True)
def _dot3(a0, a1, a2, b0, b1, b2):
    """numpy's 3-vector dot product on this machine: a sequential fma chain."""
    return _fma(a2, b2, _fma(a1, b1, a0 * b0))


@njit(cache=True)
def _pmin(a, b):
    """Python's min(a, b)."""
    return b if b < a else a


@njit(cache=True)
def _pmax(a, b):
    """Python's max(a, b)."""
    return b if b > a else a


@njit(cache=True)
def _np_max(a, b):
    """numpy's maximum(a, b) (NaN propagates)."""
    return a if (a >= b or a != a) else b


@njit(cache=True)
def _np_min(a, b):
    """numpy's minimum(a, b) (NaN propagates)."""
    return a if (a <= b or a != a) else b


@njit(cache=True)
def _py_hypot(x, y):
    """CPython's math.hypot(x, y) (Modules/mathmodule.c vector_norm), bit for bit."""
    ax = abs(x)
    ay = abs(y)
    if math.isinf(ax) or math.isinf(ay):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    mx = ax if ax > ay else ay
    if mx == 0.0:
        return mx
    _, e = math.frexp(mx)
    if e < -1021:                       # subnormal scale: never reached by the law's forces
        return math.hypot(x, y)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for v in (ax, ay):
        v = v * scale
        hi = v * v
        lo = _fma(v, v, -hi)
        s = csum + hi
        slo = hi - (s - csum)
        csum = s
        frac1 += lo
        frac2 += slo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi = -h * h
    lo = _fma(-h, h, -hi)
    s = csum + hi
    slo = hi - (s - csum)
    csum = s
    frac1 += lo
    frac2 += slo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


@njit(cache=True)
def _pw_block(w, lo, n):
    """numpy's pairwise_sum of w[lo:lo + n] for n <= 128: sequential below 8, else 8 accumulators."""
    if n < 8:
        s = 0.0
        for k in range(lo, lo + n):
            s += w[k]
        return s
    r = np.empty(8)
    for j in range(8):
        r[j] = w[lo + j]
    k = 8
    while k < n - (n % 8):
        for j in range(8):
            r[j] += w[lo + k + j]
        k += 8
    s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while k < n:
        s += w[lo + k]
        k += 1
    return s


@njit(cache=True)
def _np_sum(w, lo, n):
    """numpy's sum of w[lo:lo + n]: above 128 elements pairwise_sum halves (n/2 rounded down to
    a multiple of 8) and adds the halves' sums; the recursion is unrolled onto a stack (numba's
    cache cannot load recursive functions)."""
    if n <= 128:
        return _pw_block(w, lo, n)
    f_lo = np.empty(64, dtype=np.int64)
    f_n = np.empty(64, dtype=np.int64)
    f_half = np.empty(64, dtype=np.int64)
    f_left = np.empty(64)
    f_phase = np.zeros(64, dtype=np.int64)
    sp = 0
    f_lo[0], f_n[0] = lo, n
    have, val = False, 0.0
    while True:
        if not have:
            k = f_n[sp]
            if k <= 128:
                val, have = _pw_block(w, f_lo[sp], k), True
                sp -= 1
            else:
                h = k // 2
                h -= h % 8
                f_half[sp], f_phase[sp] = h, 0
                f_lo[sp + 1], f_n[sp + 1] = f_lo[sp], h
                sp += 1
        elif sp < 0:
            return val
        elif f_phase[sp] == 0:
            f_left[sp], f_phase[sp] = val, 1
            f_lo[sp + 1], f_n[sp + 1] = f_lo[sp] + f_half[sp], f_n[sp] - f_half[sp]
            sp += 1
            have = False
        else:
            val = f_left[sp] + val
            sp -= 1


@njit(cache=True)
def _node(p, v, pay, pay_v, h_c, dh_c, min_drop, q, dq):
    """virtual_nodes for one hook point p (3,): q, dq written in place; returns k_d."""
    rel0 = p[0] - pay[0]
    rel1 = p[1] - pay[1]
    rel2 = p[2] - pay[2]
    drel0 = v[0] - pay_v[0]
    drel1 = v[1] - pay_v[1]
    drel2 = v[2] - pay_v[2]
    dz = _np_max(rel2, min_drop)
    ddz = drel2 if rel2 > min_drop else 0.0
    up = h_c - p[2]
    s = up / dz
    ds = ((dh_c - v[2]) * dz - up * ddz) / (dz * dz)
    q[0] = p[0] + s * rel0
    q[1] = p[1] + s * rel1
    q[2] = p[2] + s * rel2
    dq[0] = v[0] + ds * rel0 + s * drel0
    dq[1] = v[1] + ds * rel1 + s * drel1
    dq[2] = v[2] + ds * rel2 + s * drel2
    return _np_min(_np_max(dz / _pmax(h_c - pay[2], min_drop), 0.02), 1.0)


@njit(cache=True)
def dissipative_step(x_m, v_m_s, nb_p, nb_v, nb_w, pay, pay_v, q0_ref, dq0_ref, acc_ref, pay_ref_m, pay_obs,
                     f_hat, t_s, beta, drop, ddrop, t_nom, attached, gains, const, state):
    """One step of the dissipative law (see module doc and dissipative.py); updates `state`
    in place and returns the N_OUT output vector (terms, a_sp, q_i)."""
    out = np.zeros(N_OUT)
    m = nb_p.shape[0]
    hb = const[C_HB]
    p_i = np.empty(3)
    p_i[0] = x_m[0] - 0.0
    p_i[1] = x_m[1] - 0.0
    p_i[2] = x_m[2] - hb
    h_c = q0_ref[2] - drop
    dh_c = dq0_ref[2] - ddrop
    q0 = np.empty(3)
    dq0 = np.empty(3)
    for k in range(3):
        q0[k] = q0_ref[k] - (drop if k == 2 else 0.0)
        dq0[k] = dq0_ref[k] - (ddrop if k == 2 else 0.0)
    has_t = state[S_HAS_T] != 0.0
    t_last = state[S_T_LAST]
    dt = 0.0 if not has_t else _pmax(0.0, _pmin(0.1, t_s - t_last))
    # virtual nodes: this robot, then the neighbours' hooks
    q_i = np.empty(3)
    dq_i = np.empty(3)
    min_drop = const[C_MIN_DROP]
    k_d = _node(p_i, v_m_s, pay, pay_v, h_c, dh_c, min_drop, q_i, dq_i)
    qe = np.empty((m + 1, 3))
    dqe = np.empty((m + 1, 3))
    hook = np.empty((m, 3))
    for j in range(m):
        hook[j, 0] = nb_p[j, 0]
        hook[j, 1] = nb_p[j, 1]
        hook[j, 2] = nb_p[j, 2] - hb
        _node(hook[j], nb_v[j], pay, pay_v, h_c, dh_c, min_drop, qe[j], dqe[j])
    # payload-anchored centre integral
    if const[C_CENTRE_TAU] > 0 and beta >= 1.0 and pay_obs.size == 3 and dt > 0:
        c_max = const[C_CENTRE_MAX]
        for k in range(2):
            err = pay_obs[k] - pay_ref_m[k]
            c = state[S_CENTRE + k] + err * dt / const[C_CENTRE_TAU]
            state[S_CENTRE + k] = _np_min(_np_max(c, -c_max), c_max)
    qe[m, 0] = q0[0] - state[S_CENTRE]
    qe[m, 1] = q0[1] - state[S_CENTRE + 1]
    qe[m, 2] = q0[2]
    for k in range(3):
        dqe[m, k] = dq0[k]
    # edge weights: in range, transport member, held-neighbour fade
    w = np.ones(m + 1)
    r2, mem_r2 = const[C_RANGE2], const[C_MEMBER_R2]
    for j in range(m):
        h0 = hook[j, 0] - p_i[0]
        h1 = hook[j, 1] - p_i[1]
        inr = 1.0 if h0 * h0 + h1 * h1 <= r2 else 0.0
        r0 = hook[j, 0] - pay[0]
        r1 = hook[j, 1] - pay[1]
        rz = hook[j, 2] - pay[2]
        member = 1.0 if (r0 * r0 + r1 * r1 <= mem_r2) and (rz >= min_drop) else 0.0
        w[j] = inr * (nb_w[j] * member)
    # node springs and dampers (node_spring_terms), edge m is the centre q_0
    s0 = 0.0
    s1 = 0.0
    d0s = 0.0
    d1s = 0.0
    for j in range(m + 1):
        kk = gains[G_KIJ] if j < m else gains[G_KTRACK]
        cc = gains[G_CIJ] if j < m else gains[G_CTRACK]
        l0 = const[C_LIJ0] if j < m else const[C_LI00]
        e0 = q_i[0] - qe[j, 0]
        e1 = q_i[1] - qe[j, 1]
        de0 = dq_i[0] - dqe[j, 0]
        de1 = dq_i[1] - dqe[j, 1]
        l2 = e0 * e0 + e1 * e1
        ok = (w[j] > 0) and (l2 > 1e-6)
        lsafe = math.sqrt(l2 if ok else 1.0)
        wk = w[j] if ok else 0.0
        a = kk * wk * (1.0 - l0 / lsafe)
        b = cc * wk * (e0 * de0 + e1 * de1) / (lsafe * lsafe)
        s0 = _fma(a, e0, s0)
        s1 = _fma(a, e1, s1)
        d0s = _fma(b, e0, d0s)
        d1s = _fma(b, e1, d1s)
    sn = out[O_SPRING_NODES:O_SPRING_NODES + 3]
    dn = out[O_DAMPING_NODES:O_DAMPING_NODES + 3]
    fr = out[O_FRICTION:O_FRICTION + 3]
    sep = out[O_SEPARATION:O_SEPARATION + 3]
    sn[0], sn[1], sn[2] = k_d * -s0, k_d * -s1, k_d * 0.0
    dn[0], dn[1], dn[2] = k_d * -d0s, k_d * -d1s, k_d * 0.0
    fr[0] = -k_d * gains[G_FC] * (dq_i[0] - dq0[0])
    fr[1] = -k_d * gains[G_FC] * (dq_i[1] - dq0[1])
    # separation (off by default)
    if gains[G_KSEP] > 0 and m:
        d_sep = gains[G_SEPFR] * const[C_SPACING]
        t0 = 0.0
        t1 = 0.0
        for j in range(m):
            dh0 = p_i[0] - hook[j, 0]
            dh1 = p_i[1] - hook[j, 1]
            dist = math.sqrt(dh0 * dh0 + dh1 * dh1)
            if dist < d_sep and dist > 1e-3 and w[j] > 0:
                cf = (d_sep - dist) / dist
                t0 = _fma(cf, dh0, t0)
                t1 = _fma(cf, dh1, t1)
        sep[0] = gains[G_KSEP] * t0
        sep[1] = gains[G_KSEP] * t1
    # cable force: low-passed, capped at capability; tension admittance
    t_mag = math.sqrt(_dot3(f_hat[0], f_hat[1], f_hat[2], f_hat[0], f_hat[1], f_hat[2]))
    filt = state[S_FILT:S_FILT + 3]
    if state[S_HAS_FILT] == 0.0 or not has_t or not (t_s > t_last):
        if state[S_HAS_FILT] == 0.0:
            filt[0], filt[1], filt[2] = f_hat[0], f_hat[1], f_hat[2]
            state[S_HAS_FILT] = 1.0
    else:
        al = _pmin(1.0, (t_s - t_last) / const[C_TENSION_TAU])
        for k in range(3):
            filt[k] = filt[k] + al * (f_hat[k] - filt[k])
    state[S_HAS_T] = 1.0
    state[S_T_LAST] = t_s
    t_filt = math.sqrt(_dot3(filt[0], filt[1], filt[2], filt[0], filt[1], filt[2]))
    f_max = const[C_FMAX]
    cap_f = (_pmin(1.0, f_max / t_filt) if t_filt > 1e-9 else 0.0)
    lo, hi = -const[C_MAX_YIELD] * beta * const[C_CLIMB], const[C_MAX_YIELD]
    k_yield = gains[G_KYIELD]
    yield_p = (t_filt - _pmin(t_nom, f_max)) / k_yield
    yi = state[S_YIELD_I]
    if const[C_YIELD_TAU] > 0 and attached and beta >= 1.0 and dt > 0:
        tz_nom = t_nom * (1.0 + acc_ref[2] / const[C_G]) * const[C_YRATIO_INV]
        ez = _pmax(0.0, -filt[2]) - tz_nom
        yi += ez / k_yield * dt / const[C_YIELD_TAU]
        if pay_obs.size == 3 and const[C_YIELD_Z_TAU] > 0:
            ez_pay = pay_obs[2] - pay_ref_m[2]
            yi += _pmin(_pmax(ez_pay, -0.5), 0.5) * dt / const[C_YIELD_Z_TAU]
        yi = _pmin(_pmax(yi, lo - yield_p), hi - yield_p)
    elif dt > 0:
        yi *= _pmax(0.0, 1.0 - dt / const[C_YIELD_FADE])
    state[S_YIELD_I] = yi
    yield_m = _pmin(_pmax(yield_p + yi, lo), hi)
    l_i0 = const[C_LI0] + yield_m * const[C_YRATIO]
    # node <-> robot spring and damper
    e = np.empty(3)
    for k in range(3):
        e[k] = q_i[k] - p_i[k]
    l_i = math.sqrt(_dot3(e[0], e[1], e[2], e[0], e[1], e[2]))
    sr = out[O_SPRING_ROBOT:O_SPRING_ROBOT + 3]
    dr = out[O_DAMPING_ROBOT:O_DAMPING_ROBOT + 3]
    if l_i > 1e-3:
        ks = gains[G_KI] * (1.0 - l_i0 / l_i)
        kc = gains[G_CI] / (l_i * l_i) * _dot3(e[0], e[1], e[2], dq_i[0] - v_m_s[0], dq_i[1] - v_m_s[1],
                                               dq_i[2] - v_m_s[2])
        for k in range(3):
            sr[k] = ks * e[k]
            dr[k] = kc * e[k]
    tff = out[O_TENSION_FF:O_TENSION_FF + 3]
    for k in range(3):
        tff[k] = -beta * (filt[k] * cap_f) * (gains[G_TFFZ] if k == 2 else gains[G_TFF])
    # integrals (not while saturated)
    sat_prev = state[S_SAT] != 0.0
    if not sat_prev:
        state[S_HOLD_N] = _pmin(_pmax(state[S_HOLD_N] + sr[2] * dt / const[C_HOLD_TAU], -f_max), f_max)
    tau_hor = gains[G_TAUHOR]
    if tau_hor > 0 and not sat_prev and dt > 0:
        hh0 = state[S_HOLD_HOR] + (sn[0] + dn[0] + fr[0] + sep[0] + sr[0] + dr[0]) * dt / tau_hor
        hh1 = state[S_HOLD_HOR + 1] + (sn[1] + dn[1] + fr[1] + sep[1] + sr[1] + dr[1]) * dt / tau_hor
        cap = const[C_HOR_SHARE] * f_max
        nh = _py_hypot(hh0, hh1)
        sc = cap / nh if nh > cap else 1.0
        state[S_HOLD_HOR] = hh0 * sc
        state[S_HOLD_HOR + 1] = hh1 * sc
    hold = out[O_HOLD:O_HOLD + 3]
    hold[0], hold[1], hold[2] = state[S_HOLD_HOR], state[S_HOLD_HOR + 1], state[S_HOLD_N]
    g = const[C_G]
    m_eff = const[C_MASS] + (1.0 - gains[G_TFFZ]) * _pmax(0.0, -filt[2]) / g
    a_raw = out[O_A_RAW:O_A_RAW + 3]
    for k in range(3):
        force = sn[k] + dn[k] + fr[k] + sep[k] + sr[k] + dr[k] + tff[k] + hold[k]
        a_raw[k] = acc_ref[k] + force / m_eff
    # saturate (thrust floor/ceiling, then tilt and the remaining thrust)
    sx = a_raw[0] + 0.0
    sy = a_raw[1] + 0.0
    s2 = a_raw[2] + g
    s_max = const[C_THR_MAX] * const[C_THRUST] / m_eff
    sz = _pmin(_pmax(s2, const[C_THR_MIN] * g), s_max)
    h = _py_hypot(sx, sy)
    h_max = _pmin(sz * const[C_TAN_TILT], math.sqrt(_pmax(s_max * s_max - sz * sz, 0.0)))
    sat = (sz != s2) or h > h_max
    if h > h_max:
        sx *= h_max / h
        sy *= h_max / h
    a_sp = out[O_A_SP:O_A_SP + 3]
    a_sp[0], a_sp[1], a_sp[2] = sx - 0.0, sy - 0.0, sz - g
    state[S_SAT] = 1.0 if sat else 0.0
    out[O_Q_I:O_Q_I + 3] = q_i
    out[O_CENTRE] = state[S_CENTRE]
    out[O_CENTRE + 1] = state[S_CENTRE + 1]
    sc_ = out[O_SCALARS:]
    sc_[0], sc_[1], sc_[2], sc_[3], sc_[4], sc_[5], sc_[6] = k_d, m_eff, l_i, l_i0, yield_m, yi, t_mag
    sc_[7] = _np_sum(w, 0, m)
    sc_[8] = 1.0 if sat else 0.0
    return out


@njit(cache=True)
def hold_neighbours(cur_p, cur_v, pay, pay_v, rel_h, age_h, hold_s, merge2):
    """Tracked neighbours (weight 1) plus the held ones: lost tracks at pay + rel while
    0 <= age < hold_s, weight 1 - age/hold_s, dropped (keep False) once aged out or a track is
    closer than sqrt(merge2) (numpy's min of the rows' sums of squares). Returns stacked
    (points, velocities (held: pay_v), weights, keep)."""
    m = cur_p.shape[0]
    nh = rel_h.shape[0]
    keep = np.zeros(nh, dtype=np.bool_)
    hp = np.empty((nh, 3))
    hw = np.empty(nh)
    k = 0
    for r in range(nh):
        age = age_h[r]
        for c in range(3):
            hp[k, c] = pay[c] + rel_h[r, c]
        if not (0.0 <= age < hold_s):
            continue
        if m:
            dmin = math.inf
            nan = False
            for j in range(m):
                e0 = cur_p[j, 0] - hp[k, 0]
                e1 = cur_p[j, 1] - hp[k, 1]
                e2 = cur_p[j, 2] - hp[k, 2]
                s = e0 * e0 + e1 * e1 + e2 * e2
                if s != s:
                    nan = True
                elif s < dmin:
                    dmin = s
            if not nan and dmin < merge2:
                continue
        keep[r] = True
        hw[k] = 1.0 - age / hold_s
        k += 1
    pts = np.empty((m + k, 3))
    vel = np.empty((m + k, 3))
    w = np.ones(m + k)
    pts[:m] = cur_p
    vel[:m] = cur_v
    for r in range(k):
        pts[m + r] = hp[r]
        vel[m + r] = pay_v
        w[m + r] = hw[r]
    return pts, vel, w, keep


_WARM = []


def warm_up() -> None:
    """Compile (or load from numba's cache) the dissipative kernels once per process, with the argument
    types the controllers pass, when the first controller is built: otherwise the first
    transport step would stall for the compile (seconds on a fresh checkout, while the
    autopilot's offboard stream waits)."""
    if _WARM:
        return
    z3, p0 = np.zeros(3), np.zeros((0, 3))
    dissipative_step(z3, z3, p0, p0, np.ones(0), z3, z3, z3, z3, z3, z3, np.zeros(0), z3, 0.0, 1.0, 0.0, 0.0,
                     0.0, True, np.ones(13), np.ones(27), np.zeros(N_STATE))
    hold_neighbours(np.ones((1, 3)), np.zeros((1, 3)), z3, z3, np.zeros((1, 3)), np.zeros(1),
                    1.0, 0.36)
    _WARM.append(True)
