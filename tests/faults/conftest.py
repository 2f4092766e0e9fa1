"""Fixtures of the fault tests: a real pneud (faults_daemon.Pneud) on the simulated rig with the
ground-truth recorder (faultrig.FaultRig), always stopped at teardown; a CURVE keys directory."""

from __future__ import annotations

import pytest

from faults_daemon import Pneud
from pneu.daemon import auth


@pytest.fixture
def keys(tmp_path):
    """A CURVE keys directory (pneu.daemon.auth) with one operator, "op", and one observer, "obs"."""
    d = tmp_path / "keys"
    auth.init_keys(d)
    auth.add_client(d, "op", "operator")
    auth.add_client(d, "obs", "observer")
    return d


@pytest.fixture
def pneud(tmp_path):
    started = []

    def start(args, **kw):
        d = Pneud(tmp_path, list(args), **kw)
        started.append(d)
        return d

    yield start
    for d in started:
        d.stop()
