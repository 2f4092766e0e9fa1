"""No lost data and crash-safe valves with the real pneud (issue 8 items 2 and 3).

- kill -9 of the whole daemon (API and loop processes) in the middle of layer 3 of sample:cuboid: the
  job's telemetry file, read with its documented reader (pneu.daemon.telemetry.read), still holds every
  sample of layers 1 and 2, one per tick, with contiguous sequence numbers and path indices; the journal
  has the job at layer 3; after a restart on the same state directory `jobs` lists it as interrupted.
- kill -9 of pneud running on the PCI register emulators (``--hal pneu.drivers.pcihal:EmulatedPciHal``, the
  cards' registers in a file shared between processes) while it drives the valves: the codes stay
  where the dead daemon left them until `pneu-safe --emulator FILE --config ...` centres them.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from pneu.daemon import telemetry
from pneu.planning import samples

SIM = ["--hal", "sim", "--clock", "virtual", "--seed", "4", "--start", "home"]


def test_kill9_mid_layer_3_keeps_every_sample_of_layers_1_and_2(pneud, tmp_path):
    from pneu import config
    d = pneud(SIM)
    d.home()
    job = samples.load("cuboid", config.default())
    res = d.call("submit", {"name": "cuboid"}, frames=[json.dumps(job.to_dict()).encode()], timeout_s=60)
    assert res["layers"] == 3
    d.wait(lambda s: s["job"] and s["job"]["layer"] == 3 and s["job"]["segment"] >= 2, 120, "mid layer 3",
           poll_s=0.005)
    tel_path = d.job(res["job_id"])["telemetry"]
    d.kill9()  # API, loop and preparation processes at once: no exit path runs anywhere
    tel = telemetry.read(tel_path)
    layer, seq, index = tel["layer"], tel["seq"], tel["index"]
    assert index[0] == 1.0  # the file starts at the job's first tick (the index advances once in it)
    third = int(np.argmax(layer == 2))
    assert layer[third] == 2, "layer 3 was never reached in the file"
    head = slice(0, third)
    assert set(np.unique(layer[head]).astype(int)) <= {-1, 0, 1} and {0, 1} <= set(layer[head].astype(int))
    assert np.all(np.diff(seq[head]) == 1)           # no tick of layers 1-2 is missing ...
    assert np.allclose(np.diff(index[head]), 1.0)    # ... nor any path sample (rate 1, one per tick)
    assert tel.drops == 0
    journal = json.loads((d.state_dir / "journal.json").read_text())
    rec = {r["id"]: r for r in journal["jobs"]}[res["job_id"]]
    assert rec["state"] == "running" and rec["layer"] == 3
    (tmp_path / "cmd.sock").unlink(missing_ok=True)
    d2 = pneud(SIM, state_dir=d.state_dir)
    rec2 = d2.job(res["job_id"])
    assert rec2["state"] == "interrupted" and rec2["layer"] == 3
    assert f"pneuctl jobs --resume {res['job_id']}" in rec2["message"]


def _outputs(path):
    from pneu.drivers.emulators import EmulatedCards
    cards = EmulatedCards(str(path), create=False, log=False)
    try:
        return [cards.ao.output_code(c) for c in range(3)], [cards.ao.range_code(c) for c in range(3)], cards.ai.do_out
    finally:
        cards.close()


def _safe_command():
    exe = shutil.which("pneu-safe", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "pneu.drivers.safe_helper"]


def test_kill9_real_pneud_on_emulated_cards_then_pneu_safe(pneud, tmp_path):
    from pneu import config
    state = tmp_path / "cards.bin"
    cfg_path = config.default_path()
    d = pneud(["--hal", "pneu.drivers.pcihal:EmulatedPciHal", "--hal-opt", f"state_file={state}", "--clock", "realtime",
               "--config", str(cfg_path)])
    assert d.call("status")["state"] == "SAFE"
    codes, ranges, do = _outputs(state)
    assert codes == [2048, 2048, 2048] and ranges == [1, 1, 1]  # open() centred the valves first
    d.call("home")  # homing drives the valves (the emulator's encoders stand still, so it will fail later)
    t_end = time.monotonic() + 20
    while True:
        codes, _, _ = _outputs(state)
        if max(abs(c - 2048) for c in codes) > 100:
            break
        assert time.monotonic() < t_end, "pneud never drove the valves"
        time.sleep(0.002)
    d.kill9()
    left, _, _ = _outputs(state)
    assert max(abs(c - 2048) for c in left) > 100  # the dead daemon left a valve open
    for _ in range(2):  # idempotent, as systemd's ExecStopPost may run it after a clean stop too
        r = subprocess.run(_safe_command() + ["--emulator", str(state), "--config", str(cfg_path)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        codes, ranges, do = _outputs(state)
        assert codes == [2048, 2048, 2048] and ranges == [1, 1, 1] and do & 1 == 0


def test_loop_killed_pneud_runs_pneu_safe_itself(pneud, tmp_path):
    """SIGKILL of the loop process alone (its exit path never runs): the API process notices, runs
    `pneu-safe --config <its config> --emulator FILE` and exits 1; the valves end centred."""
    import os
    import signal
    from pneu import config
    state = tmp_path / "cards.bin"
    cfg_path = config.default_path()
    d = pneud(["--hal", "pneu.drivers.pcihal:EmulatedPciHal", "--hal-opt", f"state_file={state}", "--clock", "realtime",
               "--config", str(cfg_path)])
    loop_pid = d.call("status")["rt"]["loop_pid"]
    d.call("home")
    t_end = time.monotonic() + 20
    while max(abs(c - 2048) for c in _outputs(state)[0]) <= 100:
        assert time.monotonic() < t_end, "pneud never drove the valves"
        time.sleep(0.002)
    os.kill(loop_pid, signal.SIGKILL)
    assert d.proc.wait(30) == 1
    codes, ranges, do = _outputs(state)
    assert codes == [2048, 2048, 2048] and ranges == [1, 1, 1] and do & 1 == 0
    log = d.log_text()
    assert "FATAL: the loop process died" in log
    assert f"pneu-safe --config {cfg_path} --emulator {state}" in log
