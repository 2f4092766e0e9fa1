"""`make install-rig` into a temporary root (DESTDIR), as CI can run it (issue 13 item 7).

The venv is skipped (--no-venv: building it installs numpy, scipy, numba... and takes minutes); where a
check needs the venv's two programs, stand-ins are put at the paths the unit names, and the test says so.
"""

import fnmatch
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pneu import config
from pneu.drivers.discovery import CARDS

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "install_rig.py"


def _install(dest, *extra, check=True):
    r = subprocess.run([sys.executable, str(SCRIPT), "--destdir", str(dest), "--no-venv", *extra],
                       capture_output=True, text=True, timeout=60)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def _unit(dest):
    lines = (dest / "etc/systemd/system/pneud.service").read_text().splitlines()
    out = {}
    for ln in lines:
        if "=" in ln and not ln.startswith("#"):
            k, v = ln.split("=", 1)
            out.setdefault(k, []).append(v)
    return out


def _live_state():
    """What a staged install must not touch on this machine."""
    import grp
    import pwd
    paths = ["/etc/pneu/rig.yaml", "/etc/systemd/system/pneud.service", "/etc/udev/rules.d/60-pneu-daq.rules",
             "/etc/modprobe.d/pneu-comedi-blacklist.conf", "/opt/pneu"]
    state = {p: os.path.exists(p) for p in paths}
    state["user"] = "pneu" in {u.pw_name for u in pwd.getpwall()}
    state["group"] = "pneu" in {g.gr_name for g in grp.getgrall()}
    return state


def test_the_files_land_where_the_unit_and_the_rules_say(tmp_path):
    before = _live_state()
    dest = tmp_path / "root"
    r = _install(dest)
    assert _live_state() == before  # nothing outside DESTDIR: no user, no /etc file, no /opt/pneu
    unit = _unit(dest)
    exec_start = unit["ExecStart"][0].split()
    exec_stop = unit["ExecStopPost"][0].split()
    assert exec_start == ["/opt/pneu/bin/pneud", "--hal", "pci", "--config", "/etc/pneu/rig.yaml"]
    assert exec_stop == ["/opt/pneu/bin/pneu-safe", "--config", "/etc/pneu/rig.yaml"]
    # the two programs are the package's console scripts, which the venv at /opt/pneu puts in its bin/
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert {Path(exec_start[0]).name, Path(exec_stop[0]).name} <= set(scripts)
    # the configuration both name is installed, valid, and the repository's
    conf = dest / exec_start[-1].lstrip("/")
    assert conf.read_text() == (ROOT / "config" / "rig.yaml").read_text()
    assert oct(conf.stat().st_mode & 0o777) == "0o640"
    config.load(conf)
    # documentation the unit points at
    record = (dest / "opt/pneu/share/pneu/install-record.txt").read_text().splitlines()
    for url in unit["Documentation"][0].split():
        assert (dest / url[len("file:///"):]).is_file(), url
    assert unit["User"] == ["pneu"] and unit["Group"] == ["pneu"]
    assert unit["AmbientCapabilities"] == ["CAP_SYS_NICE CAP_IPC_LOCK"]
    assert unit["CapabilityBoundingSet"] == ["CAP_SYS_NICE CAP_IPC_LOCK"]  # nothing for the cards: see the rule
    # the kernel cache `pneuctl warm` fills at installation is the one pneud loads: inside its CacheDirectory
    assert unit["CacheDirectory"] == ["pneu"] and unit["Environment"] == ["NUMBA_CACHE_DIR=/var/cache/pneu/numba"]
    assert any("create /var/cache/pneu/numba for user pneu" in ln for ln in record)
    for rel, src in (("etc/udev/rules.d/60-pneu-daq.rules", "config/60-pneu-daq.rules"),
                     ("etc/modprobe.d/pneu-comedi-blacklist.conf", "config/pneu-comedi-blacklist.conf")):
        assert (dest / rel).read_text() == (ROOT / src).read_text()
        assert oct((dest / rel).stat().st_mode & 0o777) == "0o644"
    # the account and the live-system steps are recorded, not run
    record = (dest / "opt/pneu/share/pneu/install-record.txt").read_text().splitlines()
    assert any("groupadd --system pneu" in ln for ln in record)
    assert any("useradd --system --gid pneu --home-dir /var/lib/pneu" in ln for ln in record)
    assert any(ln.startswith("systemctl daemon-reload") for ln in record)
    assert "staged, not run on this system: create the system user pneu" in r.stdout
    assert sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file() and "share/doc" not in str(p)) == [
        "etc/modprobe.d/pneu-comedi-blacklist.conf", "etc/pneu/rig.yaml", "etc/systemd/system/pneud.service",
        "etc/udev/rules.d/60-pneu-daq.rules", "opt/pneu/share/pneu/install-record.txt"]


