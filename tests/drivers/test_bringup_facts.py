"""`pneuctl hw check` fact steps (issue 19) against the emulators: as assumed, and an emulator variant that
behaves the other way for each unconfirmed fact, so the check is shown to tell them apart."""

import io
import json
import subprocess
import sys

import pytest

from drivers_fakesysfs import rig_sysfs
from pneu.cli import cmd_hw
from pneu.drivers import bringup as bu
from pneu.drivers.pcihal import EmulatedPciHal

MOVE_MM = 10.0
ALL_FACTS = ["subsystem_id", "sync_holds", "range_at_once", "strobe_immediate", "mux_advance",
             "encoder_A", "encoder_B", "encoder_C"]


def run(cfg, tmp_path, tweak=None, hand=1, answers=None):
    """The check with a scripted operator: the loopback wired (AO3 -> AI15), each axis moved by hand
    MOVE_MM down and back (``hand`` = -1: the axis moves the other way for the same prompt)."""
    hal = EmulatedPciHal(cfg, log=False)
    cards = hal.cards
    cards.wire_loopback(3, 15)
    if tweak:
        tweak(cards)
    edges = round(MOVE_MM / hal.cal.mm_per_count) * hal.cal.count_sign * hand
    script = {"loopback_wired": True}
    for axis, name in enumerate("ABC"):
        c = cfg.daq.encoder_counters[axis]
        script[f"encoder_{name}_down"] = lambda c=c: cards.counter.move(c, edges)
        script[f"encoder_{name}_up"] = lambda c=c: cards.counter.move(c, -edges)
    script.update(answers or {})
    operator = cmd_hw.ScriptedOperator(script)
    out = io.StringIO()
    report = tmp_path / "report.json"
    rc = cmd_hw.run_check(hal, cfg, lambda: False, samples=2, out=out, operator=operator, report_path=str(report),
                          move_mm=MOVE_MM, emulated=True)
    facts = {f["key"]: f for f in json.loads(report.read_text())["facts"]}
    return rc, out.getvalue(), facts, cards, operator


def verdicts(facts):
    return {k: f["verdict"] for k, f in facts.items()}


def test_cards_as_assumed_confirm_every_fact_and_the_report_says_so(cfg, tmp_path):
    rc, out, facts, cards, operator = run(cfg, tmp_path)
    assert rc == 0, out
    assert list(facts) == ALL_FACTS
    assert verdicts(facts) == {"subsystem_id": "not run", **{k: "as assumed" for k in ALL_FACTS[1:]}}
    assert facts["sync_holds"]["measured"]["before_strobe_v"] == pytest.approx(2.0, abs=0.01)
    assert facts["sync_holds"]["measured"]["after_strobe_v"] == pytest.approx(8.0, abs=0.01)
    assert facts["mux_advance"]["measured"]["tags"] == [14, 15, 14, 15]
    assert facts["mux_advance"]["measured"]["volts"][1::2] == pytest.approx([2.5, 7.5], abs=0.01)
    assert facts["encoder_A"]["measured"] == {"distance_mm": 10.0, "expected_counts": 10000, "down_counts": 10000,
                                             "up_counts": -10000, "counts_increase_downward": True}
    # motion steps say so and wait for the confirmation; the loopback step says nothing moves
    prompts = dict(operator.asked)
    assert prompts["encoder_B_down"].startswith("MOTION: air off, valves centred. Move piston B (counter 1) DOWN")
    assert "Nothing moves in this step" in prompts["loopback_wired"]
    # the steps left the rig as the backend had it: valves centred, spare AO at 0 V, closed cleanly
    assert [cards.ao.output_volts(c) for c in range(4)] == [5.0, 5.0, 5.0, 0.0] and cards.ao.sync_mode


VARIANTS = [
    ("sync_holds", lambda k: setattr(k.ao, "sync_holds", False), 1,
     "the output went to 8 V on the data write, before the strobe"),
    ("range_at_once", lambda k: setattr(k.ao, "range_waits_for_strobe", True), 1,
     "the range change waited for the strobe"),
    ("strobe_immediate", lambda k: setattr(k.ao, "strobe_in_immediate_zeroes", True), 1,
     "the strobe moved the output from 6 V to 0.000 V"),
    ("mux_advance", lambda k: setattr(k.ai, "sw_trigger_advances", False), 1,
     "every sample came from AI14 (tags [14, 14, 14, 14]): the MUX does not advance"),
    ("encoder_*", lambda k: setattr(k.counter, "b_routing_second_gate", 0x0081), 1,
     "the count moved the same way down and up: B does not set the count direction"),
    ("encoder_*", lambda k: setattr(k.counter, "a_source_select", 1), 1,
     "no counts: A does not reach the counter, or the counter is not armed"),
    ("encoder_*", lambda k: setattr(k.counter, "x4_honoured", False), 1, "X1 scaling: 0.25 of the expected counts"),
    ("encoder_*", None, -1, "X4, but counting the other way"),
]


