"""`pneuctl identify`: measure the rig's sensors, valves, chambers and friction (docs/identify.md).

    pneuctl identify --supply-on [--only STEP,...] [--plots DIR]   on the rig, through the running pneud
    pneuctl identify --sim [--profile P --seed N] [--only STEP,...] [--plots DIR] [--supply-on]
    pneuctl identify --hal module:Class [...]
    pneuctl identify --dry-run [--only ...]        the steps, their bounds and rig time; nothing moves
    pneuctl identify --show                        the file and what changed since the previous one

The result goes to identified.yaml in pneud's state directory (``--state-dir``; the path is in
``pneuctl status``); the previous one is kept in its history/. With --sim the truth-vs-identified table
of the simulated rig is printed as well.
"""

from __future__ import annotations

import sys
from pathlib import Path

from pneu.cli.common import load_config
from pneu.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("identify", help="measure valves, chambers, friction and sensors (docs/identify.md)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true", help="headless on the simulated rig, in virtual time")
    where.add_argument("--hal", help="headless on a virtual-clock backend given as module:Class")
    p.add_argument("--profile", default="mismatched", choices=("nominal", "mismatched", "hard", "stiction", "stiction-mismatched"),
                   help="simulated rig's parameter profile (--sim)")
    p.add_argument("--seed", type=int, default=1, help="simulated rig's seed (--sim)")
    p.add_argument("--only", help="comma-separated steps: sensors, valves, chambers, breakaway, friction")
    p.add_argument("--dry-run", action="store_true", help="print the plan and bounds; nothing moves")
    p.add_argument("--show", action="store_true", help="print identified.yaml and the change from the previous one")
    p.add_argument("--plots", help="draw the figures (PNG) into this directory")
    p.add_argument("--state-dir", help="pneud's state directory (default: daemon.state_dir of the config)")
    p.add_argument("--supply-on", action="store_true",
                   help="confirm the air supply is on (the valve, chamber and friction steps open the valves)")
    from pneu.cli.cmd_daemon_client import _common
    _common(p)
    p.set_defaults(func=run)


def _state_dir(cfg, args) -> Path:
    from pneu.daemon.endpoints import state_dir
    return Path(state_dir(cfg, args.state_dir))


def run(args) -> int:
    from pneu import identified
    from pneu.identify.run import identify, plan_text, select

    cfg = load_config(args)
    names = select(args.only)
    sdir = _state_dir(cfg, args)
    if args.show:
        from pneu.identify.report import show
        print(show(sdir, cfg))
        return 0
    if args.dry_run:
        print(plan_text(names))
        from pneu.identify.programs import window_margin_mm
        print(f"bounds: soft limits {cfg.limits.soft_min_y_mm}..{cfg.limits.soft_max_y_mm} mm, joint speed <= "
              f"{cfg.limits.max_joint_speed_mm_s} mm/s, closed-loop axes within +-{window_margin_mm(cfg):.2f} mm of "
              f"their references (the following-error allowance + 1 mm), open-loop axes within +-3 mm of their "
              f"start (+-6 mm for the fill pulses near an end), every program <= 60 s")
        print(f"result: {sdir / identified.FILE_NAME}")
        return 0
    from pneu.identify.rig import ExperimentFault, HeadlessRig, ProgramAborted
    from pneu.kinematics import DeltaKinematics

    kin = DeltaKinematics.from_config(cfg)
    if not (args.sim or args.hal):
        return _through_pneud(args, cfg, kin, names)
    from pneu.hal import make_backend
    if args.sim:
        hal = make_backend("sim", cfg, profile=args.profile, seed=args.seed, clock="virtual", start="home")
        hal_name = f"sim profile={args.profile} seed={args.seed}"
    else:
        from pneu.hal import backend_class
        hal = backend_class(args.hal)(cfg)
        hal_name = args.hal
    known = None
    target = sdir / identified.FILE_NAME
    if target.exists():
        known = identified.load(target)
    rig = HeadlessRig(cfg, kin, hal)
    try:
        data, raws = identify(rig, cfg, names, known=known, supply_confirmed=args.supply_on or args.sim,
                              hal_name=hal_name)
    except ExperimentFault as exc:
        print(f"pneuctl: identification stopped, valves centred: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ProgramAborted):
        rig.close()
        print("pneuctl: identification aborted, valves centred; nothing written", file=sys.stderr)
        return 130
    finally:
        rig.close()
    _write_result(data, raws, sdir, cfg, args.plots)
    if args.sim:
        from pneu.identify.truth import rows, table
        rs = rows(data, hal.params)
        print(table(rs))
        print(f"{sum(r['ok'] for r in rs)} of {len(rs)} values within tolerance")
    return 0


def _through_pneud(args, cfg, kin, names) -> int:
    """The steps on the rig through the running pneud (its program command): pneud validates and plays each
    program in its loop (homed, READY, soft limits, following-error watch, the program's own window and speed
    bound); Ctrl-C aborts the running program (`pneuctl abort` from another terminal does the same). The
    result goes to pneud's state directory; pneud takes it at its next start."""
    from pneu import identified
    from pneu.cli.cmd_daemon_client import _client
    from pneu.identify.rig import DaemonRig, ExperimentFault, ProgramAborted
    from pneu.identify.run import identify

    client = _client(args)
    st = client.call("status")
    sdir = Path(args.state_dir) if args.state_dir else Path(st["identified"]["path"]).parent
    target = sdir / identified.FILE_NAME
    known = identified.load(target) if target.exists() else None
    rig = DaemonRig(client, cfg, kin, supply_confirmed=args.supply_on)
    try:
        data, raws = identify(rig, cfg, names, known=known, supply_confirmed=args.supply_on,
                              hal_name=f"pneud at {client.endpoint}")
    except ExperimentFault as exc:
        print(f"pneuctl: identification stopped, valves centred by pneud: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ProgramAborted) as exc:
        if isinstance(exc, KeyboardInterrupt):
            try:
                client.call("abort")
            except Exception:
                pass
        print("pneuctl: identification aborted, pneud holds where it stopped; nothing written", file=sys.stderr)
        return 130
    _write_result(data, raws, sdir, cfg, args.plots, "; pneud uses it from its next start")
    return 0


def _write_result(data, raws, sdir, cfg, plots_dir, note: str = "") -> None:
    """identified.yaml into ``sdir`` (the previous one kept as history), its summary, and the figures."""
    from pneu import identified
    path = identified.save(data, sdir)
    print(f"wrote {path} ({data['meta']['rig_time_s']:.1f} s of rig time){note}")
    for line in identified.summary(data, cfg):
        print(f"  {line}")
    if plots_dir:
        from pneu.identify.plots import draw
        for f in draw(data, raws, plots_dir, cfg):
            print(f"figure {f}")
