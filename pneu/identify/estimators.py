"""The estimators: each inverts one plant equation of PLANT.md on recorded signals (docs/identify.md).
Pure numpy on arrays; nothing here moves anything."""

from __future__ import annotations

import math

import numpy as np

from pneu.control.models import RHO0_KG_M3, T0_K, flow_function


NOISE_DIFF_ORDER = 3  # k-th differences: white noise passes with variance C(2k, k) sigma^2, a slow signal
# at frequency f with gain (2 sin(pi f dt))^k: 0.13 at 20 Hz for k = 1, 0.002 for k = 3


def noise_sigma(x, lsb: float = 0.0, order: int = NOISE_DIFF_ORDER) -> tuple[float, float]:
    """White-noise sigma of a slowly varying signal from its ``order``-th differences: var(d^k x) = C(2k, k)
    (sigma^2 + lsb^2/12) (the floor quantisation adds uniform noise of width one LSB, independent per
    sample when the noise spans a few LSB, PLANT.md 5). Third differences, not first: a held piston's
    controller hunts around the valve's dead band at a few to tens of Hz, and first differences pass a
    0.05 bar oscillation at 20 Hz into sigma (+11 % on a 0.0066 bar sensor; measured: +30 % to +130 % on
    mismatched seeds 1 and 5). Returns (sigma, its relative standard error: 0.5 sqrt(2 S / n), S the sum of
    the squared autocorrelations of the k-th difference of white noise, 2.31 for k = 3)."""
    d = np.diff(np.asarray(x, dtype=float), n=order)
    var = float(np.mean(d * d)) / math.comb(2 * order, order) - lsb * lsb / 12.0
    coef = np.array([(-1) ** j * math.comb(order, j) for j in range(order + 1)], dtype=float)
    acf = np.correlate(coef, coef, "full") / float(coef @ coef)
    return math.sqrt(max(var, 0.0)), 0.5 * math.sqrt(2.0 * float(acf @ acf) / max(1, d.size))


def slope(t, x) -> tuple[float, float]:
    """Least-squares slope and its standard error."""
    t = np.asarray(t, dtype=float) - float(np.mean(t))
    x = np.asarray(x, dtype=float)
    stt = float(t @ t)
    b = float(t @ (x - x.mean())) / stt
    res = x - x.mean() - b * t
    se = math.sqrt(float(res @ res) / max(1, x.size - 2) / stt)
    return b, se


def psi(r: np.ndarray, b: float) -> np.ndarray:
    """ISO 6358 flow function (PLANT.md 1.1) over an array of pressure ratios."""
    return np.array([flow_function(float(x), b) for x in np.ravel(r)]).reshape(np.shape(r))


def fill_normaliser(p_up_pa, p_dn_pa, b: float, t_k: float):
    """rho0 p_up sqrt(T0/T) psi(p_dn/p_up): an ISO 6358 edge's mass flow per unit sonic conductance
    (PLANT.md 1.1), so that mass flow / this = C a(s)."""
    return RHO0_KG_M3 * p_up_pa * math.sqrt(T0_K / t_k) * psi(np.asarray(p_dn_pa) / np.asarray(p_up_pa), b)


def stribeck_fit(v_m_s, f_n, f_s_n: float, f_se_n=None, vs_max_m_s: float = 0.05):
    """Fit F(v) = F_C + (F_S - F_C) exp(-(v/v_s)^2) + sigma2 v (the steady state of LuGre, PLANT.md 2.1) to
    steady friction levels, with the breakaway F_S measured separately: a grid over v_s from 2 mm/s to
    ``vs_max_m_s``, linear least squares for (F_C, sigma2), weighted by the levels' standard errors
    ``f_se_n`` when given.
    Returns (F_C, sigma2, v_s, rms, F_C sigma, sigma2 sigma): the sigmas from the weighted covariance,
    scaled by the chi^2 per degree of freedom where there is one and it exceeds 1."""
    v = np.abs(np.asarray(v_m_s, dtype=float))
    f = np.asarray(f_n, dtype=float)
    w = np.ones_like(f) if f_se_n is None else 1.0 / np.maximum(np.asarray(f_se_n, dtype=float), 1e-3)
    best = None
    for vs in np.geomspace(0.002, vs_max_m_s, 60):
        e = np.exp(-(v / vs) ** 2)
        # F - F_S e = F_C (1 - e) + sigma2 v
        a = np.column_stack([1.0 - e, v])
        coef, *_ = np.linalg.lstsq(a * w[:, None], (f - f_s_n * e) * w, rcond=None)
        r = (f - f_s_n * e - a @ coef) * w
        ssr = float(r @ r)
        if best is None or ssr < best[0] - 1e-12:
            best = (ssr, coef, vs, a)
    ssr, coef, vs, a = best
    dof = v.size - 3
    resid = f - f_s_n * np.exp(-(v / vs) ** 2) - a @ coef
    if f_se_n is None:
        scale = ssr / max(1, dof)
    else:
        scale = max(1.0, ssr / dof) if dof > 0 else 1.0
    cov = np.linalg.pinv((a * w[:, None]).T @ (a * w[:, None])) * scale
    return (float(coef[0]), float(coef[1]), float(vs), math.sqrt(float(resid @ resid) / max(1, v.size - 2)),
            math.sqrt(max(cov[0, 0], 0.0)), math.sqrt(max(cov[1, 1], 0.0)))


