"""Fault injection end to end (issue 8 item 1): a real pneud on the simulated rig (virtual clock,
seed 3) prints sample:circle; at 30 % of its extrusion (the same point of the path in every run) a fault
is injected into the plant's channels (pneu.sim.faults);
the ground-truth recorder (faultrig.FaultRig) tells the tests what really happened, tick by tick.

For each fault the test asserts:
- detection: FAULT, and the HAL's safe() (valve codes 2048 = 5 V, extruder off) in the tick whose
  number is counted from the fault's *effect onset* (``_onset`` below, the rules of tools.fault_sweep: when
  the fault first makes a signal wrong or the motion leave its fault-free band), within CASES' bound;
- the job telemetry file agrees: its last sample is the tick before the trip, all with sequence numbers;
- the platform's true piston speeds never meet an end stop faster than END_STOP_MM_S (0: no contact
  at all), except the stuck valve, which safe() cannot close (see VALVE_STOP_MM_S);
- the cause is named in status (code and message) and in the log, and the daemon keeps answering.

The numbers each run measured are printed (pytest -s) and collected in docs/security.md's table.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from faultrig import TF, read_truth
from pneu.daemon import telemetry
from pneu.planning import samples
from tools.fault_sweep import FROZEN_BAND_MM, MEAN_BAND_BAR, NOISE_BAND_BAR, TRACKING_BAND_MM

SIM = ["--hal", "faultrig:FaultRig", "--clock", "virtual", "--seed", "3", "--start", "home"]
# the faults are armed at this tick of extrusion (faultrig: $PNEU_FAULT_ARM_EXTRUDING), 30 % of the
# circle's 4437: the same point of the path in every run, so each run measures the same instant
ARM_EXTRUDING_TICKS = 1331
CENTRE_CODE = 2048
STROKE_MM = 500.0
END_STOP_MM_S = 0.0            # no end-stop contact at all after any fault safe() can act on
VALVE_STOP_MM_S = 1200.0       # a stuck-open spool drives its piston into the stop; measured 165-714 mm/s

# fault spec (parse_cli syntax, onset relative to arming), expected status code, detection bound (ticks
# after the effect onset): the 5 at this instant (ARM_EXTRUDING_TICKS), except the stuck pressure
# sensor, the stuck valve and the lost supply (their floors below). Measured over 8-9 runs each (the path point is fixed; the sensor noise differs with how long the
# rig held before the job): frozen encoder (its floor, below), jump 0, open circuit 0, out of range 0, stuck valve 0,
# supply lost 0-3, stuck sensor: 1-3 when the envelope has evidence at the freeze, else the noise-limited
# chance run (16 repeats for the quietest sensor an unidentified rig may have, 0.005 bar; measured 14 here,
# hence 17; docs/security-derivations.md, "Stuck pressure sensor"). How the latency depends on the instant is tests/faults/test_fault_sweep.py's subject
# (tools.fault_sweep, headless): the frozen encoder and the stuck sensor take longer at some instants, where
# the evidence is physics- or noise-limited (docs/security.md, "Floors").
CASES = {
    # the floor of an unidentified rig (docs/security.md, "Frozen encoder"): the force and mass balance
    # cannot tell the moving piston from a held one until it runs at ~0.7 m/s; the sweep measured 65-288
    # (median 74); at this instant (30 %) the neighbouring instants gave 67-72
    "encoder_frozen": ("encoder_frozen:axis=0", "encoder_frozen", 90),
    "encoder_jump": ("encoder_jump:axis=1,counts=-7000", "encoder_jump", 5),
    "pressure_stuck": ("pressure_stuck:axis=2,chamber=0", "pressure_stuck", 17),
    "pressure_open": ("pressure_open:axis=1,chamber=1", "pressure_open", 5),
    "pressure_out_of_range": ("pressure_out_of_range:axis=2,chamber=0", "pressure", 5),
    # named before the following error leaves its band; the envelope cannot exclude the stuck opening while
    # a command of its look-back D may still be acting (D = 17 ticks with an unidentified rig's 5 ms line,
    # pneu.rt.plausibility.envelope_delay_ticks): measured 10 at this instant (2 with D = 8, a look-back
    # that a line over ~0.5 ms outruns), bound D
    "valve_stuck_open": ("valve_stuck_open:axis=0", ("valve_stuck", "following_error"), 17),
    # with the envelope's thresholds from an unidentified sensor's noise bound (sigma_p 0.0225 bar:
    # 0.223 / 0.315 bar) the chamber needs more ticks to fall that far short: the sweep over six instants
    # measured 8-19 ticks on the nominal profile (docs/security.md), 6-11 at this one; 0-3 with 0.08 / 0.09 bar
    "supply_lost": ("supply_lost", "supply_lost", 19),
}
# may trip before its effect appears (no onset); the bound is then on the ticks after the injection
BEFORE_EFFECT = {"valve_stuck_open": 40}  # measured 9-22 (docs/security.md)


def _run(pneud, tmp_path, spec, settle_s=0.0, arm_extruding=ARM_EXTRUDING_TICKS):
    env = {"PNEU_TRUTH_FILE": str(tmp_path / "truth.f64"), "PNEU_TEST_FAULTS": spec,
           "PNEU_FAULT_ARM_EXTRUDING": str(arm_extruding)}
    d = pneud(SIM, env=env)
    d.home()
    from pneu import config
    job = samples.load("circle", config.default())
    res = d.call("submit", {"name": "circle"}, frames=[json.dumps(job.to_dict()).encode()], timeout_s=60)
    st = d.wait(lambda s: s["state"] == "FAULT", 120, "FAULT", poll_s=0.005)
    if settle_s:
        time.sleep(settle_s)
    truth = read_truth(tmp_path / "truth.f64")
    return d, res["job_id"], st, truth


def _onset(name, spec, truth, a, tel, tel_first_tick):
    """Row of the truth ring at which the fault's effect starts (see the module doc), or None when it never
    appears before the trip."""
    if name == "encoder_frozen":
        # the reading is wrong by more than a healthy encoder on a sticking seal explains (100 counts)
        ax = 0
        moved = np.abs(truth[a:, TF["y_a"] + ax] - truth[a, TF["y_a"] + ax]) > FROZEN_BAND_MM
        # a piston that never strays 0.1 mm from the frozen reading before the trip: no effect (None)
        return a + int(np.argmax(moved)) if moved.any() else None
    if name == "pressure_stuck":
        k = 2 * 2 + 0
        off = np.abs(truth[a:, TF["read_a1"] + k] - truth[a:, TF["live_a1"] + k]) > NOISE_BAND_BAR
        return a + int(np.argmax(off)) if off.any() else None
    if name == "supply_lost":
        mean = truth[a:, TF["read_a1"]:TF["read_a1"] + 6].mean(axis=1)
        low = mean < MEAN_BAND_BAR
        return a + int(np.argmax(low)) if low.any() else None
    if name == "valve_stuck_open":
        # the job telemetry row of truth row r is r - tel_first_tick (one row per tick, no gaps)
        err = np.abs(tel["q_ref_a"] - tel["y_a"])
        rows = np.arange(len(err)) + tel_first_tick
        late = (rows >= a) & (err > TRACKING_BAND_MM)
        return int(rows[np.argmax(late)]) if late.any() else None
    return a  # the reading is wrong from the first faulty sample on


@pytest.mark.parametrize("name", list(CASES))
def test_fault_mid_print_detected_made_safe_and_named(name, pneud, tmp_path):
    spec, code, bound = CASES[name]
    d, job_id, st, truth = _run(pneud, tmp_path, spec, settle_s=1.5 if name == "valve_stuck_open" else 0.3)
    active = np.nonzero(truth[:, TF["active"]] > 0)[0]
    assert len(active), "the fault never became active"
    a = int(active[0])
    safe = truth[:, TF["safe_calls"]]
    det_row = a + int(np.argmax(safe[a:] > safe[a]))
    assert safe[det_row] > safe[a], "safe() was never called after the fault"
    trip_tick = det_row - 1  # safe() ran inside the tick that read row det_row - 1
    # the job's telemetry: one row per tick up to the tick before the trip, contiguous sequence numbers
    rec = d.job(job_id)
    assert rec["state"] == "failed"
    tel = telemetry.read(rec["telemetry"])
    assert np.all(np.diff(tel["seq"]) == 1) and tel.drops == 0
    tel_first_tick = trip_tick - len(tel.data)  # truth row of the job's first telemetry row
    # the file's last sample is the tick before the trip: the same measured pistons, bit for bit
    assert np.array_equal(tel.columns("y_a", "y_b", "y_c")[-1], truth[trip_tick - 1, TF["meas_a"]:TF["meas_c"] + 1])
    onset = _onset(name, spec, truth, a, tel, tel_first_tick)
    if onset is None:
        # tripped before the effect showed at all: allowed only where the check reads the fault's signature
        # before its effect (the stuck spool in the chamber pressures), and then bounded from the injection
        print(f"\n{name}: injected at tick {a}, trip tick {trip_tick} before any effect, {trip_tick - a} ticks "
              f"after injection")
        assert name in BEFORE_EFFECT, f"{name}: its effect never appeared, yet it tripped: broken rule or fault"
        assert trip_tick - a <= BEFORE_EFFECT[name]
    else:
        latency = trip_tick - onset
        print(f"\n{name}: injected at tick {a}, effect onset tick {onset}, trip tick {trip_tick}: "
              f"{latency} ticks after the onset, {trip_tick - a} after injection")
        assert latency <= bound, f"{name}: detected {latency} ticks after the effect onset (bound {bound})"
    # outputs safe at the trip: every DAC code at the centre, extruder off, from then on
    after = truth[det_row:]
    assert np.all(after[:, TF["code_a"]:TF["code_c"] + 1] == CENTRE_CODE)
    assert np.all(after[:, TF["extruder"]] == 0.0)
    # end stops: true piston positions and speeds after the onset
    y = truth[a:, TF["y_a"]:TF["y_c"] + 1]
    v = truth[a:, TF["v_a"]:TF["v_c"] + 1]
    contact = (y <= 0.05) | (y >= STROKE_MM - 0.05)
    hit_speed = float(np.abs(v[contact]).max()) if contact.any() else 0.0
    print(f"{name}: end-stop contact speed {hit_speed:.0f} mm/s, peak piston speed after the fault "
          f"{np.abs(v).max():.0f} mm/s")
    if name == "valve_stuck_open":
        assert hit_speed <= VALVE_STOP_MM_S
        assert np.all(np.abs(truth[det_row:, TF["y_b"]:TF["y_c"] + 1] - truth[det_row, TF["y_b"]:TF["y_c"] + 1])
                      < 25.0)  # the healthy axes are held by their closed valves
    else:
        assert hit_speed <= END_STOP_MM_S, f"{name}: end stop hit at {hit_speed:.0f} mm/s"
    # cause named in status, job record and log; the daemon still answers
    # a stuck valve is named by whichever check sees it first: the valve check or FERROR
    assert st["fault"]["code"] in ((code,) if isinstance(code, str) else code), st["fault"]
    msg = st["fault"]["message"]
    assert msg and msg in rec["message"]
    assert f"FAULT: {msg}" in d.log_text()
    assert d.call("ping")["pong"] is True
    st2 = d.call("status")
    assert st2["state"] == "FAULT" and st2["valves_v"] == [5.0, 5.0, 5.0] and st2["extrude"] is False
    # FAULT is latched until reset; the injected faults persist, so a check that runs in every state
    # (the pressure window) latches it again at once, the path-only checks do not (SAFE does not print)
    d.call("reset")
    time.sleep(0.2)
    st3 = d.call("status")
    if st["fault"]["code"] == "pressure":
        assert st3["state"] == "FAULT" and st3["fault"]["code"] == "pressure"
    else:
        assert st3["state"] == "SAFE" and st3["fault"] is None


# the stall test's watchdog gap: far enough above the 10-20 ms a loaded shared VM deschedules the loop for
# that its own stalls rarely come first (at 10 ms, three runs in a row were ended by the VM's stalls
# before the injected one on a loaded CI host), and the injected stall three times it
WATCHDOG_TEST_GAP_S = 0.025


def _stall_attempt(pneud, tmp_path, k):
    """One real-time daemon with a 75 ms stall armed in hal.read(); returns its status at the trip, the
    ground truth and the index of the stalled tick (-1: the daemon tripped before the stall happened)."""
    import yaml
    from pneu import config
    data = yaml.safe_load(open(config.default_path()))
    data["daemon"]["watchdog_max_gap_s"] = WATCHDOG_TEST_GAP_S
    cfg_path = tmp_path / f"rig{k}.yaml"
    cfg_path.write_text(yaml.safe_dump(data))
    truth_path = tmp_path / f"truth{k}.f64"
    env = {"PNEU_TRUTH_FILE": str(truth_path),
           "PNEU_TEST_FAULTS": f"tick_stall@0.5:duration_s={3 * WATCHDOG_TEST_GAP_S:g}",
           "PNEU_FAULT_ARM": str(tmp_path / f"arm{k}")}
    d = pneud(["--config", str(cfg_path), "--hal", "faultrig:FaultRig", "--clock", "realtime", "--start", "home"],
              env=env)
    d.call("home")
    (tmp_path / f"arm{k}").touch()
    st = d.wait(lambda s: s["state"] == "FAULT", 20, "FAULT", poll_s=0.005)
    truth = read_truth(truth_path)
    active = truth[:, TF["active"]] > 0
    a = int(np.argmax(active)) if active.any() else -1
    # the plant runs on the wall clock here: a gap over the watchdog's limit between the loop's reads
    # before the injected stall is the VM's own stall, which tripped the watchdog first. The loop ticks
    # from the safe() that ends its warm-up (pneu.rt.loop: 201 reads, then gc.collect, a gap)
    safe = truth[:, TF["safe_calls"]]
    w = int(np.argmax(safe > safe[0]))
    if a >= 0 and np.diff(truth[w:a, TF["t_s"]]).max(initial=0.0) > data["daemon"]["watchdog_max_gap_s"]:
        a = -1
    # a safe() already counted in the stalled tick's row: the trip came from the tick before it, on a gap
    # the VM made on its way into that read (a 10.6 ms gap, not the 30 ms one, seen at load 7)
    if a >= 0 and truth[a, TF["safe_calls"]] > truth[a - 1, TF["safe_calls"]]:
        a = -1
    return d, st, truth, a


def test_stalled_tick_in_real_time_trips_the_watchdog_next_tick(pneud, tmp_path):
    """A 75 ms stall inside hal.read() (realtime clock) while homing moves the pistons: the next tick
    sees the gap and trips WATCHDOG_GAP. daemon.watchdog_max_gap_s is set to 25 ms here (the value for
    a real RT host is ~5 ms, the real cards' bound 16.3 ms; the shared development VM needs 100 ms, see
    rig.yaml).

    A shared VM stalls on its own now and then for 10-150 ms (docs/security.md, the soak). When such a
    stall trips the watchdog *before* the injected one happened (the ground truth, on the wall clock, shows
    a gap over the limit before the stalled read), that run says nothing about our detection: it is repeated, at most three more times. A trip
    after the injected stall is always judged, strictly."""
    for k in range(4):
        d, st, truth, a = _stall_attempt(pneud, tmp_path, k)
        if a >= 0:
            break
        assert st["fault"]["code"] == "watchdog_gap", st["fault"]  # only a VM stall may end a run early
        print(f"\nattempt {k}: the VM stalled first ({st['fault']['message']}); again")
        d.stop()
    assert a >= 0, "the VM stalled before the injected stall in four runs"
    safe = truth[:, TF["safe_calls"]]
    det_row = a + int(np.argmax(safe[a:] > safe[a]))
    trip_tick = det_row - 1
    print(f"\ntick_stall (realtime): stalled tick {a}, trip tick {trip_tick}; status {st['fault']}")
    assert st["fault"]["code"] == "watchdog_gap", st["fault"]
    assert trip_tick - a <= 1  # the tick after the stalled one
    gap_ms = float(st["fault"]["message"].split("watchdog: ")[1].split(" ms")[0])
    assert 75.0 <= gap_ms < 150.0
    assert np.all(truth[det_row:, TF["code_a"]:TF["code_c"] + 1] == CENTRE_CODE)
    assert f"FAULT: {st['fault']['message']}" in d.log_text()
    assert d.call("ping")["pong"] is True


def test_fault_option_of_pneud_reaches_the_simulated_rig(pneud):
    """`pneud --fault SPEC` (pneu.sim.faults.parse_cli syntax) injects into the simulated rig."""
    d = pneud(["--hal", "sim", "--clock", "virtual", "--start", "home",
               "--fault", "pressure_out_of_range@0.5:axis=1,chamber=0"])
    st = d.wait(lambda s: s["state"] == "FAULT", 30, "FAULT")
    assert st["fault"] == {"code": "pressure",
                           "message": "implausible pressure on axis B: 10.00 bar (plausible up to 7.50 bar)"}
    assert d.call("ping")["pong"] is True


def test_fault_option_refused_for_a_backend_without_faults(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "pneu.daemon.main", "--hal", "pneu.drivers.pcihal:EmulatedPciHal",
                        "--fault", "supply_lost", "--runtime-dir", str(tmp_path), "--state-dir", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--fault" in r.stderr, r.stderr
