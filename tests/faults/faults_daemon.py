"""A real pneud for the fault tests, with extra environment for the loop's HAL (the ground-truth
recorder faultrig.FaultRig reads its fault specs and truth file from there)."""

from __future__ import annotations

from pathlib import Path

from pneud_process import PneudProcess

HERE = Path(__file__).resolve().parent


class Pneud(PneudProcess):
    """One pneud process group whose loop can import this directory's test backends."""

    def __init__(self, tmp: Path, args: list[str], **kw):
        kw.setdefault("import_dir", HERE)
        super().__init__(tmp, args, **kw)