EDGE_GRID_STEP = 0.0005      # edge positions, fraction of half range (PLANT.md 1.3's null offset +-2 %, band 0-5 %)
EDGE_GRID = np.round(np.arange(-0.12, 0.12 + 1e-12, EDGE_GRID_STEP), 6)
BACKLASH_MAX = 0.003  # the spool's backlash half-width h, at most (PLANT.md 5: <= ~0.3 %)
HYSTERESIS_GRID = np.round(np.arange(0.0, 2.0 * BACKLASH_MAX + 1e-7, EDGE_GRID_STEP), 6)  # twice that searched
# area ~ a^n: 1 a linear edge, > 1 progressive. Steps of 0.025: C is the wide pulses' k extrapolated from
# a ~ 0.3 to 1, so a step in n moves it by 0.3^-dn (6 % at 0.05, 3 % at 0.025)
EXPONENT_GRID = np.round(np.arange(0.80, 1.8001, 0.025), 4)


CENTRE_FLOW_GRID = np.round(np.arange(-0.01, 0.01 + 1e-12, 0.001), 6)  # x the nominal C (see edge_fit)
CENTRE_FLOW_PRIOR = 0.005  # 1-sigma of the closed-centre net flow, fraction of the nominal full-open C


def edge_fit(s, g, weight, approach, c_nominal):
    """Fit a valve's flow against its command with the physics of PLANT.md 1.3 and a spool backlash:

        g(s) = c0 + k_hi max(0, s - e_hi + h (1 - a))^n - k_lo max(0, e_lo - s + h (1 + a))^n

    s the command fraction of each pulse, g its measured C a(s) (m^3/(s Pa)), a = +1 for a pulse whose
    command was reached from below, -1 from above (``approach``). A backlash of half-width h leaves the
    spool h behind the command, so the edges met from the centre are e_hi = s_off + d + h and
    e_lo = s_off - d - h, the ones met from beyond 2 h closer together: null s_off = (e_hi + e_lo)/2,
    overlap d = (e_hi - e_lo)/2 - h. n is the metering edge's area exponent (area ~ a^n; 1 for PLANT.md
    1.3's linear opening), shared by both sides. c0 is the closed-centre net flow (the chamber-to-chamber
    seal leak and the edges' leaks, PLANT.md 1.3-1.4): measured between the edges when there is an overlap;
    with none it cannot be told from the edge by flows alone, and its prior (zero, 1-sigma
    CENTRE_FLOW_PRIOR of ``c_nominal``) puts the null where the flow crosses zero.

    Weighted least squares (``weight`` = 1/variance per pulse): a grid over (e_hi, e_lo, h, n, c0) with
    closed-form k per side (for given c0, h, n the two sides separate but for the constraint d >= 0).
    Uncertainties from the profile of the chi^2 (delta chi^2 = 1 with the chi^2 scaled to its minimum per
    degree of freedom), bounded conservatively per edge. Returns null, overlap, hysteresis, exponent, the
    edges, k per side, C at full opening per side and the 1-sigma half ranges."""
    s = np.asarray(s, dtype=float)
    g = np.asarray(g, dtype=float)
    w = np.asarray(weight, dtype=float)
    ap = np.asarray(approach, dtype=float)
    e, h, n = EDGE_GRID, HYSTERESIS_GRID, EXPONENT_GRID
    c0 = CENTRE_FLOW_GRID * c_nominal
    n_e, n_h, n_n, n_c = e.size, h.size, n.size, c0.size
    x_pos = s[None, None, :] - e[:, None, None] + h[None, :, None] * (1.0 - ap)[None, None, :]
    x_neg = e[:, None, None] - s[None, None, :] + h[None, :, None] * (1.0 + ap)[None, None, :]
    # T(c0) = sum w (g - c0)^2 (+ the prior); per side sum w (g - c0) phi = A1 - c0 A0
    prior_w = 1.0 / (CENTRE_FLOW_PRIOR * c_nominal) ** 2
    ex = {}
    kk = {}
    for side, x, sign in (("pos", x_pos, 1.0), ("neg", x_neg, -1.0)):
        ex[side] = np.empty((n_e, n_h, n_n, n_c))
        kk[side] = np.empty((n_e, n_h, n_n, n_c))
        for j, nn in enumerate(n):
            phi = np.maximum(x, 0.0) ** nn
            a1, a0, den = phi @ (w * g), phi @ w, (phi * phi) @ w
            num = sign * (a1[..., None] - c0[None, None, :] * a0[..., None])
            with np.errstate(invalid="ignore", divide="ignore"):
                kv = np.where(den[..., None] > 0.0, num / den[..., None], 0.0)
            kv = np.maximum(kv, 0.0)          # a side's flow has that side's sign
            ex[side][:, :, j, :] = kv * num   # explained chi^2: (sum w (g - c0) phi)^2 / sum w phi^2
            kk[side][:, :, j, :] = kv
    total = float(w @ (g * g)) - 2.0 * c0 * float(w @ g) + c0 * c0 * (float(w.sum()) + prior_w)  # (n_c,)
    # best pair per (h, n, c0) under e_lo index <= e_hi index - 2 h / step (d >= 0): prefix maxima
    best_ssr = np.full((n_h, n_n, n_c), np.inf)
    lim_hi = np.zeros((n_h, n_e, n_n, n_c))   # per e_hi: the least chi^2 over the allowed e_lo
    lim_lo = np.zeros((n_h, n_e, n_n, n_c))   # per e_lo: the least chi^2 over the allowed e_hi
    for jh in range(n_h):
        shift = int(round(2.0 * h[jh] / EDGE_GRID_STEP))
        ep, en = ex["pos"][:, jh], ex["neg"][:, jh]                    # (n_e, n_n, n_c)
        pm = np.maximum.accumulate(en, axis=0)                          # max over e_lo index <= i
        sm = np.maximum.accumulate(ep[::-1], axis=0)[::-1]              # max over e_hi index >= i
        a_hi = np.full_like(ep, -np.inf)
        a_lo = np.full_like(en, -np.inf)
        a_hi[shift:] = ep[shift:] + pm[:n_e - shift]
        a_lo[:n_e - shift] = en[:n_e - shift] + sm[shift:]
        lim_hi[jh] = total[None, None, :] - a_hi
        lim_lo[jh] = total[None, None, :] - a_lo
        best_ssr[jh] = lim_hi[jh].min(axis=0)
    jh, jn, jc = np.unravel_index(int(np.argmin(best_ssr)), best_ssr.shape)
    ssr0 = float(best_ssr[jh, jn, jc])
    i_hi = int(np.argmin(lim_hi[jh, :, jn, jc]))
    shift = int(round(2.0 * h[jh] / EDGE_GRID_STEP))
    i_lo = int(np.argmax(ex["neg"][:i_hi - shift + 1, jh, jn, jc]))
    dof = max(1, s.size - 7)
    scale = ssr0 / dof
    thr = ssr0 + scale
    # profile: per (h, n, c0) the e_hi and e_lo each within delta chi^2 = 1 (with the best partner), a
    # conservative box for the null and the overlap
    ok_hi = lim_hi <= thr                       # (n_h, n_e, n_n, n_c)
    ok_lo = lim_lo <= thr
    big = 10.0
    e_b = e[None, :, None, None]
    hi_min = np.where(ok_hi, e_b, big).min(axis=1)
    hi_max = np.where(ok_hi, e_b, -big).max(axis=1)
    lo_min = np.where(ok_lo, e_b, big).min(axis=1)
    lo_max = np.where(ok_lo, e_b, -big).max(axis=1)
    any_ok = ok_hi.any(axis=1) & ok_lo.any(axis=1)   # (n_h, n_n, n_c)
    hb = h[:, None, None]
    null_lo = np.where(any_ok, 0.5 * (hi_min + lo_min), big).min()
    null_hi = np.where(any_ok, 0.5 * (hi_max + lo_max), -big).max()
    band_lo = np.where(any_ok, 0.5 * (hi_min - lo_max) - hb, big).min()
    band_hi = np.where(any_ok, 0.5 * (hi_max - lo_min) - hb, -big).max()
    ok_n = n[np.nonzero(any_ok)[1]]
    e_hi, e_lo, hy, ex_n = float(e[i_hi]), float(e[i_lo]), float(h[jh]), float(n[jn])
    band = 0.5 * (e_hi - e_lo) - hy
    kp, kn = float(kk["pos"][i_hi, jh, jn, jc]), float(kk["neg"][i_lo, jh, jn, jc])
    # full-open C per side: a = (s - edge)/(1 - d), area ~ a^n, so k = C / (1 - d)^n
    c_pos, c_neg = kp * (1.0 - band) ** ex_n, kn * (1.0 - band) ** ex_n
    # C's spread over the accepted (h, n, c0) at their best edges
    cs = []
    for a_h, a_n, a_c in zip(*np.nonzero(any_ok)):
        ih = int(np.argmin(lim_hi[a_h, :, a_n, a_c]))
        sh = int(round(2.0 * h[a_h] / EDGE_GRID_STEP))
        il = int(np.argmax(ex["neg"][:max(1, ih - sh + 1), a_h, a_n, a_c]))
        d_ = 0.5 * (e[ih] - e[il]) - h[a_h]
        cs.append(0.5 * (kk["pos"][ih, a_h, a_n, a_c] + kk["neg"][il, a_h, a_n, a_c]) * (1.0 - d_) ** n[a_n])
    cs = np.array(cs) if cs else np.array([0.5 * (c_pos + c_neg)])
    step = EDGE_GRID_STEP
    return {"null": 0.5 * (e_hi + e_lo), "band": band, "hysteresis": hy, "exponent": ex_n, "c0": float(c0[jc]),
            "e_hi": e_hi, "e_lo": e_lo, "k_hi": kp, "k_lo": kn, "c_pos": c_pos, "c_neg": c_neg,
            "null_sigma": max(0.5 * float(null_hi - null_lo), 0.5 * step),
            "band_sigma": max(0.5 * float(band_hi - band_lo), 0.5 * step),
            "exponent_sigma": max(0.5 * float(ok_n.max() - ok_n.min()) if ok_n.size else 0.0, 0.5 * (n[1] - n[0])),
            "c_rel_sigma": 0.5 * float(cs.max() - cs.min()) / max(0.5 * (c_pos + c_neg), 1e-30),
            "chi2_per_dof": scale}


