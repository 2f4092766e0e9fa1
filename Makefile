# Two set-up commands for a fresh machine: `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     := out

.PHONY: demo test bench soak clean venv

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

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
