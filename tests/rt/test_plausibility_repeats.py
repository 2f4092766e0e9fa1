"""The stuck pressure sensor's repeated-code runs (docs/security-derivations.md, "Stuck pressure sensor"):
how long a run of one ADC code a live sensor on a steady chamber shows by chance, against a simulation of
such a sensor, and the runs the checker trips on."""

import math

import numpy as np
import pytest

from pneu.rt import plausibility as PL

LSB = 10.0 / 4096  # the PCI-1710UL's 12-bit code on the SDE1's 0-10 bar


def _run_chance(sigma_codes: float, repeats: int, off: float) -> float:
    """sum_j P_j^(R+1): R + 1 readings of (true + noise) in one code, the true value ``off`` into its code."""
    edges = (np.arange(-40, 42) - off) / sigma_codes
    pj = np.diff(0.5 * np.array([math.erfc(-e / math.sqrt(2.0)) for e in edges]))
    return float((pj ** (repeats + 1)).sum())


@pytest.mark.parametrize("sigma_codes", [1.0, 2.0])
def test_the_run_chance_matches_a_sampled_steady_sensor(sigma_codes):
    """The formula the rule rests on, against 4 M readings of a steady chamber through a 12-bit ADC."""
    rng = np.random.default_rng(7)
    off = 0.5  # the true pressure in the middle of a code: the worst case
    codes = np.floor(off + sigma_codes * rng.standard_normal(4_000_000)).astype(np.int64)
    same = codes[1:] == codes[:-1]
    for repeats in (1, 2, 3):
        # R repeats ending at a tick: the last R comparisons all equal
        window = np.convolve(same.astype(np.int64), np.ones(repeats, dtype=np.int64), "valid") == repeats
        measured = window.mean()
        assert measured == pytest.approx(_run_chance(sigma_codes, repeats, off), rel=0.05), repeats


def test_the_tripping_run_keeps_the_noise_tests_tail():
    k = 7.0
    budget = 0.5 * math.erfc(k / math.sqrt(2.0))
    for sigma_bar, expect in ((0.005, 16), (0.0075, 13), (0.0156, 10), (0.0225, 9)):
        r = PL.chance_repeat_ticks(sigma_bar, LSB, k)
        assert r == expect
        worst = max(_run_chance(sigma_bar / LSB, r, off) for off in np.linspace(0, 0.5, 11))
        shorter = max(_run_chance(sigma_bar / LSB, r - 1, off) for off in np.linspace(0, 0.5, 11))
        assert worst <= budget < shorter  # the shortest run that keeps Q(k)


def test_the_checker_trips_a_repeated_code_only_past_the_chance_run(cfg):
    """The long and the sibling rules both wait for the chance run of the quietest sensor the rig may have
    (config 0.005 bar: 16 repeats); the configured 10 and 4 were shorter than what noise alone gives."""
    pl = PL.Plausibility(cfg)
    assert pl.chance_repeat_ticks == 16
    assert pl.par[PL._P_STUCK_TICKS] == 16 and pl.par[PL._P_STUCK_SIBLING_TICKS] == 16
    assert pl.par[PL._P_STUCK_SHORT_TICKS] == cfg.safety.pressure_stuck_short_ticks == 3  # the envelope's rule
    quiet = cfg.with_overrides({"safety": {"pressure_noise_min_bar": 0.0025}})
    assert PL.Plausibility(quiet).par[PL._P_STUCK_TICKS] == 27
