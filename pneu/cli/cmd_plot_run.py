"""`pneuctl plot-run FILE.tel`: the thesis's tracking figures from a job's telemetry (pneu.daemon.telemetry).

- fig_6_70_axis_A.png, fig_6_71_axis_B.png, fig_6_72_axis_C.png: per cylinder (a) piston reference and
  measured position, (b) tracking error, (c) control signal (valve voltage), as thesis Figs. 6.70-6.72.
- fig_6_73_end_effector.png: (a) end-effector position computed by forward kinematics (Eq. 4.15) from the
  measured pistons, with the reference, (b) the end-effector position error, as thesis Fig. 6.73.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pneu.cli.common import load_config
from pneu.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("plot-run", help="thesis-style tracking figures (6.70-6.73) from a telemetry file")
    p.add_argument("file", help="a .tel file (pneud's state dir telemetry/<job id>.tel)")
    p.add_argument("--out", help="output directory (default: next to the file, <name>-plots)")
    p.set_defaults(func=run)


def run(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pneu.daemon import telemetry
    from pneu.kinematics import DeltaKinematics

    try:
        tel = telemetry.read(args.file)
    except FileNotFoundError:
        raise UserError(f"{args.file}: no such file") from None
    except (ValueError, KeyError) as exc:
        raise UserError(str(exc)) from None
    if len(tel.data) < 2:
        raise UserError(f"{args.file}: fewer than 2 samples")
    cfg = load_config(args)
    kin = DeltaKinematics.from_config(cfg)
    out = Path(args.out) if args.out else Path(args.file).with_name(Path(args.file).stem + "-plots")
    out.mkdir(parents=True, exist_ok=True)
    t = tel["t_s"] - tel["t_s"][0]
    written = []
    for i, (ax, fig_no) in enumerate(zip("abc", (70, 71, 72))):
        ref, y, u = tel[f"q_ref_{ax}"], tel[f"y_{ax}"], tel[f"u_{ax}"]
        fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        axes[0].plot(t, ref, "r--", lw=1, label="reference")
        axes[0].plot(t, y, "b", lw=1, label="measured")
        axes[0].set_ylabel("piston y (mm)")
        axes[0].legend(loc="best")
        axes[0].set_title(f"(a) position tracking response, {ax.upper()}-axis cylinder")
        axes[1].plot(t, ref - y, "k", lw=1)
        axes[1].set_ylabel("error (mm)")
        axes[1].set_title(f"(b) position tracking error (max |e| {np.abs(ref - y).max():.3f} mm)")
        axes[2].plot(t, u, "g", lw=1)
        axes[2].set_ylabel("valve (V)")
        axes[2].set_xlabel("time (s)")
        axes[2].set_title("(c) control signal")
        fig.suptitle(f"Fig. 6.{fig_no} style: {tel.header.get('job', {}).get('name', '')}")
        fig.tight_layout()
        path = out / f"fig_6_{fig_no}_axis_{ax.upper()}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    step = max(1, len(t) // 20000)  # forward kinematics on at most ~20k samples
    q_ref = tel.columns("q_ref_a", "q_ref_b", "q_ref_c")[::step]
    q = tel.columns("y_a", "y_b", "y_c")[::step]
    p_ref = kin.forward_pistons(q_ref, check=False)
    p = kin.forward_pistons(q, check=False)
    ts = t[::step]
    fig = plt.figure(figsize=(11, 5))
    a3 = fig.add_subplot(1, 2, 1, projection="3d")
    a3.plot(p_ref[:, 0], p_ref[:, 1], p_ref[:, 2], "r--", lw=0.8, label="reference")
    a3.plot(p[:, 0], p[:, 1], p[:, 2], "b", lw=0.8, label="estimated (FK of measured pistons)")
    a3.set_xlabel("x (mm)")
    a3.set_ylabel("y (mm)")
    a3.set_zlabel("z (mm)")
    a3.legend(loc="best", fontsize=8)
    a3.set_title("(a) calculated end-effector position")
    a2 = fig.add_subplot(1, 2, 2)
    err = p_ref - p
    for k, name in enumerate("xyz"):
        a2.plot(ts, err[:, k], lw=0.8, label=f"e_{name}")
    a2.plot(ts, np.linalg.norm(err, axis=1), "k", lw=1, label="|e|")
    a2.set_xlabel("time (s)")
    a2.set_ylabel("error (mm)")
    a2.legend(loc="best", fontsize=8)
    a2.set_title(f"(b) end-effector position error (max |e| {np.nanmax(np.linalg.norm(err, axis=1)):.3f} mm)")
    fig.tight_layout()
    path = out / "fig_6_73_end_effector.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    for pth in written:
        print(pth)
    if tel.drops:
        print(f"note: {tel.drops} samples missing (sequence gaps)")
    return 0
