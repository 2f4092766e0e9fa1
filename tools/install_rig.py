#!/usr/bin/env python3
"""Install pneu on the rig PC, or remove it: `sudo make install-rig` / `sudo make uninstall-rig`.

Install, in this order (every step is printed; --dry-run prints them and does nothing):

1. a virtual environment at PREFIX (default /opt/pneu) with pneu installed into it (pneud, pneu-safe,
   pneuctl in PREFIX/bin) and the docs in PREFIX/share/doc/pneu;
2. the `pneu` system group and user (no login, home /var/lib/pneu, pneud's StateDirectory);
3. the rig configuration CONFIG (default /etc/pneu/rig.yaml) from config/rig.yaml, root:pneu 0640, kept
   when it already exists;
4. /var/cache/pneu/numba for user pneu, and `pneuctl warm` run there as user pneu: numba's kernels
   compiled for this CPU before pneud first starts (the unit sets NUMBA_CACHE_DIR to it);
5. the systemd unit /etc/systemd/system/pneud.service from config/pneud.service with PREFIX and CONFIG
   written in (ExecStart=PREFIX/bin/pneud --hal pci --config CONFIG, ExecStopPost=PREFIX/bin/pneu-safe
   --config CONFIG);
6. the udev rule /etc/udev/rules.d/60-pneu-daq.rules (group pneu on the three cards' BAR files, cards
   enabled) and the modprobe file /etc/modprobe.d/pneu-comedi-blacklist.conf (no comedi on the cards);
7. systemctl daemon-reload, udev rules reloaded and the PCI devices re-triggered, so the rule applies
   to the cards already present.

With --destdir DIR (make's DESTDIR) every file goes under DIR instead of /, nothing outside DIR is
written, and the steps that change the running system (the user and group, ownership, the kernel
cache, systemctl, udevadm) are printed and recorded in DIR/PREFIX/share/pneu/install-record.txt
instead of run. The venv is built at DIR/PREFIX (a venv is not relocatable: a staged venv is for
inspection); --no-venv skips it.

Uninstall reverses it: stop and disable pneud (its ExecStopPost centres the valves), remove the unit,
the udev rule, the modprobe file, the venv, the kernel cache and the user and group. The configuration
and /var/lib/pneu (the job journal and telemetry) are kept unless --purge.

Only the standard library: it runs with the system python3, before any venv exists.
"""

from __future__ import annotations

import argparse
import grp
import os
import pwd
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
USER = GROUP = "pneu"
STATE_DIR = "/var/lib/pneu"
NUMBA_CACHE = "/var/cache/pneu/numba"  # the unit's Environment=NUMBA_CACHE_DIR (CacheDirectory=pneu)
UNIT_TEMPLATE_PREFIX = "/opt/pneu"  # as written in config/pneud.service
UNIT_TEMPLATE_CONFIG = "/etc/pneu/rig.yaml"
UNIT_PATH = "/etc/systemd/system/pneud.service"
UDEV_RULE = "60-pneu-daq.rules"
UDEV_PATH = "/etc/udev/rules.d/" + UDEV_RULE
MODPROBE_FILE = "pneu-comedi-blacklist.conf"
MODPROBE_PATH = "/etc/modprobe.d/" + MODPROBE_FILE
RECORD = "share/pneu/install-record.txt"
DOCS = ("bring-up.md", "protocol.md", "hal.md", "job-format.md", "security.md", "control.md", "gcode.md")


class InstallError(Exception):
    pass


@dataclass
class Step:
    what: str                       # one line, printed before it runs
    run: Callable[[], None] | None  # None: a step on the live system that a staged install only records


