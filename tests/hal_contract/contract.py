"""The HAL contract as a reusable test suite (docs/hal.md, "Contract test suite").

Any backend runs it by importing these tests into its own test module and providing a ``hal_rig``
fixture that returns a fresh, unopened backend plus a probe of its output registers::

    from hal_contract.contract import *  # noqa: F401,F403  (the tests below)

    @pytest.fixture
    def hal_rig(cfg):
        hal = MyHal(cfg, ...)
        return hal, Probe(valve_codes=lambda: emulator.ao_codes(), extruder_on=lambda: emulator.do_bit(0))

``valve_codes()`` must return the three 12-bit codes the DAC outputs now (read back from the card or its
register emulator, not from the backend's own bookkeeping), ``extruder_on()`` the extruder output.
The suite needs nothing else: it checks the lifecycle, read/write/safe semantics, units and the
calibration chain, with numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from pneu.hal.base import Feedback, HalFault, HalState, HalStateError
from pneu.hal.calibration import Calibration

CENTRE_CODE = 2048  # 5.0 V on the 12-bit 0-10 V DAC: 5 * 4096 / 10


@dataclass
class Probe:
    valve_codes: Callable[[], np.ndarray]
    extruder_on: Callable[[], bool]


def _centred(probe: Probe) -> bool:
    return list(np.asarray(probe.valve_codes(), dtype=int)) == [CENTRE_CODE] * 3 and not probe.extruder_on()


def test_contract_starts_unconfigured_and_refuses_io(hal_rig):
    hal, _ = hal_rig
    assert hal.state == HalState.UNCONFIGURED
    with pytest.raises(HalStateError):
        hal.read()
    with pytest.raises(HalStateError):
        hal.write([5.0, 5.0, 5.0], False)
    with pytest.raises(HalStateError):
        hal.configure()
    with pytest.raises(HalStateError):
        hal.activate()


def test_contract_open_centres_valves_first(hal_rig):
    hal, probe = hal_rig
    hal.open()
    try:
        assert hal.state == HalState.INACTIVE
        assert _centred(probe)
    finally:
        hal.close()


def test_contract_lifecycle_order_enforced(hal_rig):
    hal, probe = hal_rig
    hal.open()
    try:
        with pytest.raises(HalStateError):
            hal.activate()          # INACTIVE -> ACTIVE skips configure
        with pytest.raises(HalStateError):
            hal.deactivate()
        hal.configure()
        assert hal.state == HalState.CONFIGURED
        with pytest.raises(HalStateError):
            hal.write([6.0, 5.0, 5.0], True)   # not active: nothing may reach the valves
        assert _centred(probe)
        hal.activate()
        assert hal.state == HalState.ACTIVE
        with pytest.raises(HalStateError):
            hal.open()
    finally:
        hal.close()


def test_contract_write_reaches_dac_codes(hal_rig, cfg):
    hal, probe = hal_rig
    cal = Calibration(cfg)
    hal.start()
    try:
        hal.write([7.0, 3.0, 5.0], True)
        # 7 V -> rint(7 * 409.6) = 2867, 3 V -> 1229 (1228.8), 5 V -> 2048
        assert list(np.asarray(probe.valve_codes(), dtype=int)) == [2867, 1229, 2048]
        assert probe.extruder_on() is True or probe.extruder_on() == 1
        assert list(cal.volts_to_dac([7.0, 3.0, 5.0])) == [2867, 1229, 2048]
        hal.write([12.0, -3.0, 9.99], False)  # clipped to the valve range, then to the DAC codes
        assert list(np.asarray(probe.valve_codes(), dtype=int)) == [4095, 0, 4092]
        assert not probe.extruder_on()
    finally:
        hal.close()


def test_contract_safe_centres_in_every_open_state(hal_rig):
    hal, probe = hal_rig
    hal.start()
    try:
        hal.write([9.0, 1.0, 8.0], True)
        hal.safe()
        assert _centred(probe)
        assert hal.state == HalState.ACTIVE    # safe() is an output action, not a transition
        hal.write([9.0, 1.0, 8.0], True)
        hal.deactivate()
        assert hal.state == HalState.CONFIGURED and _centred(probe)
        hal.read()                              # read still works when deactivated
        with pytest.raises(HalStateError):
            hal.write([9.0, 1.0, 8.0], True)
        hal.safe()
        assert _centred(probe)
    finally:
        hal.close()
    assert hal.state == HalState.CLOSED and _centred(probe)
    hal.close()  # twice is fine
    with pytest.raises(HalStateError):
        hal.read()


def test_contract_feedback_shapes_units_and_sequence(hal_rig, cfg):
    hal, _ = hal_rig
    cal = Calibration(cfg)
    hal.start()
    try:
        fb1 = hal.read()
        assert isinstance(fb1, Feedback)
        seq1, t1 = fb1.seq, fb1.t_s
        counts1 = fb1.counts.copy()
        assert fb1.counts.shape == (3,) and fb1.counts.dtype == np.int64
        assert fb1.pistons_mm.shape == (3,) and fb1.pressures_bar.shape == (3, 2)
        assert isinstance(fb1.digital_in, (int, np.integer))
        # gauge pressures on the 0-10 bar sensors, quantized to the 12-bit ADC (10/4096 bar steps)
        assert np.all(fb1.pressures_bar >= 0.0) and np.all(fb1.pressures_bar <= cfg.sensors.pressure_full_scale_bar)
        lsb = cal.adc_to_bar(1)
        assert np.allclose(fb1.pressures_bar / lsb, np.rint(fb1.pressures_bar / lsb), atol=1e-9)
        np.testing.assert_array_equal(fb1.pistons_mm, cal.counts_to_mm(fb1.counts, hal.zero_counts))
        hal.write([5.0, 5.0, 5.0], False)
        fb2 = hal.read()
        assert fb2 is fb1                       # filled in place, no allocation per tick
        assert fb2.seq == seq1 + 1
        assert fb2.t_s >= t1 and math.isfinite(fb2.t_s)
        assert np.all(np.abs(fb2.counts - counts1) < 100_000)   # no wrap artefacts between two samples
    finally:
        hal.close()


def test_contract_set_zero_defines_piston_positions(hal_rig, cfg):
    hal, _ = hal_rig
    cal = Calibration(cfg)
    hal.start()
    try:
        fb = hal.read()
        zero = fb.counts.copy() - np.array([1000, 2000, 3000], dtype=np.int64)
        hal.set_zero(zero)
        fb = hal.read()
        np.testing.assert_array_equal(fb.pistons_mm, cal.counts_to_mm(fb.counts, zero))
        expected = cal.counts_to_mm(fb.counts - zero)
        np.testing.assert_allclose(fb.pistons_mm, expected, atol=0)
    finally:
        hal.close()


def test_contract_bad_command_faults_to_safe_error(hal_rig):
    hal, probe = hal_rig
    hal.start()
    try:
        hal.write([8.0, 2.0, 6.0], True)
        with pytest.raises(HalFault):
            hal.write([float("nan"), 5.0, 5.0], True)
        assert hal.state == HalState.ERROR
        assert hal.error
        assert _centred(probe)
        for call in (hal.read, hal.activate, hal.configure):
            with pytest.raises(HalStateError):
                call()
        with pytest.raises(HalStateError):
            hal.write([5.0, 5.0, 5.0], False)
    finally:
        hal.close()
    assert hal.state == HalState.CLOSED and _centred(probe)


def test_contract_fail_enters_error_after_safe(hal_rig):
    hal, probe = hal_rig
    hal.start()
    try:
        hal.write([10.0, 0.0, 10.0], True)
        hal.fail("test: following error")
        assert hal.state == HalState.ERROR and hal.error == "test: following error"
        assert _centred(probe)
    finally:
        hal.close()


def test_contract_context_manager_closes_safe(hal_rig):
    hal, probe = hal_rig
    with hal.start():
        hal.write([9.5, 0.5, 9.5], True)
    assert hal.state == HalState.CLOSED and _centred(probe)


def test_contract_reopen_after_close(hal_rig):
    hal, probe = hal_rig
    hal.start()
    hal.close()
    hal.open()
    try:
        assert hal.state == HalState.INACTIVE and _centred(probe)
        hal.configure()
        hal.read()
    finally:
        hal.close()
