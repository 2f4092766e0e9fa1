"""pneu-safe (issue 8 item 2): kill -9 a "daemon" mid-print, run the helper, the valves are centred."""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

from drivers_fakesysfs import rig_sysfs
from pneu.drivers.emulators import EmulatedCards
from pneu.drivers.safe_helper import make_safe

HERE = Path(__file__).resolve().parent


def safe_command():
    exe = shutil.which("pneu-safe", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "pneu.drivers.safe_helper"]


def outputs(path):
    cards = EmulatedCards(str(path), create=False, log=False)
    try:
        ao = cards.ao
        return ([ao.output_code(c) for c in range(3)], [ao.range_code(c) for c in range(3)], cards.ai.do_out)
    finally:
        cards.close()


def test_kill_9_mid_print_then_pneu_safe_centres_the_valves(tmp_path):
    state = tmp_path / "cards.bin"
    daemon = subprocess.Popen([sys.executable, str(HERE / "drivers_fake_daemon.py"), str(state)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = daemon.stdout.readline()
        assert line.strip() == "PRINTING", daemon.stderr.read()
        codes, ranges, do = outputs(state)
        assert all(abs(c - 2048) > 500 for c in codes[:2]) and codes[2] == 2662   # 6.5 V: mid-print, off centre
        assert do & 1 == 1                                                          # extruder on
        daemon.send_signal(signal.SIGKILL)
        assert daemon.wait(timeout=10) == -signal.SIGKILL
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.wait()
    codes, _, do = outputs(state)
    assert codes[2] == 2662 and do & 1      # the dead process left the valves open and the extruder on
    for _ in range(2):                      # idempotent
        r = subprocess.run(safe_command() + ["--emulator", str(state)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == "pneu-safe: valves [0, 1, 2] at 5 V (0-10 V range), extruder off"
        codes, ranges, do = outputs(state)
        assert codes == [2048, 2048, 2048] and ranges == [1, 1, 1] and do == 0


def test_helper_on_fake_sysfs_writes_exactly_the_safe_registers(tmp_path, cfg):
    rig_sysfs(tmp_path)
    ao_file = tmp_path / "bus/pci/devices/0000:05:01.0/resource2"
    ai_file = tmp_path / "bus/pci/devices/0000:05:02.0/resource2"
    ao_file.write_bytes(bytes([0xAA, 0x0F, 0x11, 0x01, 0x22, 0x02, 0x33, 0x03, 0xC0] + [0] * 23))
    ai_file.write_bytes(bytes(0x10) + b"\xff\xff" + bytes(14))
    assert make_safe(cfg, sysfs_root=tmp_path) == []
    ao = ao_file.read_bytes()
    assert ao[0:6] == b"\x00\x08" * 3             # 2048 little-endian on AO0-2
    assert ao[6:8] == b"\x33\x03"                 # the spare channel untouched
    assert ao[8] == 0xD5                          # read-modify-write: AO0-2 0-10 V, AO3 range kept
    assert ai_file.read_bytes()[0x10:0x12] == b"\x00\x00"   # all DO off


def test_helper_centres_valves_even_without_the_ai_card(tmp_path, cfg):
    rig_sysfs(tmp_path)
    shutil.rmtree(tmp_path / "bus/pci/devices/0000:05:02.0")
    problems = make_safe(cfg, sysfs_root=tmp_path)
    assert problems == ["extruder not switched off: PCI-1710UL: no device 13fe:1710 among 3 PCI devices"]
    assert (tmp_path / "bus/pci/devices/0000:05:01.0/resource2").read_bytes()[0:6] == b"\x00\x08" * 3


def test_helper_failures_are_one_line(tmp_path):
    r = subprocess.run(safe_command() + ["--emulator", str(tmp_path / "missing.bin")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("pneu-safe: error: ") and "missing.bin: no such register file" in r.stderr
    r = subprocess.run(safe_command() + ["--sysfs", str(tmp_path / "nosys")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stderr.count("\n") == 1
    assert "valves not centred: PCI-1720U:" in r.stderr and "extruder not switched off: PCI-1710UL:" in r.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("rig: {name: x}\n")
    r = subprocess.run(safe_command() + ["--config", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "geometry: missing section" in r.stderr
    assert not os.path.exists(tmp_path / "missing.bin")   # the helper never creates emulator state
