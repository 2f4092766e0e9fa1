"""Fixtures that run a real pneud (two processes) on the toy rig or the simulated rig, always cleaned up."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


class DaemonProc:
    def __init__(self, tmp: Path, args: list[str], state_dir: Path | None = None):
        self.dir = tmp
        self.state_dir = state_dir or tmp / "state"
        self.endpoint = f"ipc://{tmp}/cmd.sock"
        env = dict(os.environ, PYTHONPATH=f"{HERE}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
        env.pop("PNEU_ENDPOINT", None)
        self.log_path = tmp / f"pneud-{time.monotonic_ns()}.log"
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pneu.daemon.main", "--runtime-dir", str(tmp), "--state-dir", str(self.state_dir)]
            + args, stdout=self.log, stderr=subprocess.STDOUT, env=env, cwd=REPO, start_new_session=True)
        from pneu.daemon.client import Client, DaemonError
        self.client = Client(self.endpoint, 10.0)
        t_end = time.monotonic() + 60
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"pneud exited {self.proc.returncode}: {self.log_text()}")
            try:
                self.client.call("ping", timeout_s=0.5)
                break
            except DaemonError:
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.05)

    def call(self, cmd, args=None, **kw):
        return self.client.call(cmd, args, **kw)

    def wait(self, pred, timeout_s=60.0, what="condition"):
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            st = self.call("status")
            if pred(st):
                return st
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}; last status state {st['state']} fault {st['fault']}")

    def home(self):
        self.call("home")
        return self.wait(lambda s: s["homed"] and s["state"] == "READY", 120, "homing")

    def job(self, job_id):
        return {r["id"]: r for r in self.call("jobs")["jobs"]}[job_id]

    def log_text(self) -> str:
        self.log.flush()
        return self.log_path.read_text()

    def stop(self):
        if self.proc.poll() is None:
            try:
                self.client.call("shutdown", timeout_s=2.0)
                self.proc.wait(10)
            except Exception:
                pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)  # its own session: the loop child goes too
            self.proc.wait(5)
        self.client.close()
        self.log.close()


@pytest.fixture
def pneud(tmp_path):
    """Factory: pneud(args) -> DaemonProc; every daemon started is stopped at teardown."""
    started = []

    def start(args=("--hal", "toyrig:ToyRig", "--clock", "virtual", "--controller", "fallback"), state_dir=None):
        d = DaemonProc(tmp_path, list(args), state_dir)
        started.append(d)
        return d

    yield start
    for d in started:
        d.stop()
        assert d.proc.poll() is not None
