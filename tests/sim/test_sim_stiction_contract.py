"""The HAL contract suite (tests/hal_contract/contract.py) on the second plant family: the write kernel
(pneu.sim.tick.write_tick) runs its plant (pneu.sim.stiction.advance), so the DAC codes, centring,
faults-to-ERROR and in-place feedback are checked on it too."""

import numpy as np
import pytest

from hal_contract.contract import *  # noqa: F401,F403
from hal_contract.contract import Probe
from pneu.sim.backend import SimHal


@pytest.fixture(params=[("stiction", "home"), ("stiction-mismatched", "random")],
                ids=["virtual-stiction", "virtual-stiction-mismatched"])
def hal_rig(request, cfg):
    profile, start = request.param
    hal = SimHal(cfg, profile=profile, seed=3, clock="virtual", start=start)
    return hal, Probe(valve_codes=lambda: np.array(hal.applied_codes), extruder_on=lambda: hal.extruder_on)
