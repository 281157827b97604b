# ltlfbt: set-up and everyday targets.
#
#   make setup   system packages + .venv with '.[all]': every extra (quick when done)
#   make test    run the test suite (PYTEST_ARGS='-k foo -x' passes through)
#   make demo    run `ltlfbt demo`
#   make bench   run the benchmarks (python -m bench)
#   make chaos   the long fault, fuzz and network runs: pytest -m chaos (LTLFBT_CHAOS=1,
#                10^5 fuzz inputs) and the fault matrix of experiments/chaos.py
#                (each fault 3 times; the table for docs/reliability.md in runs/chaos/)
#   make clean   remove .venv and caches
#
# `setup` is keyed on the contents of pyproject.toml, deploy/install-system.sh,
# deploy/constraints.txt (the torch pin) and the peer pins below: the stamp
# .venv/.setup-<hash> says that setup ran for exactly those; change any and the
# next `make` redoes setup (pip then only installs what changed).

SHELL       := /bin/bash
PYTHON      ?= python3
VENV        := .venv
VENV_PY     := $(VENV)/bin/python
SYSTEM_SH   := deploy/install-system.sh
# The torch pin (the CPU build mani-skill pulls in) lives here, not in pyproject.toml.
CONSTRAINTS := deploy/constraints.txt
# The LTLf peer flloat 0.3.0 declares the abandoned `lark-parser`, whose `lark`
# module overwrites lark 1.x, yet runs on lark 1.x: it goes in with --no-deps after
# the bench extra has brought its real dependencies (sympy, pythomata).
PEERS_NODEPS ?= flloat==0.3.0
SETUP_KEY   := $(shell { cat pyproject.toml $(SYSTEM_SH) $(CONSTRAINTS); echo '$(PEERS_NODEPS)'; } 2>/dev/null | sha256sum | cut -c1-16)
STAMP       := $(VENV)/.setup-$(SETUP_KEY)
PYTEST_ARGS ?=

.PHONY: setup test demo bench chaos clean

setup: $(STAMP)

$(STAMP): pyproject.toml $(SYSTEM_SH) $(CONSTRAINTS)
	@echo "==> installing system packages"
	@bash $(SYSTEM_SH)
	@echo "==> creating virtual environment $(VENV)"
	@$(VENV_PY) -c 'import sys' 2>/dev/null || { rm -rf $(VENV) && $(PYTHON) -m venv $(VENV); }
	@echo "==> upgrading pip"
	@$(VENV_PY) -m pip install -q --upgrade pip
	@echo "==> installing torch ($(CONSTRAINTS): the CPU build on this machine's disk, before mani-skill asks for torch)"
	@$(VENV_PY) -m pip install -q -c $(CONSTRAINTS) torch
	@echo "==> installing ltlfbt[all] (editable: core, sim, stack, experiments, bench, dev)"
	@$(VENV_PY) -m pip install -q -c $(CONSTRAINTS) -e '.[all]'
	@echo "==> installing benchmark peer $(PEERS_NODEPS) (--no-deps)"
	@$(VENV_PY) -m pip install -q --no-deps $(PEERS_NODEPS)
	@# Safety net: if anything still pulled lark-parser, drop it and restore lark.
	@if $(VENV_PY) -m pip show lark-parser >/dev/null 2>&1; then \
	  echo "==> removing lark-parser (it overwrites lark>=1)"; \
	  v=$$($(VENV_PY) -c 'import importlib.metadata as m; print(m.version("lark"))') && \
	  $(VENV_PY) -m pip uninstall -q -y lark-parser && \
	  $(VENV_PY) -m pip install -q --no-deps --force-reinstall "lark==$$v"; \
	fi
	@# One OpenCV: sapien requires opencv-python, the sim extra names the same wheel; a venv
	@# made before that also holds opencv-python-headless, whose cv2/ overlaps: removing it
	@# deletes shared files, so opencv-python is reinstalled over them.
	@if $(VENV_PY) -m pip show opencv-python-headless >/dev/null 2>&1; then \
	  echo "==> removing opencv-python-headless (sapien's opencv-python provides cv2)"; \
	  v=$$($(VENV_PY) -c 'import importlib.metadata as m; print(m.version("opencv-python"))') && \
	  $(VENV_PY) -m pip uninstall -q -y opencv-python-headless && \
	  $(VENV_PY) -m pip install -q --no-deps --force-reinstall "opencv-python==$$v"; \
	fi
	@rm -f $(VENV)/.setup-*
	@touch $@
	@echo "==> setup done"

test: setup
	@echo "==> running tests"
	@$(VENV_PY) -m pytest tests $(PYTEST_ARGS); rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "error: pytest collected no tests" >&2; exit 1; fi; \
	  exit $$rc

demo: setup
	@echo "==> the key-door mission: compiled, drawn, and its tree fuzzed for soundness"
	@$(VENV)/bin/ltlfbt demo --episodes 3000
	@echo "==> the key-door mission on the distributed stack (router, sim, perception, planner,"
	@echo "    ticker: separate processes over Zenoh, on the sim clock at real time), with the door"
	@echo "    moved 2 sim seconds into the key task"
	@if [ -t 1 ]; then live=--watch; else live=--wait; fi; \
	  deploy/up missions/keydoor.toml --disturb key:move-door --delay 2 --speed 1 $$live

chaos: setup
	@echo "==> long fault, fuzz and network tests (LTLFBT_CHAOS=1)"
	@LTLFBT_CHAOS=1 $(VENV_PY) -m pytest tests -m chaos $(PYTEST_ARGS)
	@echo "==> parser and mission-loader fuzzing, 25 000 inputs per test (10^5 in all)"
	@LTLFBT_FUZZ_EXAMPLES=25000 $(VENV_PY) -m pytest tests/test_bad_input.py $(PYTEST_ARGS)
	@echo "==> fault matrix on the stack under supervisord (runs/chaos/table.md)"
	@$(VENV_PY) -m experiments.chaos --out runs/chaos --repeat 3

bench: setup
	@echo "==> running benchmarks"
	@$(VENV_PY) -m bench

clean:
	@echo "==> removing $(VENV) and caches"
	rm -rf $(VENV) .pytest_cache .hypothesis build dist *.egg-info
	find . -path ./.git -prune -o -type d -name __pycache__ -prune -exec rm -rf {} +
