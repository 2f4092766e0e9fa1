"""Enable and verify on open (issue 19): a card with decoding off (writes lost, reads all-ones) is refused.

One test per card, through PciHal (and so pneud, pneuctl hw check), plus pneu-safe for the two cards it
touches. The refusal is one HalFault line naming the card and its address, the backend ends in ERROR with
everything released, and the valves are never reported centred when the valve card did not answer.
"""

import io

import pytest

from pneu.cli import cmd_hw
from pneu.drivers.emulators import EmulatedCards
from pneu.drivers.pcihal import EmulatedPciHal
from pneu.drivers.safe_helper import make_safe
from pneu.hal.base import HalFault, HalState

REFUSAL = {
    "pci1720": "PCI-1720U at emulator does not answer: range register reads 0xff after writing 0xd5 "
               "(all ones: I/O decoding off or no card); valves NOT centred",
    "pci1710": "PCI-1710UL at emulator does not answer: status reads 0xffff (all ones: I/O decoding off or no card)",
    "pci6601": "PCI-6601 at emulator does not answer: MITE chip signature reads 0xffffffff "
               "(all ones: memory decoding off or no card)",
}


@pytest.mark.parametrize("card", sorted(REFUSAL))
def test_card_with_decoding_off_is_refused_on_open(cfg, card):
    hal = EmulatedPciHal(cfg, decoding_off=[card])
    with pytest.raises(HalFault) as exc:
        hal.start()
    assert str(exc.value) == REFUSAL[card]
    assert hal.state is HalState.ERROR and hal.error == REFUSAL[card]
    assert hal.ao is None and hal.ai is None and hal.counter is None          # nothing left half-open
    ao = hal.cards.ao
    if card == "pci1720":
        # the centring writes were lost: the outputs are still the power-up 0 V on 0-5 V (valves open)
        assert [ao.output_volts(c) for c in range(3)] == [0.0] * 3 and ao.range_register == 0
        assert ao.writes() and all(e[0] == "w" for e in ao.writes())          # the writes were made...
        assert not hal.cards.ai.log and not hal.cards.counter.mite.log       # ...and no other card touched
    else:
        assert [ao.output_volts(c) for c in range(3)] == [5.0] * 3           # valve card answered: centred
    if card == "pci6601":
        assert not hal.cards.counter.tio.log                                 # no counter set-up attempted
    hal.close()
    assert hal.state is HalState.CLOSED


def test_a_working_set_of_cards_passes_the_checks_and_reports_nothing(cfg):
    hal = EmulatedPciHal(cfg)
    hal.start()
    reads = [e for e in hal.cards.ao.log if e[0] == "r" and e[2] == 0x08]
    assert reads[-1] == ("r", 8, 0x08, 0x15)                                   # the read-back after centring
    sig = [e for e in hal.cards.counter.mite.log if e[0] == "r"]
    assert sig == [("r", 32, 0x460, 0x3E00)]
    hal.close()


@pytest.mark.parametrize("card", sorted(REFUSAL))
def test_hw_check_reports_the_card_that_does_not_answer_in_one_line(cfg, card):
    out = io.StringIO()
    hal = EmulatedPciHal(cfg, decoding_off=[card], log=False)
    rc = cmd_hw.run_check(hal, cfg, lambda: True, samples=2, out=out)
    assert rc == 1
    assert out.getvalue().splitlines() == [f"hw check: hardware fault: {REFUSAL[card]}"]   # never "opened"


@pytest.mark.parametrize("card, problem", [
    ("pci1720", "valves not centred: " + REFUSAL["pci1720"]),
    ("pci1710", "extruder not switched off: " + REFUSAL["pci1710"]),
])
def test_pneu_safe_reports_a_card_that_does_not_answer(cfg, card, problem):
    cards = EmulatedCards(log=False)
    cards.decoding_off(card)
    assert make_safe(cfg, cards=cards) == [problem]
    other = EmulatedCards(log=False)
    assert make_safe(cfg, cards=other) == []
    assert [other.ao.output_volts(c) for c in range(3)] == [5.0] * 3


def test_pneud_does_not_start_on_a_valve_card_that_does_not_answer(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "pneu.daemon.main", "--hal", "pneu.drivers.pcihal:EmulatedPciHal",
                        "--hal-opt", "decoding_off=pci1720", "--clock", "realtime",
                        "--runtime-dir", str(tmp_path), "--state-dir", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert f"FAULT: {REFUSAL['pci1720']}\n" in r.stderr and "Traceback" not in r.stderr  # one line
    assert r.stderr.rstrip().endswith("pneud: error: the loop process failed to start "
                                      "(hal 'pneu.drivers.pcihal:EmulatedPciHal'); see the log above")
