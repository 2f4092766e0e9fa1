"""`pneuctl keys`: CURVE key files for remote access to pneud (issue 8; docs/security.md).

    pneuctl keys init DIR                                  # server key pair, operators/ observers/
    pneuctl keys add-client DIR NAME --role operator|observer
    pneuctl keys list DIR

Then run ``pneud --keys DIR --endpoint tcp://0.0.0.0:PORT`` on the rig, and give a client its
``DIR/clients/NAME.key_secret`` and ``DIR/server.key``: ``pneuctl status --key NAME.key_secret
--server-key server.key --endpoint tcp://RIG:PORT`` (every command that talks to pneud takes them).
"""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("keys", help="CURVE key files for remote pneud access (init, add-client, list)")
    ks = p.add_subparsers(dest="keys_cmd", required=True)
    q = ks.add_parser("init", help="new keys directory: server key pair, empty operators/ and observers/")
    q.add_argument("dir")
    q.set_defaults(func=run_init)
    q = ks.add_parser("add-client", help="a client key pair; its public key goes to the role's directory")
    q.add_argument("dir")
    q.add_argument("name", help="client name (file name of its keys)")
    q.add_argument("--role", required=True, choices=("operator", "observer"),
                   help="operator: jobs and motion; observer: status, jobs list, telemetry")
    q.set_defaults(func=run_add)
    q = ks.add_parser("list", help="the clients allowed, by role")
    q.add_argument("dir")
    q.set_defaults(func=run_list)


def run_init(args) -> int:
    from pneu.daemon import auth
    public = auth.init_keys(args.dir)
    print(f"keys: server key pair in {args.dir} (public {public}); add clients with "
          f"`pneuctl keys add-client {args.dir} NAME --role operator|observer`")
    return 0


def run_add(args) -> int:
    from pneu.daemon import auth
    secret, installed = auth.add_client(args.dir, args.name, args.role)
    print(f"keys: {args.role} {args.name}: client key {secret} (give it with {Path(args.dir) / 'server.key'} "
          f"to the client), allowed as {installed}; restart pneud to load it")
    return 0


def run_list(args) -> int:
    from pneu.daemon import auth
    d = Path(args.dir)
    if not (d / "server.key_secret").is_file():
        raise auth.AccessError(f"keys: {d} is not a keys directory (run `pneuctl keys init {d}`)")
    for role, sub in auth.ROLE_DIRS.items():
        names = sorted(p.stem for p in (d / sub).glob("*.key"))
        print(f"{role}s: {', '.join(names) if names else '(none)'}")
    return 0
