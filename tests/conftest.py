"""Session fixtures. The suite always tests the repository's rig (config/rig.yaml): on the rig PC an installed
/etc/pneu/rig.yaml or a $PNEU_CONFIG would otherwise be loaded by ``config.default()`` and inherited by every
pneud subprocess, and the tests' numbers belong to the thesis rig. The installed file has its own check,
``pneuctl config check``."""

import os
from pathlib import Path

import pytest

REPO_CONFIG = Path(__file__).resolve().parents[1] / "config" / "rig.yaml"
# set before pneu.config is used anywhere in the session, so subprocesses inherit it too
os.environ["PNEU_CONFIG"] = str(REPO_CONFIG)

from pneu import config  # noqa: E402


@pytest.fixture(scope="session")
def cfg():
    return config.load(REPO_CONFIG)


@pytest.fixture(scope="session")
def kin(cfg):
    from pneu.kinematics import DeltaKinematics
    return DeltaKinematics.from_config(cfg)
