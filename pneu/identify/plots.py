"""Figures of an identification (``--plots DIR``), in the style of pneu.control.plots: the friction-velocity
curve with its fit, the valve flow map (C a(s) against the command, with the dead-zone model), and the
chamber fill responses with the model's pressure slope overlaid."""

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


def draw(data: dict, raws: dict, out_dir) -> list[str]:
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
