"""Fixtures that run a real pneud (two processes) on the toy rig or the simulated rig, always cleaned up."""

from __future__ import annotations

from pathlib import Path

import pytest

from pneud_process import PneudProcess

HERE = Path(__file__).resolve().parent


class DaemonProc(PneudProcess):
    """A pneud whose loop can import the toy rig (tests/toyrig.py)."""

    def __init__(self, tmp: Path, args: list[str], state_dir: Path | None = None):
        super().__init__(tmp, args, state_dir=state_dir, import_dir=HERE.parent)  # tests/toyrig.py


@pytest.fixture
def pneud(tmp_path):
    """Factory: pneud(args) -> DaemonProc; every daemon started is stopped at teardown."""
    started = []

    def start(args=("--hal", "toyrig:ToyRig", "--clock", "virtual", "--controller", "fallback"), state_dir=None):
        d = DaemonProc(tmp_path, list(args), state_dir)
        started.append(d)
        return d

    yield start
    for d in started:
        d.stop()
        assert d.proc.poll() is not None
