"""The truth comparison of bench/bench_identify.py (pneu.identify.truth): issue 16's tolerances, with the
dead band's floor of one DAC code."""

from __future__ import annotations

import types

import pytest

from pneu.identify.truth import COMMAND_STEP, rows


def _valve_rows(true_band, measured_band):
    params = types.SimpleNamespace(profile="mismatched", values={
        "null_offset": [0.0] * 3, "dead_band": list(true_band), "sonic_conductance_m3_per_s_pa": [3.9e-9] * 3})
    ident = {"valves": {"null_offset": [0.0] * 3, "dead_band": list(measured_band),
                        "sonic_conductance_pos_m3_per_s_pa": [3.9e-9] * 3,
                        "sonic_conductance_neg_m3_per_s_pa": [3.9e-9] * 3}}
    return [r for r in rows(ident, params) if r["name"] == "dead_band"]


def test_one_dac_code_is_the_command_step():
    # 12 bit on 0-10 V, 5 V either side of the centre: 2.44 mV of 5 V
    assert COMMAND_STEP == pytest.approx(10.0 / 4096 / 5.0)
    assert COMMAND_STEP == pytest.approx(0.000488, abs=1e-6)


def test_dead_band_within_20_percent_or_one_code():
    # A: 0.00017 true read 0 (-100 %, 0.35 of a code): within; B: 0.0017 read 0.00075 (1.9 codes): not;
    # C: 0.0134 read 0.0088 (-34 %, 9 codes): not
    ra, rb, rc = _valve_rows([0.00017, 0.0017, 0.0134], [0.0, 0.00075, 0.0088])
    assert ra["ok"] and ra["error"] == pytest.approx(-1.0) and ra["score"] == pytest.approx(0.00017 / COMMAND_STEP)
    assert not rb["ok"] and rb["score"] == pytest.approx(0.00095 / COMMAND_STEP)
    assert not rc["ok"] and rc["score"] == pytest.approx((0.0134 - 0.0088) / 0.0134 / 0.20)
    # a large band: the 20 % decides (0.02 read 0.0165: -17.5 %, 7 codes off, within)
    (r,) = _valve_rows([0.02, 0.02, 0.02], [0.0165, 0.0165, 0.0165])[:1]
    assert r["ok"] and r["score"] == pytest.approx(0.175 / 0.20)
    # the floor is the dead band's only: the null offset keeps its absolute 0.01
    params_rows = rows({"valves": {"null_offset": [0.011, 0.0, 0.0], "dead_band": [0.02] * 3,
                                   "sonic_conductance_pos_m3_per_s_pa": [3.9e-9] * 3,
                                   "sonic_conductance_neg_m3_per_s_pa": [3.9e-9] * 3}},
                       types.SimpleNamespace(profile="mismatched", values={
                           "null_offset": [0.0] * 3, "dead_band": [0.02] * 3,
                           "sonic_conductance_m3_per_s_pa": [3.9e-9] * 3}))
    null_a = next(r for r in params_rows if r["name"] == "null_offset" and r["axis"] == "A")
    assert not null_a["ok"] and "abs_floor" not in null_a