class Installer:
    def __init__(self, args):
        self.destdir = Path(args.destdir) if args.destdir else None
        self.prefix = args.prefix.rstrip("/") or "/"
        self.config = args.config
        self.python = args.python
        self.source = Path(args.source)
        self.venv = not args.no_venv
        self.purge = getattr(args, "purge", False)
        self.dry_run = args.dry_run
        self.recorded: list[str] = []
        for name, value in (("--prefix", self.prefix), ("--config", self.config)):
            if not value.startswith("/"):
                raise InstallError(f"{name} must be an absolute path, got {value!r}")
        if len(Path(self.prefix).parts) < 3:  # /opt/pneu at least: uninstall removes the whole prefix
            raise InstallError(f"--prefix {self.prefix!r} is too shallow for a directory of pneu's own "
                               f"(e.g. /opt/pneu)")

    # ------------------------------------------------------------------ paths
    def target(self, path: str) -> Path:
        """Where an absolute system path lands: under DESTDIR when staging."""
        return self.destdir / path.lstrip("/") if self.destdir else Path(path)

    @property
    def live(self) -> bool:
        return self.destdir is None

    # ------------------------------------------------------------------ steps
    def install_steps(self) -> list[Step]:
        prefix = self.target(self.prefix)
        steps = []
        if self.venv:
            steps.append(Step(f"create the virtual environment {prefix} ({self.python} -m venv)",
                              lambda: self._sh([self.python, "-m", "venv", str(prefix)])))
            steps.append(Step(f"install pneu from {self.source} into it ({prefix}/bin/pip install)",
                              lambda: self._sh([str(prefix / "bin" / "pip"), "install", "--quiet", str(self.source)])))
        else:
            steps.append(Step(f"skip the virtual environment {prefix} (--no-venv)", lambda: None))
        docs = self.target(f"{self.prefix}/share/doc/pneu")
        steps.append(Step(f"copy the docs to {docs}", lambda: self._copy_docs(docs)))
        steps += self._account_steps()
        conf = self.target(self.config)
        if conf.exists():
            steps.append(Step(f"keep the existing configuration {conf}", lambda: None))
        else:
            steps.append(Step(f"install the rig configuration {conf} (from config/rig.yaml, mode 0640)",
                              lambda: self._write(conf, (self.source / "config" / "rig.yaml").read_text(), 0o640)))
        steps.append(self._live(f"chown root:{GROUP} {self.config} and its directory (pneud reads it as {USER})",
                                lambda: self._chown_config()))
        steps.append(self._live(f"create {NUMBA_CACHE} for user {USER} (the unit's NUMBA_CACHE_DIR)",
                                self._make_cache_dir))
        warm = [str(Path(self.prefix) / "bin" / "pneuctl"), "--config", self.config, "warm"]
        if self.venv:
            steps.append(self._live(f"compile the kernels for this CPU as user {USER} (runuser -u {USER} -- env "
                                    f"NUMBA_CACHE_DIR={NUMBA_CACHE} {' '.join(warm)}; ~1 min, once)",
                                    lambda: self._sh(["runuser", "-u", USER, "--", "env",
                                                      f"NUMBA_CACHE_DIR={NUMBA_CACHE}", *warm])))
        else:
            steps.append(Step(f"skip compiling the kernels (--no-venv; {' '.join(warm)} would)", lambda: None))
        steps.append(Step(f"install the systemd unit {self.target(UNIT_PATH)} (ExecStart={self.prefix}/bin/pneud, "
                          f"ExecStopPost={self.prefix}/bin/pneu-safe --config {self.config})",
                          lambda: self._write(self.target(UNIT_PATH), self.unit_text(), 0o644)))
        steps.append(Step(f"install the udev rule {self.target(UDEV_PATH)} (group {GROUP} on the three cards)",
                          lambda: self._write(self.target(UDEV_PATH),
                                              (self.source / "config" / UDEV_RULE).read_text(), 0o644)))
        steps.append(Step(f"install the comedi blacklist {self.target(MODPROBE_PATH)}",
                          lambda: self._write(self.target(MODPROBE_PATH),
                                              (self.source / "config" / MODPROBE_FILE).read_text(), 0o644)))
        steps.append(self._live("systemctl daemon-reload", lambda: self._sh(["systemctl", "daemon-reload"])))
        steps.append(self._live("udevadm control --reload-rules && udevadm trigger --action=add "
                                "--subsystem-match=pci (the rule reaches the cards already present)",
                                lambda: (self._sh(["udevadm", "control", "--reload-rules"]),
                                         self._sh(["udevadm", "trigger", "--action=add", "--subsystem-match=pci"]))))
        if not self.live:
            steps.append(Step(f"record the live-system steps in {self.target(self.prefix) / RECORD}",
                              self._write_record))
        return steps

    def uninstall_steps(self) -> list[Step]:
        steps = [self._live("systemctl disable --now pneud (its ExecStopPost centres the valves)",
                            lambda: self._sh(["systemctl", "disable", "--now", "pneud"], check=False))]
        for path in (UNIT_PATH, UDEV_PATH, MODPROBE_PATH):
            steps.append(Step(f"remove {self.target(path)}", lambda p=path: self._remove(self.target(p))))
        steps.append(self._live("systemctl daemon-reload && udevadm control --reload-rules",
                                lambda: (self._sh(["systemctl", "daemon-reload"]),
                                         self._sh(["udevadm", "control", "--reload-rules"]))))
        prefix = self.target(self.prefix)
        steps.append(Step(f"remove the virtual environment and docs {prefix}", lambda: self._remove_prefix(prefix)))
        steps.append(self._live(f"remove the kernel cache {Path(NUMBA_CACHE).parent}",
                                lambda: shutil.rmtree(Path(NUMBA_CACHE).parent, ignore_errors=True)))
        steps.append(self._live(f"userdel {USER} && groupdel {GROUP}", self._remove_account))
        if self.purge:
            steps.append(Step(f"remove the configuration {self.target(self.config)} (--purge)",
                              lambda: self._remove(self.target(self.config))))
            steps.append(Step(f"remove the state directory {self.target(STATE_DIR)} (--purge)",
                              lambda: shutil.rmtree(self.target(STATE_DIR), ignore_errors=True)))
        else:
            steps.append(Step(f"keep the configuration {self.target(self.config)} and {self.target(STATE_DIR)} "
                              f"(jobs, telemetry); --purge removes them", lambda: None))
        if not self.live:
            steps.append(Step("record the live-system steps next to the staged tree",
                              lambda: self._write_record(self.destdir / "uninstall-record.txt")))
        return steps

    def _account_steps(self) -> list[Step]:
        return [
            self._live(f"create the system group {GROUP} (groupadd --system {GROUP})", self._add_group),
            self._live(f"create the system user {USER} (useradd --system --gid {GROUP} --home-dir {STATE_DIR} "
                       f"--no-create-home --shell /usr/sbin/nologin {USER})", self._add_user),
        ]

    def _live(self, what: str, run: Callable[[], None]) -> Step:
        """A step that changes the running system: run when installing for real, recorded when staging."""
        if self.live:
            return Step(what, run)
        return Step(what, None)

    # ------------------------------------------------------------------ actions
    def unit_text(self) -> str:
        text = (self.source / "config" / "pneud.service").read_text()
        for needed in (f"ExecStart={UNIT_TEMPLATE_PREFIX}/bin/pneud ", f"ExecStopPost={UNIT_TEMPLATE_PREFIX}/bin/pneu-safe "):
            if needed not in text:
                raise InstallError(f"config/pneud.service: no line starting {needed!r} to fill in")
        return text.replace(UNIT_TEMPLATE_CONFIG, self.config).replace(UNIT_TEMPLATE_PREFIX, self.prefix)

    def _sh(self, argv: list[str], check: bool = True) -> None:
        r = subprocess.run(argv, cwd="/")  # user pneu may not enter the checkout this runs from
        if check and r.returncode != 0:
            raise InstallError(f"{' '.join(argv)}: exit code {r.returncode}")

    def _write(self, path: Path, text: str, mode: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".pneu-new")
        tmp.write_text(text)
        os.chmod(tmp, mode)
        os.replace(tmp, path)

    def _copy_docs(self, docs: Path) -> None:
        docs.mkdir(parents=True, exist_ok=True)
        for name in DOCS:
            src = self.source / "docs" / name
            if src.exists():
                shutil.copyfile(src, docs / name)

    def _remove(self, path: Path) -> None:
        if path.exists() or path.is_symlink():
            path.unlink()

    def _remove_prefix(self, prefix: Path) -> None:
        if not prefix.exists():
            return
        # only a directory this script made: a venv or the staged docs/record
        if not ((prefix / "pyvenv.cfg").exists() or (prefix / "share" / "doc" / "pneu").exists()):
            raise InstallError(f"{prefix}: not a pneu installation (no pyvenv.cfg, no share/doc/pneu): left alone")
        shutil.rmtree(prefix)

    def _add_group(self) -> None:
        try:
            grp.getgrnam(GROUP)
        except KeyError:
            self._sh(["groupadd", "--system", GROUP])

    def _add_user(self) -> None:
        try:
            pwd.getpwnam(USER)
        except KeyError:
            self._sh(["useradd", "--system", "--gid", GROUP, "--home-dir", STATE_DIR, "--no-create-home",
                      "--shell", "/usr/sbin/nologin", USER])

    def _remove_account(self) -> None:
        try:
            pwd.getpwnam(USER)
            self._sh(["userdel", USER])
        except KeyError:
            pass
        try:
            grp.getgrnam(GROUP)
            self._sh(["groupdel", GROUP])
        except KeyError:
            pass

    def _make_cache_dir(self) -> None:
        pw = pwd.getpwnam(USER)
        for d in (Path(NUMBA_CACHE).parent, Path(NUMBA_CACHE)):
            d.mkdir(mode=0o750, exist_ok=True)
            os.chown(d, pw.pw_uid, pw.pw_gid)

    def _chown_config(self) -> None:
        gid = grp.getgrnam(GROUP).gr_gid
        conf = Path(self.config)
        os.chown(conf, 0, gid)
        os.chown(conf.parent, 0, gid)
        os.chmod(conf.parent, 0o750)

    def _write_record(self, path: Path | None = None) -> None:
        path = path or self.target(self.prefix) / RECORD
        self._write(path, "".join(f"{line}\n" for line in self.recorded), 0o644)

    # ------------------------------------------------------------------ driver
    def execute(self, steps: list[Step]) -> None:
        for k, step in enumerate(steps, start=1):
            if step.run is None:
                line = f"[{k}/{len(steps)}] staged, not run on this system: {step.what}"
                self.recorded.append(step.what)
            else:
                line = f"[{k}/{len(steps)}] {'would ' if self.dry_run else ''}{step.what}"
            print(line, flush=True)
            if step.run is not None and not self.dry_run:
                step.run()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Install pneu on the rig PC (see the module doc).")
    ap.add_argument("--uninstall", action="store_true", help="reverse an installation")
    ap.add_argument("--purge", action="store_true", help="with --uninstall: also remove the config and /var/lib/pneu")
    ap.add_argument("--dry-run", action="store_true", help="print every step, change nothing")
    ap.add_argument("--destdir", default=os.environ.get("DESTDIR", ""), help="stage under this root ($DESTDIR)")
    ap.add_argument("--prefix", default="/opt/pneu", help="the virtual environment (default /opt/pneu)")
    ap.add_argument("--config", default="/etc/pneu/rig.yaml", help="the rig configuration (default /etc/pneu/rig.yaml)")
    ap.add_argument("--python", default=sys.executable, help="the Python that builds the venv (default: this one)")
    ap.add_argument("--source", default=str(ROOT), help=argparse.SUPPRESS)
    ap.add_argument("--no-venv", action="store_true", help="skip creating the venv (tests)")
    args = ap.parse_args(argv)
    os.umask(0o022)  # the venv and the docs must be readable by user pneu whatever root's umask is
    try:
        inst = Installer(args)
        if inst.live and not args.dry_run and os.geteuid() != 0:
            raise InstallError("run as root (sudo make install-rig), or stage with DESTDIR=... / --dry-run")
        inst.execute(inst.uninstall_steps() if args.uninstall else inst.install_steps())
    except (InstallError, OSError) as exc:
        print(f"install-rig: error: {exc}", file=sys.stderr)
        return 2
    if not args.uninstall and inst.live and not args.dry_run:
        print(f"done. Next: {inst.prefix}/bin/pneuctl config check --config {inst.config}; "
              f"{inst.prefix}/bin/pneuctl hw probe; systemctl enable --now pneud")
    return 0


if __name__ == "__main__":
    sys.exit(main())
