# Two set-up commands for a fresh machine: `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     := out

.PHONY: demo test bench soak clean venv install-rig uninstall-rig

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,bench]'
	$(BIN)/pneuctl warm
	touch $(STAMP)

venv: $(STAMP)

# The main job: plan a sample object and print it on the simulated rig, with a report and plots.
demo: $(STAMP)
	$(BIN)/pneuctl warm --quiet
	$(BIN)/python tools/demo.py --out $(OUT)/demo

test: $(STAMP)
	$(BIN)/pneuctl warm --quiet
	$(BIN)/python -m pytest -q -p no:cacheprovider tests

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

soak: $(STAMP)
	$(BIN)/python bench/soak.py

# The rig PC: `sudo make install-rig` (pneu in its own venv at PREFIX, the pneu user, /etc/pneu/rig.yaml,
# the systemd unit, the udev rule, the comedi blacklist; docs/bring-up.md "Installation").
# DESTDIR=/tmp/root stages it without touching the system; INSTALL_RIG_FLAGS=--dry-run prints the steps.
# Uses the system python3, not .venv: the rig PC needs no development checkout environment.
PREFIX  ?= /opt/pneu
RIG_CONFIG ?= /etc/pneu/rig.yaml
install-rig:
	$(PY) tools/install_rig.py --prefix "$(PREFIX)" --config "$(RIG_CONFIG)" --destdir "$(DESTDIR)" $(INSTALL_RIG_FLAGS)

uninstall-rig:
	$(PY) tools/install_rig.py --uninstall --prefix "$(PREFIX)" --config "$(RIG_CONFIG)" --destdir "$(DESTDIR)" $(INSTALL_RIG_FLAGS)

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