# ---------------------------------------------------------------------------------------------- friction
def triangle_kernel(h: int) -> np.ndarray:
    """Unit-sum weights of the triangle of half-width 2h ticks: the weighting a second difference with step
    2h applies to q'' ((q[k+2h] - 2 q[k] + q[k-2h]) / (2h dt)^2 is q'' averaged with these weights)."""
    j = np.arange(-2 * h + 1, 2 * h)
    return (2.0 * h - np.abs(j)) / (2.0 * h) ** 2


def derivative_half_width(mass_kg: float, encoder_res_m: float, force_sigma_n: float, dt_s: float) -> int:
    """The least h (ticks) for which the inertia term's noise, M times the second difference of the
    encoder's quantisation (uniform, res^2/12 per reading: sqrt(6) res/sqrt(12) / (2h dt)^2), is no larger
    than the pressure force's per-sample noise ``force_sigma_n`` after the same triangle smoothing (its
    sum of squared weights): the smallest window, so the least smoothing of the stick-slip's force, at
    which the acceleration does not dominate the balance's noise."""
    q_sigma = encoder_res_m / math.sqrt(12.0)
    for h in range(1, 50):
        inertia = mass_kg * math.sqrt(6.0) * q_sigma / (2.0 * h * dt_s) ** 2
        w = triangle_kernel(h)
        if inertia <= force_sigma_n * math.sqrt(float(w @ w)):
            return h
    return 50


