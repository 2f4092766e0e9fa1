"""Fault injection in SimHal (issue 8 item 1): each fault changes exactly the channel it names."""

import time

import numpy as np
import pytest

from pneu.errors import UserError
from pneu.sim.backend import SimHal


def _up(cfg, **kw):
    hal = SimHal(cfg, start="home", **kw)
    hal.start()
    hal.set_zero(hal.known_zero_counts())
    return hal


def test_encoder_frozen_and_jump(cfg):
    hal = _up(cfg, faults=[{"name": "encoder_frozen", "at_s": 0.05, "axis": 1}])
    hal.inject("encoder_jump", at_s=0.05, axis=2, counts=-7000)
    seen = []
    for _ in range(100):
        hal.write([8.0, 8.0, 8.0], False)
        fb = hal.read()
        seen.append((fb.t_s, fb.counts.copy(), hal.truth()["pistons_mm"].copy()))
    before = [c for t, c, _ in seen if t < 0.05 - 1e-9]
    after = [(c, y) for t, c, y in seen if t >= 0.05 - 1e-9]
    frozen = {int(c[1]) for c, _ in after}
    assert len(frozen) == 1                                   # B's counter never changes again
    assert after[-1][1][1] - after[0][1][1] > 5.0             # while the piston truly moves > 5 mm
    scale = hal.params.axis[21]
    for c, y in after:                                        # C reads 7 mm short from the onset on
        assert abs((c[2] - hal.zero_counts[2]) / 1000.0 - (y[2] * scale[2] - 7.0)) < 0.0015
    c_last_before = before[-1][2]
    assert c_last_before - after[0][0][2] > 6000              # the jump shows in one sample


@pytest.mark.parametrize("name, code", [("pressure_open", 0), ("pressure_out_of_range", 4095)])
def test_pressure_open_and_out_of_range(cfg, name, code):
    hal = _up(cfg)
    hal.inject(name, at_s=0.01, axis=0, chamber=1)
    for _ in range(20):
        hal.write([6.0, 5.0, 5.0], False)
        fb = hal.read()
    assert hal.adc_codes[0, 1] == code
    assert fb.pressures_bar[0, 1] == pytest.approx(code * 10.0 / 4096)
    assert 2.0 < fb.pressures_bar[0, 0] < 6.0                 # its neighbour is untouched


def test_pressure_stuck_keeps_its_code(cfg):
    hal = _up(cfg)
    hal.inject("pressure_stuck", at_s=0.002, axis=2, chamber=0)
    codes, truth = [], []
    for _ in range(80):
        hal.write([5.0, 5.0, 9.0], False)
        hal.read()
        codes.append(int(hal.adc_codes[2, 0]))
        truth.append(hal.truth()["chamber_pa"][2, 0])
    assert len(set(codes[3:])) == 1
    assert max(truth) - min(truth) > 0.5e5                    # the real pressure moved half a bar


def test_valve_stuck_open_ignores_commands_and_safe(cfg):
    hal = _up(cfg)
    hal.inject("valve_stuck_open", axis=0)                    # now
    hal.safe()
    for _ in range(30):
        hal.write([5.0, 5.0, 5.0], False)
    hal.safe()
    hal.advance(30)
    truth = hal.truth()
    assert truth["spool"][0] == 1.0 and abs(truth["spool"][1]) < 1e-6
    assert list(truth["valve_codes"]) == [2048, 2048, 2048]   # the DAC is centred; the spool is not
    assert truth["piston_speed_mm_s"][0] > 100.0


def test_supply_lost_empties_the_line(cfg):
    hal = _up(cfg)
    hal.inject("supply_lost", at_s=0.0)
    for _ in range(1500):
        hal.write([10.0, 0.0, 10.0], False)
    assert hal.truth()["supply_pa"] < 2.0e5


def test_tick_stall_virtual_skips_the_update(cfg):
    hal = _up(cfg)
    hal.inject("tick_stall", at_s=0.005, duration_s=0.03)
    stamps = []
    for _ in range(10):
        hal.read()
        stamps.append(hal.read().t_s)
        hal.write([9.0, 5.0, 5.0], False)
    gaps = np.diff(stamps)
    assert np.sum(gaps > 0.02) == 1 and np.isclose(gaps.max(), 0.03, atol=1e-9)
    assert np.allclose(np.delete(gaps, np.argmax(gaps)), 0.001, atol=1e-12)


def test_tick_stall_realtime_stalls_the_read(cfg):
    hal = SimHal(cfg, clock="realtime", start="home")
    hal.start()
    hal.inject("tick_stall", duration_s=0.2)
    t0 = time.monotonic()
    fb = hal.read()
    assert time.monotonic() - t0 >= 0.2
    assert fb.t_s - t0 >= 0.199
    # one-shot: nothing pending, and the next read does not stall again (a repeat would take >= 0.2 s by
    # itself; a read costs ~10 us, so only a machine stall of 0.2 s could reach the bound)
    assert hal._stall_pending_s == 0.0
    t1 = time.monotonic()
    hal.read()
    assert time.monotonic() - t1 < 0.2
    hal.close()


def test_bad_fault_specs_are_user_errors(cfg):
    with pytest.raises(UserError, match="unknown sim fault 'smoke'"):
        SimHal(cfg, faults=["smoke"])
    hal = SimHal(cfg)
    with pytest.raises(UserError, match="axis must be 0, 1 or 2"):
        hal.inject("encoder_frozen", axis=3)
    with pytest.raises(UserError, match="unknown parameter"):
        hal.inject("supply_lost", axis=1)
    with pytest.raises(UserError, match="duration_s"):
        hal.inject("tick_stall", duration_s=5.0)


def test_fault_from_a_command_line_word(cfg):
    from pneu.sim.faults import parse_cli
    f = parse_cli("encoder_jump@0.5:axis=1,counts=-7000")
    assert (f.name, f.at_s, f.params) == ("encoder_jump", 0.5, {"axis": 1, "counts": -7000})
    f = parse_cli("tick_stall@1.25:duration_s=0.03")
    assert f.params["duration_s"] == 0.03 and f.at_s == 1.25
    assert parse_cli("supply_lost").at_s == 0.0
    with pytest.raises(UserError, match="not a number of seconds"):
        parse_cli("supply_lost@soon")
    with pytest.raises(UserError, match="key=value"):
        parse_cli("encoder_frozen:axis")
    hal = SimHal(cfg, start="home", faults=[parse_cli("pressure_open@0.003:axis=1,chamber=0")])
    hal.start()
    for _ in range(5):
        hal.write([5.0, 5.0, 5.0], False)
    assert hal.read().pressures_bar[1, 0] == 0.0
