"""Figures of an identification (``--plots DIR``), in the style of pneu.control.plots: the friction-velocity
curve with its fit, the valve flow map (C a(s) against the command, with the dead-zone model), and the
chamber fill responses with the model's pressure slope overlaid."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def draw(data: dict, raws: dict, out_dir) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    if "friction" in raws:
        f = data["friction"]
        raw = raws["friction"]
        fig, ax = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
        for i in range(3):
            v = np.linspace(0.0, raw["v"].max() * 1.05, 200) * 1e-3
            fs = data.get("breakaway", {}).get("breakaway_n", [raw["f"][0, i]] * 3)[i]
            vs = f["stribeck_speed_mm_s"][i] * 1e-3
            e = np.exp(-(v / max(vs, 1e-6)) ** 2)
            model = f["coulomb_n"][i] + (fs - f["coulomb_n"][i]) * e + f["viscous_n_s_per_m"][i] * v
            ax[i].plot(raw["v"], raw["f"][:, i], "bo", label="measured A (dP down - dP up)/2")
            ax[i].plot(v * 1e3, model, "r--", lw=1.2, label="Stribeck fit")
            ax[i].set_title(f"({'abc'[i]}) {'ABC'[i]}-axis friction")
            ax[i].set_xlabel("piston speed (mm/s)")
            ax[i].grid(True, alpha=0.3)
        ax[0].set_ylabel("friction force (N)")
        ax[0].legend(loc="best", fontsize=8)
        fig.tight_layout()
        p = out / "friction_velocity.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
    if "valves" in raws:
        raw = raws["valves"]
        fig, ax = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
        for i in range(3):
            fit = raw["fits"][i]
            s = np.linspace(np.nanmin(raw["s"][:, i]), np.nanmax(raw["s"][:, i]), 400)
            model = fit["c0"] + fit["k_lo"] * np.minimum(0, s - fit["e_lo"]) + fit["k_hi"] * np.maximum(0, s - fit["e_hi"])
            ax[i].plot(raw["s"][:, i], raw["g"][:, i] * 1e9, "bo", ms=3, label="pulses")
            ax[i].plot(s, model * 1e9, "r--", lw=1.2, label="dead-zone model")
            ax[i].set_title(f"({'abc'[i]}) valve {'ABC'[i]} flow map")
            ax[i].set_xlabel("command (fraction of half range)")
            ax[i].grid(True, alpha=0.3)
        ax[0].set_ylabel("C a(s) (l/(s bar))")
        ax[0].legend(loc="best", fontsize=8)
        fig.tight_layout()
        p = out / "valve_flow_map.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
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
