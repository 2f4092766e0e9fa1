import pytest

from pneu import config


@pytest.fixture(scope="session")
def cfg():
    return config.load()


@pytest.fixture(scope="session")
def kin(cfg):
    from pneu.kinematics import DeltaKinematics
    return DeltaKinematics.from_config(cfg)
