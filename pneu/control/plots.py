"""Thesis-style figures of a headless run (Figs. 6.44-6.47): per axis (a) position response,
(b) tracking error, (c) control signal; and the end-effector (a) estimated position, (b) error."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def draw(result, kin, out_dir, title: str = "") -> list[str]:
    """Write axis_A.png, axis_B.png, axis_C.png and end_effector.png into out_dir; return the paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tel = result.telemetry
    n = result.ticks
    t = tel["t_s"] - tel["t_s"][0] if n else np.zeros(0)
    paths = []
    for i, name in enumerate("ABC"):
        fig, ax = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
        ax[0].plot(t, tel["q_ref_mm"][:, i], "r--", lw=1.2, label="reference")
        ax[0].plot(t, tel["q_mm"][:, i], "b-", lw=0.9, label="response")
        ax[0].set_ylabel("piston y (mm)")
        ax[0].legend(loc="best", fontsize=8)
        ax[0].set_title(f"(a) {name}-axis position tracking response")
        ax[1].plot(t, tel["q_ref_mm"][:, i] - tel["q_mm"][:, i], "b-", lw=0.8)
        ax[1].set_ylabel("error (mm)")
        ax[1].set_title("(b) position tracking error")
        ax[2].plot(t, tel["valve_v"][:, i], "b-", lw=0.6)
        ax[2].set_ylabel("valve (V)")
        ax[2].set_ylim(-0.3, 10.3)
        ax[2].set_xlabel("time (s)")
        ax[2].set_title("(c) control signal")
        for a in ax:
            a.grid(True, alpha=0.3)
        fig.suptitle(f"{title} {name}-axis cylinder".strip())
        fig.tight_layout()
        path = out / f"axis_{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(str(path))
    p_ref = result.traj.p_mm[:n]
    p_est = kin.forward_pistons(tel["q_mm"], check=False)
    fig, ax = plt.subplots(2, 1, figsize=(7.5, 7.0), sharex=True)
    for i, (name, col) in enumerate(zip("xyz", "rgb")):
        ax[0].plot(t, p_ref[:, i], col + "--", lw=1.2, label=f"{name} reference")
        ax[0].plot(t, p_est[:, i], col + "-", lw=0.8, label=f"{name} estimated")
        ax[1].plot(t, p_est[:, i] - p_ref[:, i], col + "-", lw=0.8, label=name)
    ax[1].plot(t, np.linalg.norm(p_est - p_ref, axis=1), "k-", lw=0.8, label="|e|")
    ax[0].set_ylabel("position (mm)")
    ax[0].set_title("(a) calculated end-effector position (FK of the measured pistons)")
    ax[0].legend(loc="best", fontsize=7, ncol=3)
    ax[1].set_ylabel("error (mm)")
    ax[1].set_xlabel("time (s)")
    ax[1].set_title("(b) calculated end-effector position error")
    ax[1].legend(loc="best", fontsize=7, ncol=4)
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle(f"{title} end-effector".strip())
    fig.tight_layout()
    path = out / "end_effector.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(str(path))
    return paths
