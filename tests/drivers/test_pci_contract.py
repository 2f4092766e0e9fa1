"""The HAL contract suite (tests/hal_contract/contract.py) run on PciHal over the register emulators.

The probe reads the PCI-1720U emulator's DAC outputs and the PCI-1710UL emulator's DO word, i.e. what the
cards would drive, not PciHal's own bookkeeping. Two variants: in-memory emulators, and file-backed ones
(the layout the kill -9 test and pneu-safe use) with a sensor voltage fed by a function.
"""

import numpy as np
import pytest

from hal_contract.contract import *  # noqa: F401,F403
from hal_contract.contract import Probe
from pneu.drivers.pcihal import EmulatedPciHal


@pytest.fixture(params=["memory", "file"])
def hal_rig(request, cfg, tmp_path):
    if request.param == "memory":
        hal = EmulatedPciHal(cfg)
    else:
        # 1.25 V on every pressure input = 1.25 bar gauge, an exact multiple of the ADC step
        hal = EmulatedPciHal(cfg, analog_in=lambda ch: 1.25, state_file=str(tmp_path / "cards.bin"))
    ao, ai = hal.cards.ao, hal.cards.ai
    channels, bit = cfg.daq.valve_channels, cfg.daq.extruder_do_bit
    return hal, Probe(valve_codes=lambda: np.array([ao.output_code(c) for c in channels]),
                      extruder_on=lambda: bool(ai.do_out >> bit & 1))
