import pytest

from pneu.sim.backend import SimHal

# Physics tests switch off everything that dissipates or injects energy through these overrides.
LOSSLESS = dict(leak_fraction=0.0, seal_leak_m3_per_s_pa=0.0, friction_on=0.0, wall_heat_w_m2k=0.0,
                dead_band=0.05, null_offset=0.0)


@pytest.fixture
def make_sim(cfg):
    made = []

    def make(**kw):
        hal = SimHal(cfg, **kw)
        made.append(hal)
        return hal

    yield make
    for hal in made:
        hal.close()
