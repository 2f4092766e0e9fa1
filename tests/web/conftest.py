"""Fixtures of the pneu-web tests: a real pneud on the simulated rig (tests/pneud_process.py) and a pneu-web
process beside it, both always stopped."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pneud_process import REPO, PneudProcess  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class WebProcess:
    """`pneu-web` as a user starts it, on a free loopback port."""

    def __init__(self, tmp: Path, args: list[str]):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = tmp / f"pneu-web-{self.port}.log"
        self.log = open(self.log_path, "w")
        env = dict(os.environ)
        env.pop("PNEU_ENDPOINT", None)
        self.proc = subprocess.Popen([sys.executable, "-m", "pneu.web.main", "--port", str(self.port)] + args,
                                     stdout=self.log, stderr=subprocess.STDOUT, cwd=REPO, env=env,
                                     start_new_session=True)
        t_end = time.monotonic() + 60
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"pneu-web exited {self.proc.returncode}: {self.log_path.read_text()}")
            try:
                with urllib.request.urlopen(self.url + "/api/session", timeout=1) as r:
                    json.load(r)
                return
            except OSError:
                if time.monotonic() > t_end:
                    self.stop()  # the caller never gets this object to stop(): do not leave it running
                    raise
                time.sleep(0.1)

    def cpu_s(self) -> float:
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self.log.close()


def rig_config_fifo_unpinned(tmp: Path) -> Path:
    """The rig's configuration with its loop at SCHED_FIFO as on the rig, but neither pinned to a CPU nor
    spinning before deadlines: this machine's 2 cores are shared with other work (the browser too). A
    best-effort loop here was descheduled for 250 ms under that load and tripped the watchdog (limit
    100 ms), which is the watchdog doing its job, not something to test the page with."""
    from pneu import config
    text = config.default_path().read_text()
    for key, value in (("rt_cpu", "-1"), ("spin_s", "0.0")):
        text, n = re.subn(rf"^(\s+{key}:\s*)\S+", rf"\g<1>{value}", text, count=1, flags=re.M)
        assert n == 1, key
    path = tmp / "rig-fifo-unpinned.yaml"
    path.write_text(text)
    return path


@pytest.fixture
def sim_pneud(tmp_path):
    """pneud on the simulated rig in real time (the page is watched by a person's clock)."""
    cfg = rig_config_fifo_unpinned(tmp_path)
    d = PneudProcess(tmp_path, ["--hal", "sim", "--config", str(cfg), "--start", "home", "--seed", "2"])
    yield d
    d.stop()


@pytest.fixture
def web(tmp_path):
    started = []

    def start(args):
        w = WebProcess(tmp_path, list(args))
        started.append(w)
        return w

    yield start
    for w in started:
        w.stop()
