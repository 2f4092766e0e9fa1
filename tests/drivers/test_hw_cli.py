"""`pneuctl hw probe` / `pneuctl hw check`: fake sysfs, this machine, and the check on emulated cards."""

import io
import subprocess
import sys
import time

import numpy as np
import pytest

from drivers_fakesysfs import rig_sysfs
from pneu.cli import cmd_hw
from pneu.cli.main import main
from pneu.drivers.pcihal import EmulatedPciHal


def test_probe_lists_cards_bars_and_permissions(tmp_path, capsys):
    rig_sysfs(tmp_path, ul_subsystem=0xD100)
    assert main(["hw", "probe", "--sysfs", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"PCI sysfs: {tmp_path}/bus/pci/devices (4 devices)"
    assert out[1] == "kernel lockdown: not reported"
    text = "\n".join(out)
    assert "PCI-1720U   0000:05:01.0  13fe:1720 subsystem 13fe:0000  driver: none" in text
    assert f"    BAR2 I/O 0xe000 size 0x20  {tmp_path}/bus/pci/devices/0000:05:01.0/resource2: read-write" in text
    assert ("PCI-1710UL  not found; PCI-1710U at 0000:05:02.0 (13fe:1710 subsystem 1000:d100) is a different "
            "board and is not used") in text
    assert "    BAR1 memory 0xfebff000 size 0x1000" in text
    assert "    enable: 0 (PciHal enables memory decoding on open)" in text
    assert "no rig cards found" not in text


def test_probe_explains_lockdown_and_missing_sysfs(tmp_path, capsys):
    (tmp_path / "bus/pci/devices").mkdir(parents=True)
    (tmp_path / "kernel/security").mkdir(parents=True)
    (tmp_path / "kernel/security/lockdown").write_text("none integrity [confidentiality]\n")
    assert main(["hw", "probe", "--sysfs", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "kernel lockdown: confidentiality  -> sysfs BAR access will be refused" in out
    assert "PCI-6601    not found (no 1093:2c60 device)" in out and "no rig cards found" in out
    assert main(["hw", "probe", "--sysfs", str(tmp_path / "none")]) == 0
    assert capsys.readouterr().out.startswith(f"no PCI sysfs at {tmp_path}/none/bus/pci/devices")


def test_probe_on_this_machine_exits_cleanly():
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "hw", "probe"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stderr == ""
    assert "not found" in r.stdout or "no PCI sysfs" in r.stdout


def test_check_without_cards_is_one_line_and_nonzero():
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "hw", "check", "--sysfs", "/nonexistent"],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [
        "hw check: hardware fault: PCI-1720U: /nonexistent/bus/pci/devices does not exist (no PCI sysfs on this machine)"]


def test_check_non_interactive_never_pulses(tmp_path):
    state = tmp_path / "cards.bin"
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "hw", "check", "--emulator", str(state), "--samples", "3"],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    # no operator: every step that needs a wire or a hand is reported as not run, in the default report
    assert "loopback_wired" not in r.stdout and "sync_holds: NOT RUN: the loopback wire was not confirmed" in r.stdout
    assert f"bring-up report: bring-up-report.json" in r.stdout and (tmp_path / "bring-up-report.json").exists()
    assert "pulse test skipped" in r.stdout and "pulse valve" not in r.stdout
    assert "pressure C P2 lower (AI5): mean +0.000 bar" in r.stdout


class ToyResponse:
    """Stands in for the air: a valve off centre moves its piston and shifts its chamber pressures, at a
    rate per millisecond of wall time the command held (the check times its pulse by the wall clock, as the
    real air does; a response per write would shrink on a busy machine that writes less often).

    ``wiring`` maps valve channel -> (counter, pressure channels) that respond, so a test can swap wires."""

    COUNTS_PER_MS_V, BAR_PER_MS_V = 200.0, 0.02

    def __init__(self, hal, wiring):
        self.hal, self.wiring = hal, wiring
        self.p_v = np.full(16, 2.0)   # 2 bar in every chamber
        self.held_dv = {ch: 0.0 for ch in wiring}
        self.t_last = time.monotonic()

    def __call__(self, ao):
        now = time.monotonic()
        ms = min(50.0, (now - self.t_last) * 1e3)
        self.t_last = now
        for valve_channel, (counter, chambers) in self.wiring.items():
            dv = self.held_dv[valve_channel]   # the command that held since the last write
            if abs(dv) > 0.01:
                self.hal.cards.counter.move(counter, int(round(self.COUNTS_PER_MS_V * dv * ms)))
                self.p_v[chambers[0]] += self.BAR_PER_MS_V * dv * ms
                self.p_v[chambers[1]] -= self.BAR_PER_MS_V * dv * ms
            self.held_dv[valve_channel] = ao.output_volts(valve_channel) - 5.0


def emulated_check(cfg, wiring, confirm=True, air_v=0.0):
    hal = EmulatedPciHal(cfg, log=False)
    toy = ToyResponse(hal, wiring)
    hal.cards.ai.analog_in = lambda ch: toy.p_v[ch]
    out = io.StringIO()
    toy.p_v[:] = air_v
    orig_pulse = cmd_hw.pulse_valves

    def pulse(h, c, v, s, o):        # the operator opens the air after the air-off readings
        toy.p_v[:] = 2.0
        hal.cards.ao.on_update = toy
        return orig_pulse(h, c, v, s, o)

    cmd_hw.pulse_valves, saved = pulse, cmd_hw.pulse_valves
    try:
        rc = cmd_hw.run_check(hal, cfg, lambda: confirm, pulse_v=5.5, pulse_s=0.01, samples=3, out=out)
    finally:
        cmd_hw.pulse_valves = saved
    return rc, out.getvalue(), hal


STRAIGHT = {0: (0, (0, 1)), 1: (1, (2, 3)), 2: (2, (4, 5))}


def test_check_pulses_each_valve_after_confirmation(cfg):
    rc, out, hal = emulated_check(cfg, STRAIGHT)
    assert rc == 0, out
    pulses = [line for line in out.splitlines() if line.startswith("pulse valve")]
    assert [p.split()[2] for p in pulses] == ["A", "B", "C"] and all(p.endswith("ok") for p in pulses)
    # every pulse ended at centre and the backend closed with valves centred, extruder off
    assert [hal.cards.ao.output_volts(c) for c in range(3)] == [5.0] * 3 and hal.cards.ai.do_out == 0


def test_check_reports_swapped_encoder_wiring(cfg):
    swapped = {0: (1, (0, 1)), 1: (0, (2, 3)), 2: (2, (4, 5))}
    rc, out, _ = emulated_check(cfg, swapped)
    assert rc == 1
    pulses = [line for line in out.splitlines() if line.startswith("pulse valve")]
    assert pulses[0].startswith("pulse valve A (AO0) 5.5 V for 10 ms: encoder moved 0 counts")
    assert pulses[0].endswith("encoder B moved more: valve or encoder channels swapped?")
    assert pulses[1].endswith("encoder A moved more: valve or encoder channels swapped?")
    assert pulses[2].endswith("  ok")


def test_check_flags_pressure_with_the_air_off(cfg):
    rc, out, _ = emulated_check(cfg, STRAIGHT, confirm=False, air_v=3.0)
    assert rc == 1 and "above 0.5 bar with the air off" in out and "pulse test skipped" in out


def test_check_refuses_a_pulse_outside_the_valve_range(cfg):
    from pneu.errors import UserError
    with pytest.raises(UserError, match="--pulse-v must be within 0..10 V"):
        cmd_hw.run_check(EmulatedPciHal(cfg), cfg, lambda: True, pulse_v=11.0)