def smoothed_states(q_m, force_n, dt_s: float, h: int, lag_ticks: int):
    """Per tick of one pass (rows k = 2h + lag .. n - 2h - lag - 1): piston velocity and acceleration and
    the pressure force, each averaged with the same zero-phase triangle (triangle_kernel), the force read
    ``lag_ticks`` later (the sensors' first-order lag delays a slow signal by its time constant, PLANT.md
    5). ``q_m`` (n, 3) m, ``force_n`` (n, 3) A (p_A - p_B) N. Returns (rows, q, v, a, force)."""
    q = np.asarray(q_m, dtype=float)
    f = np.asarray(force_n, dtype=float)
    n = q.shape[0]
    w = triangle_kernel(h)
    k = np.arange(2 * h + lag_ticks, n - 2 * h - lag_ticks)
    v_raw = np.gradient(q, axis=0) / dt_s
    v = np.stack([np.convolve(v_raw[:, i], w, "same") for i in range(q.shape[1])], axis=1)[k]
    a = (q[k + 2 * h] - 2.0 * q[k] + q[k - 2 * h]) / (2.0 * h * dt_s) ** 2
    fs = np.stack([np.convolve(f[:, i], w, "same") for i in range(f.shape[1])], axis=1)[k + lag_ticks]
    return k, q[k], v, a, fs


