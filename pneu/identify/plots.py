"""Figures of an identification (``--plots DIR``), in the style of pneu.control.plots: the friction-velocity
curve with its fit, the valve flow map (C a(s) against the command, with the dead-zone model), and the
chamber fill responses with the identified model's pressure overlaid (:func:`fill_model_bar`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _fit_figure(plt, path: Path, curves, title: str, xlabel: str, ylabel: str, meas_style: dict) -> str:
    """One row of three axis panels, each the measured points and the fitted model over them.
    ``curves[i]`` = (x measured, y measured, measured label, x model, y model, model label); ``title``
    is formatted with the panel letter and the axis name."""
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
    for i, (xm, ym, meas_label, xf, yf, fit_label) in enumerate(curves):
        ax[i].plot(xm, ym, "bo", label=meas_label, **meas_style)
        ax[i].plot(xf, yf, "r--", lw=1.2, label=fit_label)
        ax[i].set_title(title.format(panel="abc"[i], axis="ABC"[i]))
        ax[i].set_xlabel(xlabel)
        ax[i].grid(True, alpha=0.3)
    ax[0].set_ylabel(ylabel)
    ax[0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _friction_curves(fit: dict, raw: dict, breakaway: dict) -> list:
    """Measured friction (the speed bins of the per-tick balance) against speed and the Stribeck fit
    (PLANT.md 2.1) per axis."""
    curves = []
    for i in range(3):
        v_i, f_i = np.asarray(raw["v"][i], dtype=float), np.asarray(raw["f"][i], dtype=float)
        v = np.linspace(0.0, (v_i.max() if v_i.size else 100.0) * 1.05, 200) * 1e-3
        fs = breakaway.get("breakaway_n", [float(f_i[0]) if f_i.size else fit["coulomb_n"][i]] * 3)[i]
        vs = fit["stribeck_speed_mm_s"][i] * 1e-3
        e = np.exp(-(v / max(vs, 1e-6)) ** 2)
        model = fit["coulomb_n"][i] + (fs - fit["coulomb_n"][i]) * e + fit["viscous_n_s_per_m"][i] * v
        curves.append((v_i, f_i, "A dP - (M q'' + C q' + G), down/up mean per speed bin", v * 1e3, model, "Stribeck fit"))
    return curves


def _valve_curves(raw: dict) -> list:
    """Pulse conductances against the command and the fitted edge model per valve (as met from the centre)."""
    curves = []
    for i in range(3):
        fit = raw["fits"][i]
        s = np.linspace(np.nanmin(raw["s"][:, i]), np.nanmax(raw["s"][:, i]), 400)
        n = fit["exponent"]
        model = fit["k_hi"] * np.maximum(0, s - fit["e_hi"]) ** n - fit["k_lo"] * np.maximum(0, fit["e_lo"] - s) ** n
        curves.append((raw["s"][:, i], raw["g"][:, i] * 1e9, "pulses", s, model * 1e9, "edge model"))
    return curves


def fill_model_bar(data: dict, cfg, rec: dict, k0: int, i: int, row: int, n: int) -> np.ndarray | None:
    """The identified model's pressure (bar gauge) of chamber ``row`` (0 = A, 1 = B) of axis ``i`` over the
    ticks k0 .. k0 + n of a fill: silent for the measured dead time, then the adiabatic chamber equation
    (PLANT.md 1.4) dp/dt = kappa (R T C a N(p_s, p) - p A x') / (V0 + A x), integrated from the measured
    pressure, with the identified values only: the valve's null, overlap, hysteresis, metering exponent and
    C of that direction (valves), V0 and the dead time (chambers); x and x' from the measured piston. The
    opening of a fill met from the centre is command - null - (overlap + hysteresis), its area fraction
    (opening / (1 - edge))^exponent (PLANT.md 1.3). The closed-centre leaks and the wall's heat are left
    out (the chambers fit has them per pose; the valves step's edge at these small openings carries what
    it measured there). None where the file lacks a group it needs."""
    from pneu.identify.estimators import fill_normaliser
    from pneu.identify.steps import Context
    v, ch = data.get("valves"), data.get("chambers")
    if not v or not ch or "flow_map_exponent" not in v:
        return None
    cx = Context(cfg)
    dt = cx.period_s
    side = 1.0 if row == 0 else -1.0
    s = cx.command_fraction(rec["u_v"][:, i])  # in the steps' convention, as the fitted edges are
    edge = v["dead_band"][i] + v.get("valve_hysteresis", [0.0] * 3)[i]
    c = (v["sonic_conductance_pos_m3_per_s_pa"] if row == 0 else v["sonic_conductance_neg_m3_per_s_pa"])[i]
    expo = v["flow_map_exponent"][i]
    v0 = (ch["dead_volume_a_cm3"] if row == 0 else ch["dead_volume_b_cm3"])[i] * 1e-6
    lag = int(round(ch["delay_s"][i] / dt))
    y = rec["q_mm"][:, i] * 1e-3
    x = y if row == 0 else cx.stroke_m - y
    p_amb = cx.p_amb
    out = np.full(n + 1, np.nan)
    p = rec["p_bar"][k0 + lag, i, row] * 1e5 + p_amb
    b = v.get("critical_pressure_ratio_assumed", cx.b)
    for k in range(k0 + lag, k0 + n):
        out[k - k0] = (p - p_amb) * 1e-5
        o = side * (s[k - lag] - v["null_offset"][i]) - edge
        a = (max(0.0, o) / max(1e-6, 1.0 - edge)) ** expo
        mdot = c * a * float(fill_normaliser(cx.p_s, p, b, cx.t_k))
        vol = v0 + cx.area_m2 * max(0.0, x[k])
        dx = (x[k + 1] - x[k - 1]) / (2.0 * dt) if 0 < k < len(x) - 1 else 0.0
        p += dt * cx.kappa * (cx.rt * mdot - p * cx.area_m2 * dx) / vol
    out[n] = (p - p_amb) * 1e-5
    return out


def draw(data: dict, raws: dict, out_dir, cfg=None) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    if "friction" in raws:
        paths.append(_fit_figure(plt, out / "friction_velocity.png",
                                 _friction_curves(data["friction"], raws["friction"], data.get("breakaway", {})),
                                 "({panel}) {axis}-axis friction", "piston speed (mm/s)", "friction force (N)", {}))
    if "valves" in raws:
        paths.append(_fit_figure(plt, out / "valve_flow_map.png", _valve_curves(raws["valves"]),
                                 "({panel}) valve {axis} flow map", "command (fraction of half range)",
                                 "C a(s) (l/(s bar))", {"ms": 3}))
    if "chambers" in raws:
        fig, ax = plt.subplots(2, 3, figsize=(12, 6.5))
        for (side, i), r in raws["chambers"].items():
            rec, starts = r["rec"], r["starts"]
            row = 0 if side == "a" else 1
            k0 = int(starts[-1])
            t = (rec["t_s"][k0 - 20:k0 + 60] - rec["t_s"][k0]) * 1e3
            p_meas = rec["p_bar"][k0 - 20:k0 + 60, i, row]
            a = ax[row, i]
            a.plot(t, p_meas, "b-", lw=0.9, label="measured")
            d = data["chambers"]["delay_s"][i] * 1e3
            model = fill_model_bar(data, cfg, rec, k0, i, row, 60) if cfg is not None else None
            if model is not None:
                a.plot(t[20:], model[:t.size - 20], "r--", lw=1.2, label=f"identified model, dead time {d:.1f} ms")
            else:  # a file without the valve values: the fill's slope after the measured dead time
                tt = t[(t > d) & (t < 40)]
                sl = np.polyfit(t[(t > d + 5) & (t < 40)], p_meas[(t > d + 5) & (t < 40)], 1)
                a.plot(tt, np.polyval(sl, tt), "r--", lw=1.2, label=f"fill slope, dead time {d:.1f} ms")
            a.set_title(f"({'abcdef'[3 * row + i]}) {'ABC'[i]}{row + 1} fill step")
            a.set_xlabel("time from command (ms)")
            a.grid(True, alpha=0.3)
            a.legend(loc="best", fontsize=7)
        ax[0, 0].set_ylabel("chamber pressure (bar)")
        fig.tight_layout()
        p = out / "step_responses.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
    return paths
