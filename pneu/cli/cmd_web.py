"""`pneuctl web`: the same as `pneu-web` (pneu.web.main), the dashboard beside the rig."""

from __future__ import annotations


def register(sub) -> None:
    from pneu.web.main import add_arguments
    p = sub.add_parser("web", help="the web dashboard (a client of pneud): live state, plots, jobs, controls")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from pneu.web.main import serve
    return serve(args)
