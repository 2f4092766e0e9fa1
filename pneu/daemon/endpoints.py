"""Where pneud listens and where pneuctl connects: one rule, used by both, so no flag is needed on one machine.

runtime_dir "auto": ``$XDG_RUNTIME_DIR/pneu`` when set, else ``/run/pneu`` for root, else
``/tmp/pneu-<uid>``. The command socket is ``ipc://<runtime_dir>/cmd.sock`` and the telemetry socket
``ipc://<runtime_dir>/telemetry.sock`` (local only, files with mode 0660). ``$PNEU_ENDPOINT`` or
``--endpoint`` (or the config) overrides the command endpoint; the telemetry endpoint is then derived
from it (ipc: ``<path>.telemetry``; tcp: port + 1) unless given too. Clients learn the telemetry
endpoint from ``status`` (``endpoints.telemetry``), so they only ever need the command endpoint.
"""

from __future__ import annotations

import os
from pathlib import Path


def runtime_dir(cfg, override: str | None = None) -> Path:
    value = override or cfg.daemon.runtime_dir
    if value != "auto":
        return Path(value)
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg:
        return Path(xdg) / "pneu"
    if os.geteuid() == 0:
        return Path("/run/pneu")
    return Path(f"/tmp/pneu-{os.getuid()}")


def state_dir(cfg, override: str | None = None) -> Path:
    value = override or cfg.daemon.state_dir
    if value != "auto":
        return Path(value)
    env = os.environ.get("STATE_DIRECTORY")  # systemd StateDirectory=
    if env:
        return Path(env.split(":")[0])
    if os.geteuid() == 0:
        return Path("/var/lib/pneu")
    return Path.home() / ".local" / "state" / "pneu"


def derive_telemetry(command: str) -> str:
    if command.startswith("tcp://"):
        host, _, port = command[len("tcp://"):].rpartition(":")
        return f"tcp://{host}:{int(port) + 1}"
    return command + ".telemetry"


def endpoints(cfg, endpoint: str | None = None, telemetry: str | None = None,
              runtime: str | None = None) -> tuple[str, str]:
    """(command, telemetry) endpoints after flags > $PNEU_ENDPOINT > config > the runtime-dir default."""
    command = endpoint or os.environ.get("PNEU_ENDPOINT") or None
    if command is None and cfg.daemon.command_endpoint != "auto":
        command = cfg.daemon.command_endpoint
    if command is None:
        rd = runtime_dir(cfg, runtime)
        command = f"ipc://{rd}/cmd.sock"
        tel = telemetry or (cfg.daemon.telemetry_endpoint if cfg.daemon.telemetry_endpoint != "auto"
                            else f"ipc://{rd}/telemetry.sock")
        return command, tel
    tel = telemetry or (cfg.daemon.telemetry_endpoint if cfg.daemon.telemetry_endpoint != "auto"
                        and not endpoint else derive_telemetry(command))
    return command, tel


def ipc_path(endpoint: str) -> Path | None:
    return Path(endpoint[len("ipc://"):]) if endpoint.startswith("ipc://") else None