def slid_distance(v_signed, moving, dt_s: float) -> np.ndarray:
    """Distance (m) slid since the current run began: the run is a stretch of consecutive ``moving``
    samples (speed in the pass's direction above the bound), ``v_signed`` the speed along that direction."""
    out = np.zeros(len(v_signed))
    acc = 0.0
    for j, (vv, m) in enumerate(zip(v_signed, moving)):
        acc = acc + vv * dt_s if m else 0.0
        out[j] = acc
    return out


def binned_levels(samples, per_sample: int, cell_m: float, iterations: int = 30):
    """Friction samples averaged per bin, with a position profile per direction taken out.

    ``samples``: {+1 (down), -1 (up): (speeds m/s > 0, friction magnitudes N, positions m, bin labels
    (int >= 0))}. The samples are modelled as f = L(bin) + O_d(cell of q): the steady curve's level per bin
    and, per direction d and ``cell_m`` piece of stroke, an offset of zero mean over the cells: the seals'
    ripple and the guide friction vary along the stroke (PLANT.md 2.2), and gravity's model error and the
    sensors' offsets (PLANT.md 5) enter the two directions with opposite signs. A bin whose samples come
    from a few places (the speed ramps at the stroke's ends) then reads the same curve as one from the
    whole stroke, and the mean of the two directions cancels the opposite-signed errors. Solved by
    alternating the two means (backfitting, ``iterations``). A bin is kept where both directions have at
    least ``per_sample`` samples (one smoothing window: closer samples share their noise). Its level is
    the mean of the two directions' means; its standard error per direction the residuals' spread over the
    root of the independent units among them: windows of ``per_sample`` samples, but not more than the
    cells they cover. Returns (mean speeds m/s, levels N, standard errors N, labels) of the kept bins in
    the order of their mean speed."""
    n_b = 1 + max(int(np.max(x[3], initial=-1)) for x in samples.values())
    data = {}
    for d, (v, f, q, b) in samples.items():
        v, f, q = (np.asarray(x, dtype=float) for x in (v, f, q))
        c = np.floor(q / cell_m).astype(int)
        c = c - (c.min() if c.size else 0)
        data[d] = (v, f, np.asarray(b, dtype=int), c)
    counts = {d: np.bincount(x[2], minlength=n_b) for d, x in data.items()}
    ok = np.ones(n_b, dtype=bool)
    for d in data:
        ok &= counts[d] >= per_sample
    offs = {d: np.zeros(int(x[3].max(initial=-1)) + 1) for d, x in data.items()}
    lev_d = {}
    for _ in range(iterations):
        for d, (v, f, b, c) in data.items():
            r = f - offs[d][c]
            lev_d[d] = np.bincount(b, weights=r, minlength=n_b) / np.maximum(counts[d], 1)
        for d, (v, f, b, c) in data.items():
            # the cells' offsets from the samples of the kept bins, zero mean over the cells that hold any
            use = ok[b]
            r = f[use] - lev_d[d][b[use]]
            nc = np.bincount(c[use], minlength=offs[d].size)
            o = np.bincount(c[use], weights=r, minlength=offs[d].size) / np.maximum(nc, 1)
            held = nc > 0
            if held.any():
                o[held] -= o[held].mean()
            offs[d] = np.where(held, o, 0.0)
    cen, lev, se, lab = [], [], [], []
    for j in np.nonzero(ok)[0]:
        parts = []
        for d, (v, f, b, c) in data.items():
            m = b == j
            r = f[m] - offs[d][c[m]]
            n_eff = max(1.0, min(m.sum() / per_sample, np.unique(c[m]).size))
            parts.append((v[m].mean(), r.mean(), r.var(ddof=1) / n_eff))
        cen.append(np.mean([p[0] for p in parts]))
        lev.append(np.mean([p[1] for p in parts]))
        se.append(0.5 * math.sqrt(sum(p[2] for p in parts)))
        lab.append(j)
    order = np.argsort(cen)
    return tuple(np.asarray(x)[order] for x in (cen, lev, se, lab))