@pytest.mark.parametrize("key, tweak, hand, outcome", VARIANTS, ids=[
    "sync_not_held", "range_waits", "strobe_zeroes", "mux_stuck", "b_unrouted", "a_needs_source", "x1", "inverted"])
def test_an_emulator_behaving_the_other_way_is_told_apart(cfg, tmp_path, key, tweak, hand, outcome):
    rc, out, facts, _, _ = run(cfg, tmp_path, tweak, hand)
    assert rc == 1
    differs = [k for k in ALL_FACTS[1:] if k.startswith(key.rstrip("*"))]
    assert {k: v for k, v in verdicts(facts).items() if v != "as assumed"} == {
        "subsystem_id": "not run", **{k: "differs" for k in differs}}
    for k in differs:
        assert facts[k]["outcome"] == outcome and facts[k]["action"]
        assert f"{k}: DIFFERS: {outcome} -> " in out
    if key == "mux_advance":   # the backend's own scan then trips its tag check, after the report was written
        assert "hw check: hardware fault: PCI-1710UL: sample tagged channel" in out


def test_per_channel_mux_option_reads_a_card_whose_mux_does_not_advance(cfg):
    hal = EmulatedPciHal(cfg, analog_in=lambda ch: 1.0 + ch, ai_mux_per_channel="true")
    hal.cards.ai.sw_trigger_advances = False
    hal.start()
    fb = hal.read()
    assert fb.pressures_bar.shape == (3, 2) and len(set(fb.pressures_bar.ravel().round(3))) == 6
    hal.close()


def test_unconfirmed_steps_are_not_run_and_a_wrong_wire_is_inconclusive(cfg, tmp_path):
    rc, out, facts, _, _ = run(cfg, tmp_path, answers={"loopback_wired": False, "encoder_C_down": False})
    assert rc == 0
    assert verdicts(facts)["sync_holds"] == "not run" and verdicts(facts)["encoder_C"] == "not run"
    rc, out, facts, _, _ = run(cfg, tmp_path, tweak=lambda k: k.ai.loopback.clear())   # wire not on AI15
    assert rc == 1 and facts["loopback"]["verdict"] == "inconclusive"
    assert facts["loopback"]["outcome"] == "AI15 reads 0.000 V with AO3 at 2.000 V"


@pytest.mark.parametrize("subsystem, verdict", [(0xD101, "as assumed"), (0xD100, "differs")])
def test_subsystem_id_is_reported_as_found(tmp_path, subsystem, verdict):
    rig_sysfs(tmp_path, ul_subsystem=subsystem)
    r = bu.subsystem_id(tmp_path)
    assert r.verdict == verdict
    assert r.measured["devices"] == [{"address": "0000:05:02.0", "subsystem": f"1000:{subsystem:04x}",
                                      "variant": "PCI-1710UL" if subsystem == 0xD101 else "PCI-1710U"}]


def test_non_interactive_cli_with_scripted_answers_writes_the_report(tmp_path):
    answers = tmp_path / "answers.json"
    answers.write_text(json.dumps({"loopback_wired": False, "encoder_A_down": True, "encoder_A_up": True}))
    report = tmp_path / "r.json"
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "hw", "check", "--emulator", str(tmp_path / "c.bin"),
                        "--samples", "2", "--answers", str(answers), "--report", str(report)],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    # nobody moved the emulated axis: the confirmed move shows no counts, which the check flags
    assert r.returncode == 1, r.stdout + r.stderr
    facts = {f["key"]: f for f in json.loads(report.read_text())["facts"]}
    assert facts["encoder_A"]["verdict"] == "differs" and facts["encoder_B"]["verdict"] == "not run"
    assert facts["mux_advance"]["verdict"] == "not run"
    answers.write_text("{\"loopback_wired\": 1}")
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "hw", "check", "--emulator", str(tmp_path / "c.bin"),
                        "--answers", str(answers)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "expected a JSON object of step -> true/false" in r.stderr


@pytest.mark.parametrize("flag, value, message", [
    ("--loopback-ai", "0", "--loopback-ai 0: must be a spare AI channel 1..15, not a pressure channel [0, 1, 2, 3, 4, 5]"),
    ("--loopback-ao", "1", "--loopback-ao 1: must be the spare AO channel (0..3, not a valve's [0, 1, 2])"),
    ("--move-mm", "80", "--move-mm must be within 0..50 mm, got 80"),
])
def test_a_bad_check_option_is_one_line_before_any_card_is_touched(tmp_path, flag, value, message):
    state = tmp_path / "c.bin"
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "hw", "check", "--emulator", str(state), flag, value],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and r.stderr == f"pneuctl: error: {message}\n" and r.stdout == ""
    assert not state.exists()
