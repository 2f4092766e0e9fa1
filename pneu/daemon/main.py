"""`pneud`: the rig daemon. Two processes: the real-time loop (pneu.rt.loop) and the API
(pneu.daemon.api). Logs go to stderr (the journal under systemd). See docs/protocol.md.

    pneud --hal sim                      # simulated rig, real-time clock
    pneud --hal sim --clock virtual      # as fast as the plant computes (tests, CI)
    pneud --hal pci                      # the real rig
"""

from __future__ import annotations

import argparse
import sys

from pneu.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pneud", description="pneu rig daemon: 1 kHz loop + ZeroMQ job API")
    p.add_argument("--config", help="rig configuration (default: $PNEU_CONFIG, /etc/pneu/rig.yaml, config/rig.yaml)")
    p.add_argument("--hal", default="sim", help="HAL backend: sim, pci or module:Class (default sim)")
    p.add_argument("--clock", choices=("realtime", "virtual"), default="realtime",
                   help="realtime: absolute 1 ms deadlines; virtual: no sleeping, time advances one period per tick")
    p.add_argument("--best-effort", action="store_true",
                   help="no SCHED_FIFO, no CPU pinning, no spinning (daemon.rt_fifo false, rt_cpu -1, spin_s 0): "
                        "a simulated rig that shares the machine with a rig daemon must never compete with it")
    p.add_argument("--start", choices=("random", "home"), default="random",
                   help="simulated rig only: initial pose and encoder offsets (default random)")
    p.add_argument("--seed", type=int, default=0, help="simulated rig only: random seed")
    p.add_argument("--profile", default=None, help="simulated rig only: plant profile (see pneu.sim)")
    p.add_argument("--controller", choices=("best", "thesis", "fallback"), default="best",
                   help="control scheme (pneu.control.controller); fallback = the daemon's plain P loop")
    p.add_argument("--path-ring-samples", type=int, default=1 << 16,
                   help="size of the shared path ring the API streams ahead of the loop (default 65536 = 65 s)")
    p.add_argument("--spool-samples", type=int, default=1 << 16,
                   help="rows of a job's path the preparation process builds ahead (default 65536 = 65 s)")
    p.add_argument("--endpoint", help="command endpoint (default ipc://<runtime dir>/cmd.sock; also $PNEU_ENDPOINT)")
    p.add_argument("--telemetry-endpoint", help="telemetry endpoint (default derived from the command endpoint)")
    p.add_argument("--runtime-dir", help="directory of the ipc sockets (default $XDG_RUNTIME_DIR/pneu or /run/pneu)")
    p.add_argument("--state-dir", help="journal, stored jobs and telemetry (default /var/lib/pneu or ~/.local/state/pneu)")
    p.add_argument("--keys", metavar="DIR", help="CURVE keys directory (pneuctl keys init): required for a non-loopback "
                   "tcp endpoint; roles from DIR/operators and DIR/observers (docs/security.md)")
    p.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="simulated rig only: inject a fault, name[@at_s][:key=value,...] (pneu.sim.faults), repeatable")
    p.add_argument("--hal-opt", action="append", default=[], metavar="KEY=VALUE",
                   help="a keyword argument of the HAL backend, e.g. state_file=cards.bin for pneu.drivers.pcihal:EmulatedPciHal")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except UserError as exc:
        print(f"pneud: error: {exc}", file=sys.stderr)
        return exc.exit_code


def _value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def probe_backend(name: str) -> tuple[frozenset, bool]:
    """The keyword names the constructor of HAL backend ``name`` takes, and whether it drives the PCI cards,
    found in a short-lived child process. Importing a backend (the simulated rig's compiled plant, the JIT
    compiler's LLVM, scipy) would cost the API process ~80 MB it never uses (bench/bench_stream.py); only the loop
    process, which runs the backend, keeps it. An unknown or broken backend is still one error line before
    the daemon forks anything."""
    import json
    import os
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: resolve, answer, leave without running any of the parent's exit handlers
        code = 1
        try:
            os.close(r)
            try:
                import inspect
                from pneu.drivers.pcihal import PciHal
                from pneu.hal import backend_class
                cls = backend_class(name)
                names = [q.name for q in inspect.signature(cls.__init__).parameters.values()
                         if q.kind in (q.POSITIONAL_OR_KEYWORD, q.KEYWORD_ONLY)]
                answer = {"names": names, "pci": issubclass(cls, PciHal)}
            except UserError as exc:
                answer = {"error": str(exc)}
            except Exception as exc:  # a third-party module that fails on import: its own words, one line
                answer = {"error": f"HAL backend {name!r}: {type(exc).__name__}: {exc}"}
            with os.fdopen(w, "w") as f:
                json.dump(answer, f)
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    with os.fdopen(r) as f:
        text = f.read()
    os.waitpid(pid, 0)
    try:
        answer = json.loads(text)
    except ValueError:
        raise UserError(f"HAL backend {name!r}: its import ended the probing process") from None
    if "error" in answer:
        raise UserError(answer["error"])
    return frozenset(answer["names"]), bool(answer["pci"])


def hal_options(named, args) -> dict:
    """Keyword arguments for the backend whose constructor takes the keywords ``named``: the simulated-rig
    options (clock, start, seed, profile, faults) only where it names them (a PCI backend takes none of
    them), then --hal-opt."""
    options = {}
    for key, value in (("clock", args.clock), ("start", args.start), ("seed", args.seed),
                       ("profile", args.profile)):
        if key in named and value is not None:
            options[key] = value
    if args.fault:
        if "faults" not in named:
            raise UserError(f"--fault needs a simulated backend (one whose constructor takes faults=); "
                            f"{args.hal!r} does not")
        from pneu.sim.faults import parse_cli
        options["faults"] = [parse_cli(w) for w in args.fault]
    for item in args.hal_opt:
        key, eq, value = item.partition("=")
        if not eq or not key.isidentifier():
            raise UserError(f"--hal-opt {item!r}: expected KEY=VALUE")
        options[key] = _value(value)
    return options


def run(args) -> int:
    from pneu import config
    from pneu.daemon.api import Daemon, install_signals
    from pneu.daemon.endpoints import endpoints, runtime_dir, state_dir

    cfg = config.load(args.config) if args.config else config.default()
    if args.best_effort:
        cfg = cfg.with_overrides({"daemon": {"rt_fifo": False, "rt_cpu": -1, "spin_s": 0.0}})
    named, pci = probe_backend(args.hal)
    options = hal_options(named, args)
    keys = args.keys or (cfg.daemon.keys_dir if cfg.daemon.keys_dir != "none" else None)
    cmd_ep, tel_ep = endpoints(cfg, args.endpoint, args.telemetry_endpoint, args.runtime_dir)
    daemon = Daemon(cfg, args.hal, options, args.clock == "virtual", cmd_ep, tel_ep,
                    state_dir(cfg, args.state_dir), runtime_dir(cfg, args.runtime_dir), args.controller,
                    max(1024, args.path_ring_samples), keys_dir=keys, config_path=args.config,
                    spool_samples=max(1024, args.spool_samples), hal_is_pci=pci)
    install_signals(daemon)
    try:
        daemon.start()
        return daemon.serve()
    finally:
        daemon.close()


if __name__ == "__main__":
    sys.exit(main())
