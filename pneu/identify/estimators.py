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


def dead_zone_fit(s, w, leak_scale, lo_bounds=(-0.12, 0.02), hi_bounds=(-0.02, 0.12)):
    """Fit w(s) = c0 + k_lo min(0, s - e_lo) + k_hi max(0, s - e_hi), e_lo <= e_hi (a valve's flow against
    its command around centre: closed between the edges, linear in the opening beyond, PLANT.md 1.3).
    Grid search over the edges with linear least squares for (c0, k_lo, k_hi). The closed-centre flow c0
    (the leaks) carries a prior of zero with scale ``leak_scale`` (about 1 % of the full-open flow, PLANT.md
    1.3): with a dead band it is measured between the edges and the prior does not matter; with none, c0
    and the edge are not separable by flows alone and the prior puts the null where the flow crosses zero.
    Returns a dict with the edges, slopes, the rms residual and each edge's 1-sigma range from the
    residual's rise (delta chi^2 = 1)."""
    s = np.asarray(s, dtype=float)
    w = np.asarray(w, dtype=float)
    prior = [0.0]  # weight of the c0 = 0 row, set after a first pass gives the residual scale

    def ssr(e_lo, e_hi):
        a = np.column_stack([np.ones_like(s), np.minimum(0.0, s - e_lo), np.maximum(0.0, s - e_hi)])
        a_aug = np.vstack([a, [prior[0], 0.0, 0.0]])
        coef, *_ = np.linalg.lstsq(a_aug, np.append(w, 0.0), rcond=None)
        r = w - a @ coef
        return float(r @ r) + (prior[0] * coef[0]) ** 2, coef

    best = (math.inf, 0.0, 0.0, None)
    for step, span in ((0.002, None), (0.0002, 0.004)):
        if span is not None:  # second pass: the prior, scaled by the first pass's residual
            prior[0] = math.sqrt(best[0] / max(1, s.size - 5)) / leak_scale
            best = (math.inf, best[1], best[2], None)
        if span is None:
            glo = np.arange(lo_bounds[0], lo_bounds[1] + 1e-12, step)
            ghi = np.arange(hi_bounds[0], hi_bounds[1] + 1e-12, step)
        else:
            glo = np.arange(best[1] - span, best[1] + span + 1e-12, step)
            ghi = np.arange(best[2] - span, best[2] + span + 1e-12, step)
        for e_lo in glo:
            for e_hi in ghi:
                if e_hi < e_lo:
                    continue
                v, coef = ssr(e_lo, e_hi)
                if v < best[0]:
                    best = (v, float(e_lo), float(e_hi), coef)
    v0, e_lo, e_hi, coef = best
    dof = max(1, s.size - 5)
    sigma2 = v0 / dof

    def spread(which):
        grid = np.arange(-0.01, 0.01 + 1e-12, 0.0005)
        ok = []
        for d in grid:
            lo, hi = (e_lo + d, e_hi) if which == 0 else (e_lo, e_hi + d)
            if hi >= lo and ssr(lo, hi)[0] <= v0 + sigma2:
                ok.append(d)
        return 0.5 * (max(ok) - min(ok)) if ok else 0.01

    return {"e_lo": e_lo, "e_hi": e_hi, "c0": float(coef[0]), "k_lo": float(coef[1]), "k_hi": float(coef[2]),
            "rms": math.sqrt(sigma2), "e_lo_sigma": max(spread(0), 2e-4), "e_hi_sigma": max(spread(1), 2e-4)}


def fill_normaliser(p_up_pa, p_dn_pa, b: float, t_k: float):
    """rho0 p_up sqrt(T0/T) psi(p_dn/p_up): an ISO 6358 edge's mass flow per unit sonic conductance
    (PLANT.md 1.1), so that mass flow / this = C a(s)."""
    return RHO0_KG_M3 * p_up_pa * math.sqrt(T0_K / t_k) * psi(np.asarray(p_dn_pa) / np.asarray(p_up_pa), b)


def stribeck_fit(v_m_s, f_n, f_s_n: float):
    """Fit F(v) = F_C + (F_S - F_C) exp(-(v/v_s)^2) + sigma2 v (the steady state of LuGre, PLANT.md 2.1) to
    constant-speed friction levels, with the breakaway F_S measured separately: a grid over v_s, linear
    least squares for (F_C, sigma2). Returns (F_C, sigma2, v_s, rms, F_C sigma, sigma2 sigma)."""
    v = np.abs(np.asarray(v_m_s, dtype=float))
    f = np.asarray(f_n, dtype=float)
    best = None
    for vs in np.geomspace(0.002, 0.05, 60):
        e = np.exp(-(v / vs) ** 2)
        # F - F_S e = F_C (1 - e) + sigma2 v
        a = np.column_stack([1.0 - e, v])
        coef, *_ = np.linalg.lstsq(a, f - f_s_n * e, rcond=None)
        r = f - f_s_n * e - a @ coef
        ssr = float(r @ r)
        if best is None or ssr < best[0]:
            best = (ssr, coef, vs, a)
    ssr, coef, vs, a = best
    dof = max(1, v.size - 3)
    cov = np.linalg.pinv(a.T @ a) * ssr / dof
    return (float(coef[0]), float(coef[1]), float(vs), math.sqrt(ssr / dof), math.sqrt(max(cov[0, 0], 0.0)),
            math.sqrt(max(cov[1, 1], 0.0)))
