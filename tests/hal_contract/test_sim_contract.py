"""The HAL contract suite (contract.py) run on the simulated rig, virtual and realtime clocks."""

import numpy as np
import pytest

from hal_contract.contract import *  # noqa: F401,F403
from hal_contract.contract import Probe
from pneu.sim.backend import SimHal


@pytest.fixture(params=[("virtual", "nominal", "home"), ("virtual", "mismatched", "random"),
                        ("realtime", "nominal", "home")], ids=["virtual-nominal", "virtual-mismatched", "realtime"])
def hal_rig(request, cfg):
    clock, profile, start = request.param
    hal = SimHal(cfg, profile=profile, seed=3, clock=clock, start=start)
    return hal, Probe(valve_codes=lambda: np.array(hal.applied_codes), extruder_on=lambda: hal.extruder_on)
