"""The identification's steps headless on the simulated rig (one profile and seed, virtual time, supply
confirmed), as the tests of this directory run them."""

from __future__ import annotations

import io

from pneu import config
from pneu.hal import make_backend
from pneu.identify.rig import HeadlessRig
from pneu.identify.run import identify
from pneu.kinematics import DeltaKinematics


def identify_on_sim(profile: str, seed: int, steps: list[str], cfg=None, **kw):
    """Run ``steps`` on SimHal(profile, seed); returns (identified sections, raw step data, the plant's
    true parameters, the progress log). Extra keywords go to pneu.identify.run.identify."""
    cfg = cfg if cfg is not None else config.default()
    kin = DeltaKinematics.from_config(cfg)
    hal = make_backend("sim", cfg, profile=profile, seed=seed, clock="virtual", start="home")
    rig = HeadlessRig(cfg, kin, hal)
    log = io.StringIO()
    try:
        data, raws = identify(rig, cfg, steps, supply_confirmed=True, out=log, **kw)
    finally:
        rig.close()
    return data, raws, hal.params, log.getvalue()
