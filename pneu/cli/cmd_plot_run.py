"""`pneuctl plot-run FILE.tel`: the thesis's tracking figures from a job's telemetry (pneu.daemon.telemetry).

- fig_6_70_axis_A.png, fig_6_71_axis_B.png, fig_6_72_axis_C.png: per cylinder (a) piston reference and
  measured position, (b) tracking error, (c) control signal (valve voltage), as thesis Figs. 6.70-6.72.
- fig_6_73_end_effector.png: (a) end-effector position computed by forward kinematics (Eq. 4.15) from the
  measured pistons, with the reference, (b) the end-effector position error, as thesis Fig. 6.73.
- trip_snapshot.png, when a fault ended the job (its ``<id>.trip.json`` beside the .tel file): the last
  ~200 ms before the trip (pneu.rt.snapshot): (a) pistons and reference, (b) chamber pressures, (c) valve
  commands, (d) the tripped check's statistic against its threshold, the trip instant marked.

``FILE`` may also be a trip snapshot itself: a ``.trip.json``, a ``pneuctl sim`` report of a run that
tripped (its ``trip_snapshot``), or ``pneuctl jobs --json`` output (the newest job with a snapshot, or
``--job ID``); then only trip_snapshot.png is drawn.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from pneu.cli.common import load_config
from pneu.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("plot-run", help="thesis-style tracking figures (6.70-6.73) from a telemetry file")
    p.add_argument("file", help="a .tel file (pneud's state dir telemetry/<job id>.tel)")
    p.add_argument("--out", help="output directory (default: next to the file, <name>-plots)")
    p.add_argument("--job", type=int, help="with `pneuctl jobs --json` output: the job whose trip to draw")
    p.set_defaults(func=run)


def run(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pneu.daemon import telemetry
    from pneu.kinematics import DeltaKinematics

    if str(args.file).endswith(".json"):
        trip = load_trip(args.file, args.job)
        out = Path(args.out) if args.out else Path(args.file).with_name(Path(args.file).stem + "-plots")
        out.mkdir(parents=True, exist_ok=True)
        print(draw_trip(trip, out / "trip_snapshot.png", plt))
        return 0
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
    written.append(_end_effector_figure(tel, t, kin, out, plt))
    trip_path = Path(args.file).with_suffix(".trip.json")
    if trip_path.exists():
        written.append(draw_trip(load_trip(trip_path, None), out / "trip_snapshot.png", plt))
    for pth in written:
        print(pth)
    if tel.drops:
        print(f"note: {tel.drops} samples missing (sequence gaps)")
    return 0


def load_trip(path, job_id: int | None) -> dict:
    """The trip snapshot in a .trip.json, a `pneuctl sim` report or `pneuctl jobs --json` output; one clear
    UserError naming the file when there is none."""
    import json

    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: not a JSON file ({exc})") from None
    if isinstance(doc, list):  # pneuctl jobs --json
        recs = [r for r in doc if isinstance(r, dict) and (job_id is None or r.get("id") == job_id)]
        if job_id is not None and not recs:
            raise UserError(f"{path}: no job {job_id}")
        recs = [r for r in recs if r.get("trip")]
        if not recs:
            raise UserError(f"{path}: no job with a trip snapshot" + (f" (job {job_id})" if job_id else ""))
        doc = recs[-1]["trip"]
    elif isinstance(doc, dict) and "trip_snapshot" in doc:
        doc = doc["trip_snapshot"]
    elif isinstance(doc, dict) and isinstance(doc.get("trip"), dict):
        doc = doc["trip"]
    if not isinstance(doc, dict) or "columns" not in doc:
        if isinstance(doc, dict) and doc.get("file"):  # an older journal entry: the columns are in the file
            return load_trip(doc["file"], None)
        raise UserError(f"{path}: holds no trip snapshot (a .trip.json, a sim report of a run that tripped, "
                        "or pneuctl jobs --json output)")
    return doc


def _col(trip: dict, name: str) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in trip["columns"][name]], dtype=float)


def draw_trip(trip: dict, path: Path, plt) -> Path:
    """The trip snapshot's figure: signals against time from the trip (ms), the trip tick at 0."""
    t_s = _col(trip, "t_s")
    row = trip.get("trip_row")
    t0 = t_s[row] if row is not None else (t_s[-1] if len(t_s) else 0.0)
    t = (t_s - t0) * 1e3
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    colours = ("tab:blue", "tab:orange", "tab:green")
    for i, ax in enumerate("abc"):
        axes[0].plot(t, _col(trip, f"q_ref_{ax}"), "--", color=colours[i], lw=1, label=f"{ax.upper()} reference")
        axes[0].plot(t, _col(trip, f"y_{ax}"), "-", color=colours[i], lw=1, label=f"{ax.upper()} measured")
        axes[1].plot(t, _col(trip, f"p1_{ax}"), "-", color=colours[i], lw=1, label=f"{ax.upper()} P1")
        axes[1].plot(t, _col(trip, f"p2_{ax}"), ":", color=colours[i], lw=1.2, label=f"{ax.upper()} P2")
        axes[2].plot(t, _col(trip, f"u_{ax}"), "-", color=colours[i], lw=1, label=f"{ax.upper()} valve")
    axes[0].set_ylabel("piston y (mm)")
    axes[0].set_title("(a) pistons and reference")
    axes[1].set_ylabel("gauge pressure (bar)")
    axes[1].set_title("(b) chamber pressures")
    axes[2].set_ylabel("valve command (V)")
    axes[2].set_title("(c) valve commands (centre = closed)")
    stat = trip.get("statistic")
    if stat is not None:
        axes[3].plot(t, _col(trip, "statistic"), "b-", lw=1, label="statistic")
        axes[3].plot(t, _col(trip, "threshold"), "r--", lw=1, label="threshold")
        axes[3].set_ylabel("statistic / threshold" if stat["unit"] == "1" else stat["unit"])
        checks = trip["columns"].get("margin_check") or [None]
        at_trip = checks[row] if row is not None and checks[row] else None
        axes[3].set_title(f"(d) {stat['name']}" + (f"; at the trip: {at_trip}" if at_trip else ""))
    else:
        axes[3].text(0.5, 0.5, "this fault has no per-tick statistic (see its message)", ha="center",
                     va="center", transform=axes[3].transAxes)
        axes[3].set_title("(d) check statistic")
    for a in axes:
        a.axvline(0.0, color="k", lw=0.8, ls="-.")
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper left", fontsize=7, ncol=3)
    axes[3].set_xlabel("time from the trip tick (ms)")
    fig.suptitle(textwrap.fill(f"trip snapshot: {trip['fault']['message']}", 110), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _end_effector_figure(tel, t, kin, out: Path, plt) -> Path:
    """Fig. 6.73 style: the end effector by forward kinematics (Eq. 4.15) of the measured pistons."""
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
    return path
