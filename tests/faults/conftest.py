"""Fixtures of the fault tests: a real pneud (faults_daemon.Pneud) on the simulated rig with the
ground-truth recorder (faultrig.FaultRig), always stopped at teardown."""

from __future__ import annotations

import pytest

from faults_daemon import Pneud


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
