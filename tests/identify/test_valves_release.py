"""The valves step on a rig whose seal lets go under a wide pulse (mismatched seed 8, valve C at -0.45):
the pulse is cut by the release on travel, the program plays to its end, and the cut pulse is not fitted."""

from __future__ import annotations

import io

import numpy as np
import pytest

from pneu.hal import make_backend
from pneu.identify import steps
from pneu.identify.rig import ExperimentFault, HeadlessRig
from pneu.identify.run import identify
from pneu.identify.truth import rows
from pneu.kinematics import DeltaKinematics


@pytest.fixture(scope="module")
def cfg():
    from pneu import config
    return config.default()


def _rig(cfg):
    kin = DeltaKinematics.from_config(cfg)
    hal = make_backend("sim", cfg, profile="mismatched", seed=8, clock="virtual", start="home")
    return HeadlessRig(cfg, kin, hal), hal


def test_a_pulse_whose_seal_lets_go_is_cut_and_left_out_of_the_fit(cfg):
    """With the release, the valves step runs to its end: valve C's -0.45 pulse (and only wide pulses) is
    cut, the cut pulses' flows are NaN and not among the fitted ones, and the six conductances and three
    nulls are within issue 16's tolerances of the plant's."""
    rig, hal = _rig(cfg)
    try:
        data, raws = identify(rig, cfg, ["sensors", "valves"], supply_confirmed=True, out=io.StringIO())
    finally:
        rig.close()
    v, raw = data["valves"], raws["valves"]
    cut = raw["cut"]
    assert v["pulses_cut"] == cut.sum(axis=0).tolist()
    assert cut[:, 2].sum() >= 1 and 1 <= cut.sum() <= 6        # a few of the 153 pulses, C's among them
    assert set(raw["kind"][cut].tolist()) == {"wide"}
    pulses = steps._valve_pulses()   # slot j plays pulse (j + 7 i) % n on valve i
    assert -0.45 in [pulses[(j + 14) % len(pulses)][0] for j in np.flatnonzero(cut[:, 2])]
    assert np.isnan(raw["g"][cut]).all() and np.isnan(raw["s"][cut]).all()
    # every pulse not cut has its flow measured (the fit takes them all but those within 2 h of the hold's last command)
    measured = np.isfinite(raw["g"])
    assert not (measured & cut).any()
    assert (measured.sum(axis=0) == len(pulses) - cut.sum(axis=0)).all()
    res = {(r["name"], r["axis"]): r for r in rows(data, hal.params)}
    for ax in ("A+", "A-", "B+", "B-", "C+", "C-"):
        assert res[("sonic_conductance", ax)]["ok"], res[("sonic_conductance", ax)]
    for ax in "ABC":
        assert res[("null_offset", ax)]["ok"]


def test_without_the_release_the_same_pulse_leaves_its_window(cfg, monkeypatch):
    """The cause: the same step with no release trips the program's 3 mm window on axis C (valves centred,
    the identification stops)."""
    monkeypatch.setattr(steps, "release_rule", lambda cfg, known: None)
    rig, _ = _rig(cfg)
    try:
        with pytest.raises(ExperimentFault, match="valve pulses: identification program bound on axis C"):
            identify(rig, cfg, ["sensors", "valves"], supply_confirmed=True, out=io.StringIO())
    finally:
        rig.close()
