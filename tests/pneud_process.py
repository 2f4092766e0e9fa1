"""A real pneud (its process group) for the process-level tests, always stoppable: start, wait for ping,
call, wait for a status condition, home, read a job record, kill -9, stop.

``import_dir`` goes on the daemon's PYTHONPATH so a test backend (tests/toyrig.py,
tests/faults/faultrig.py) can be named as ``--hal module:Class``; ``env`` adds variables for it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


class PneudProcess:
    """One pneud process group. ``env`` adds variables (fault specs, truth file) for the loop's HAL."""

    def __init__(self, tmp: Path, args: list[str], env: dict | None = None, state_dir: Path | None = None,
                 endpoint: str | None = None, wait_ready: bool = True, import_dir: Path | None = None):
        self.dir = tmp
        self.state_dir = state_dir or tmp / "state"
        self.endpoint = endpoint or f"ipc://{tmp}/cmd.sock"
        full_env = dict(os.environ)
        if import_dir is not None:
            full_env["PYTHONPATH"] = f"{import_dir}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"
        full_env.pop("PNEU_ENDPOINT", None)
        full_env.update(env or {})
        self.log_path = tmp / f"pneud-{time.monotonic_ns()}.log"
        self.log = open(self.log_path, "w")
        cmd = [sys.executable, "-m", "pneu.daemon.main", "--runtime-dir", str(tmp), "--state-dir",
               str(self.state_dir)] + (["--endpoint", endpoint] if endpoint else []) + list(args)
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=full_env, cwd=REPO,
                                     start_new_session=True)
        from pneu.daemon.client import Client
        self.client = Client(self.endpoint, 10.0)
        if wait_ready:
            try:
                self.wait_ping()
            except BaseException:
                # the caller never gets this object to stop(): a daemon left running would compile and
                # print on for the rest of the session, on the CPU every later test needs
                self.stop()
                raise

    def wait_ping(self, timeout_s: float = 60.0) -> None:
        from pneu.daemon.client import DaemonError
        t_end = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"pneud exited {self.proc.returncode}: {self.log_text()[-3000:]}")
            try:
                self.client.call("ping", timeout_s=0.5)
                return
            except DaemonError:
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.05)

    def call(self, cmd, args=None, **kw):
        return self.client.call(cmd, args, **kw)

    def wait(self, pred, timeout_s=60.0, what="condition", poll_s=0.02):
        t_end = time.monotonic() + timeout_s
        st = None
        while time.monotonic() < t_end:
            st = self.call("status")
            if pred(st):
                return st
            time.sleep(poll_s)
        raise AssertionError(f"timed out waiting for {what}; last state {st and st['state']} "
                             f"fault {st and st['fault']}\n{self.log_text()[-2000:]}")

    def home(self):
        self.call("home")
        return self.wait(lambda s: s["homed"] and s["state"] == "READY" and not s["moving"], 120, "homing")

    def job(self, job_id):
        return {r["id"]: r for r in self.call("jobs")["jobs"]}[job_id]

    def log_text(self) -> str:
        self.log.flush()
        return self.log_path.read_text()

    def kill9(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(5)

    def stop(self):
        if self.proc.poll() is None:
            try:
                self.client.call("shutdown", timeout_s=2.0)
                self.proc.wait(10)
            except Exception:
                pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        self.client.close()
        self.log.close()