def test_an_existing_configuration_is_kept_and_paths_follow_the_options(tmp_path):
    dest = tmp_path / "root"
    _install(dest)
    conf = dest / "etc/pneu/rig.yaml"
    conf.write_text(conf.read_text() + "# the lab's own edits\n")
    r = _install(dest)
    assert conf.read_text().endswith("# the lab's own edits\n")
    assert f"keep the existing configuration {conf}" in r.stdout
    other = tmp_path / "other"
    _install(other, "--prefix", "/srv/pneu-2", "--config", "/etc/pneu-2/rig.yaml")
    unit = _unit(other)
    assert unit["ExecStart"] == ["/srv/pneu-2/bin/pneud --hal pci --config /etc/pneu-2/rig.yaml"]
    assert unit["ExecStopPost"] == ["/srv/pneu-2/bin/pneu-safe --config /etc/pneu-2/rig.yaml"]
    assert (other / "etc/pneu-2/rig.yaml").is_file() and not (other / "etc/pneu").exists()


def test_dry_run_prints_every_step_and_writes_nothing(tmp_path):
    dest = tmp_path / "root"
    dry = _install(dest, "--dry-run")
    assert not dest.exists()
    real = _install(tmp_path / "real")
    steps = [ln for ln in dry.stdout.splitlines() if re.match(r"\[\d+/\d+\] ", ln)]
    assert len(steps) == len(real.stdout.splitlines()) == int(steps[0].split("/")[1].split("]")[0]) == 14
    assert sum(" would " in ln for ln in steps) == 8  # the rest are staged-only (account, chown, cache, reloads)
    r = subprocess.run([sys.executable, str(SCRIPT), "--dry-run", "--no-venv"], capture_output=True, text=True,
                       timeout=60, env={k: v for k, v in os.environ.items() if k != "DESTDIR"})
    assert r.returncode == 0 and "would create the system user pneu (useradd --system" in r.stdout
    assert "would install the systemd unit /etc/systemd/system/pneud.service" in r.stdout


def test_uninstall_reverses_the_install(tmp_path):
    dest = tmp_path / "root"
    _install(dest)
    r = _install(dest, "--uninstall")
    left = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert left == ["etc/pneu/rig.yaml", "uninstall-record.txt"]  # the configuration is the lab's
    assert "userdel pneu && groupdel pneu" in (dest / "uninstall-record.txt").read_text()
    assert "systemctl disable --now pneud" in r.stdout
    _install(dest)
    _install(dest, "--uninstall", "--purge")
    assert sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file()) == ["uninstall-record.txt"]


def test_a_prefix_that_is_not_pneus_is_never_removed(tmp_path):
    dest = tmp_path / "root"
    (dest / "usr/local/lib").mkdir(parents=True)
    (dest / "usr/local/lib/keep").write_text("x")
    r = _install(dest, "--uninstall", "--prefix", "/usr/local", check=False)
    assert r.returncode == 2 and "not a pneu installation" in r.stderr and "Traceback" not in r.stderr
    assert (dest / "usr/local/lib/keep").exists()
    r = _install(dest, "--prefix", "/opt", check=False)
    assert r.returncode == 2 and "too shallow" in r.stderr


