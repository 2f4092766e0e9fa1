"""`pneu-web` (also `pneuctl web`): the dashboard, a separate process and a pure client of pneud.

    pneu-web                                   # http://127.0.0.1:8780/, pneud on this machine's default socket
    pneu-web --bind 0.0.0.0 --access web.yaml  # reachable from the lab network: tokens per role (docs/web.md)

A bad option or access file is one error line and exit code 2; nothing starts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pneu.errors import UserError

DEFAULT_PORT = 8780


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bind", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only; "
                   "any other address needs --access)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"HTTP port (default {DEFAULT_PORT})")
    p.add_argument("--access", metavar="FILE", help="tokens per role and their CURVE keys for pneud (docs/web.md)")
    p.add_argument("--endpoint", help="pneud command endpoint (default: the local ipc socket; also $PNEU_ENDPOINT)")
    p.add_argument("--telemetry-endpoint", help="pneud telemetry endpoint (default: what pneud reports in status)")
    p.add_argument("--runtime-dir", help="runtime directory of pneud's default ipc sockets")
    p.add_argument("--key", help="pneud on tcp with CURVE, no --access: this client's .key_secret (an operator's)")
    p.add_argument("--server-key", help="pneud's public key file (server.key) for CURVE")
    p.add_argument("--rate-hz", type=float, default=50.0, help="points per second sent to the plots (20-50)")
    p.add_argument("--window-s", type=float, default=30.0, help="plot window in seconds (10-60)")
    p.add_argument("--max-upload-mb", type=float, default=64.0, help="largest upload accepted (default 64 MiB)")
    p.add_argument("--identified", metavar="FILE", help="identification results to show (default: identified.yaml "
                   "next to the rig configuration, when it exists)")


def build_options(args):
    """Check every option and build the server's Options (UserError: one line, exit 2)."""
    from pneu import config
    from pneu.daemon.auth import client_curve, is_loopback
    from pneu.daemon.endpoints import endpoints
    from pneu.kinematics import DeltaKinematics
    from pneu.web import access
    from pneu.web.server import Options

    if not 1 <= args.port <= 65535:
        raise UserError(f"--port must be 1-65535, got {args.port}")
    if not 20.0 <= args.rate_hz <= 50.0:
        raise UserError(f"--rate-hz must lie in [20, 50] points per second, got {args.rate_hz:g}")
    if not 10.0 <= args.window_s <= 60.0:
        raise UserError(f"--window-s must lie in [10, 60] s, got {args.window_s:g}")
    if not 0.0 < args.max_upload_mb <= 4096:
        raise UserError(f"--max-upload-mb must lie in (0, 4096], got {args.max_upload_mb:g}")
    cfg_path = getattr(args, "config", None)
    cfg = config.load(cfg_path) if cfg_path else config.default()
    loopback = is_loopback(args.bind)
    roles = None
    if args.access:
        roles = access.load(args.access, args.server_key)
    elif not loopback:
        raise UserError(f"refusing to listen on {args.bind} without --access: a dashboard reachable from other "
                        "machines needs a token per role (docs/web.md), or bind 127.0.0.1")
    default_curve = None
    if args.key or args.server_key and not args.access:
        if not (args.key and args.server_key):
            raise UserError("CURVE access needs both --key (the client's .key_secret) and --server-key (server.key)")
        default_curve = client_curve(args.key, args.server_key)
    command_ep = endpoints(cfg, args.endpoint, None, args.runtime_dir)[0]
    identified = Path(args.identified) if args.identified else (Path(cfg_path).parent if cfg_path
                                                                 else config.default_path().parent) / "identified.yaml"
    if args.identified and not identified.is_file():
        raise UserError(f"--identified {identified}: no such file")
    return Options(command_ep, args.telemetry_endpoint, roles, default_curve, cfg_path, args.rate_hz, args.window_s,
                   int(args.max_upload_mb * (1 << 20)), identified, loopback, DeltaKinematics.from_config(cfg),
                   cfg.control.period_s)


def serve(args) -> int:
    from aiohttp import web

    from pneu.web.server import make_app
    opts = build_options(args)
    app = make_app(opts)
    host = f"[{args.bind}]" if ":" in args.bind else args.bind
    print(f"pneu-web: http://{host}:{args.port}/ (pneud {opts.endpoint}"
          + (f", roles {', '.join(opts.roles)}" if opts.roles else ", no login: loopback only") + ")",
          file=sys.stderr, flush=True)
    try:
        web.run_app(app, host=args.bind, port=args.port, print=None, access_log=None, handle_signals=True)
    except OSError as exc:
        raise UserError(f"cannot listen on {args.bind}:{args.port}: {exc.strerror or exc}") from None
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pneu-web", description="The pneu dashboard: a web page beside the rig.")
    p.add_argument("--config", help="rig configuration (default: $PNEU_CONFIG, /etc/pneu/rig.yaml, config/rig.yaml)")
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return serve(args)
    except UserError as exc:
        print(f"pneu-web: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