def _systemd_root(dest):
    for d in (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system")):
        if (d / "multi-user.target").exists():
            (dest / "usr/lib/systemd").mkdir(parents=True, exist_ok=True)
            os.symlink(d, dest / "usr/lib/systemd/system")
            return True
    return False


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed here")
def test_systemd_analyze_verify_accepts_the_unit(tmp_path):
    dest = tmp_path / "root"
    _install(dest)
    if not _systemd_root(dest):
        pytest.skip("no systemd unit directory with multi-user.target to verify the unit's dependencies against")

    def verify():
        return subprocess.run(["systemd-analyze", "verify", f"--root={dest}", "pneud.service"],
                              capture_output=True, text=True, timeout=60)

    r = verify()  # without the venv the programs the unit names are missing, and verify says so
    assert r.returncode != 0 and "/opt/pneu/bin/pneud" in r.stderr, r.stderr
    bin_dir = dest / "opt/pneu/bin"  # stand-ins for the venv's console scripts (skipped with --no-venv)
    bin_dir.mkdir(parents=True)
    for name in ("pneud", "pneu-safe"):
        (bin_dir / name).write_text("#!/bin/sh\nexit 0\n")
        (bin_dir / name).chmod(0o755)
    r = verify()
    assert r.returncode == 0 and "pneud.service" not in r.stdout + r.stderr, r.stdout + r.stderr
    unit = dest / "etc/systemd/system/pneud.service"
    unit.write_text(unit.read_text().replace("Type=notify", "Type=notifyy"))  # verify really reads it
    r = verify()
    assert "Failed to parse service type" in r.stderr or "notifyy" in r.stderr, r.stderr


# ------------------------------------------------------------------------------- the udev rule
def _rules():
    """Each rule line as ([(key, op, value)] matches, [(key, op, value)] assignments)."""
    out = []
    for ln in (ROOT / "config" / "60-pneu-daq.rules").read_text().splitlines():
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        matches, assigns = [], []
        for key, op, value in re.findall(r'\s*([A-Z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|=)\s*"([^"]*)"\s*,?', ln):
            (matches if op in ("==", "!=") else assigns).append((key, op, value))
        out.append((matches, assigns))
    return out


def _matches(matches, device) -> bool:
    """udev's match semantics for the keys used: shell glob, '|' alternatives; a missing attribute never
    matches '=='."""
    for key, op, pattern in matches:
        value = device.get(key)
        hit = value is not None and any(fnmatch.fnmatchcase(value, p) for p in pattern.split("|"))
        if hit != (op == "=="):
            return False
    return True


def _pci(vendor, device, sv="0x0000", sd="0x0000", action="add", subsystem="pci"):
    # sysfs files read "0x13fe\n"; udev compares them with trailing whitespace stripped
    return {"ACTION": action, "SUBSYSTEM": subsystem, "ATTR{vendor}": vendor, "ATTR{device}": device,
            "ATTR{subsystem_vendor}": sv, "ATTR{subsystem_device}": sd}


def test_the_udev_rule_matches_the_three_cards_and_nothing_else():
    rules = _rules()
    assert len(rules) == 3
    used = {k for m, _ in rules for k, _, _ in m}
    assert used <= {"ACTION", "SUBSYSTEM", "ATTR{vendor}", "ATTR{device}", "ATTR{subsystem_vendor}",
                    "ATTR{subsystem_device}"}
    cards = {  # IDs as the driver finds them (pneu.drivers.discovery.CARDS, REGISTERS.md 1)
        key: _pci(f"0x{k.vendor:04x}", f"0x{k.device:04x}",
                  *((f"0x{k.subsystem[0]:04x}", f"0x{k.subsystem[1]:04x}") if k.subsystem else ("0x13fe", "0x1720")))
        for key, k in CARDS.items()
    }
    others = {
        "PCI-1710U (subsystem 1000:d100)": _pci("0x13fe", "0x1710", "0x1000", "0xd100"),
        "PCI-1710HGU (subsystem 1000:d102)": _pci("0x13fe", "0x1710", "0x1000", "0xd102"),
        "PCI-1710L (subsystem 13fe:0001)": _pci("0x13fe", "0x1710", "0x13fe", "0x0001"),
        "PCI-1716 (Advantech 13fe:1716)": _pci("0x13fe", "0x1716"),
        "PCI-6602 (NI 1093:1310)": _pci("0x1093", "0x1310"),
        "PXI-6601 (NI 1093:2c70)": _pci("0x1093", "0x2c70"),
        "an Intel NIC": _pci("0x8086", "0x1533", "0x8086", "0x0001"),
        "device ID 0x1720 of another vendor": _pci("0x8086", "0x1720"),
        "the PCI-1720U on remove": _pci("0x13fe", "0x1720", action="remove"),
        "the IDs on another bus": _pci("0x13fe", "0x1720", subsystem="usb"),
        "no attributes": {"ACTION": "add", "SUBSYSTEM": "pci"},
    }
    for key, dev in cards.items():
        hits = [a for m, a in rules if _matches(m, dev)]
        assert len(hits) == 1, key
        runs = " ".join(v for k, _, v in hits[0] if k == "RUN")
        granted = set(re.findall(r"%S%p/(resource\d+)", runs))
        assert granted == {f"resource{b}" for b in CARDS[key].bars}, key  # exactly the BARs the driver maps
        assert "/bin/chgrp pneu " in runs and "%S%p/enable" in runs and "/bin/chmod 0660 " in runs
        assert ("ATTR{enable}", "=", "1") in hits[0]
    for name, dev in others.items():
        assert not any(_matches(m, dev) for m, _ in rules), name


@pytest.mark.skipif(subprocess.run(["sh", "-c", "udevadm verify --help"], capture_output=True).returncode != 0,
                    reason="this udevadm has no 'verify' (systemd < 254)")
def test_udevadm_verify_accepts_the_rule():
    r = subprocess.run(["udevadm", "verify", str(ROOT / "config" / "60-pneu-daq.rules")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_blacklist_names_the_comedi_drivers_of_the_three_cards():
    lines = [ln.split() for ln in (ROOT / "config" / "pneu-comedi-blacklist.conf").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    mods = {"adv_pci1710", "adv_pci1720", "ni_660x"}
    assert {m for cmd, m, *_ in lines if cmd == "blacklist"} == mods
    assert {m for cmd, m, *rest in lines if cmd == "install" and rest == ["/bin/false"]} == mods
