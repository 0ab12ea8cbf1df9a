# nanoflie: the README's two commands, `make fly` and `make test`, on a fresh machine.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
SCENARIO ?= hover_vislam
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: fly test check lint bench regress clean system-deps

# Debian packages for offscreen rendering through EGL on Mesa (CPU). Installed only if missing.
system-deps:
	@if ! ldconfig -p | grep -q 'libEGL.so.1' || ! ldconfig -p | grep -q 'libEGL_mesa'; then \
	  echo "installing Mesa EGL (libegl1 libegl-mesa0 libgl1-mesa-dri)"; \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libglx-mesa0 >/dev/null; \
	  else sudo apt-get update -qq && sudo apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libglx-mesa0 >/dev/null; fi; \
	fi

$(VENV)/.installed: pyproject.toml | system-deps
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $@

fly: $(VENV)/.installed
	$(VENV)/bin/nanoflie fly $(SCENARIO)
	@echo "results: runs/$(SCENARIO)-0/ (metrics.json, ground_truth.tum, estimate.tum, *.png)"

# The test-only extras: Ray (the sweep's cluster backend test) and playwright with the system's
# Chromium (the report's browser test). Best effort: without them those two tests skip.
$(VENV)/.test-extras: $(VENV)/.installed
	$(PY) -m pip install -q -e ".[dev,ray,browser,accel]" || echo "ray/playwright/jax not installed: their tests will skip"
	@if ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null; then \
	  echo "installing chromium for the report's browser test"; \
	  if [ "$$(id -u)" = 0 ]; then (apt-get update -qq && apt-get install -y -qq chromium) >/dev/null 2>&1; \
	  else (sudo apt-get update -qq && sudo apt-get install -y -qq chromium) >/dev/null 2>&1; fi \
	  || echo "chromium not installed: the browser test will skip"; \
	fi
	touch $@

test: $(VENV)/.test-extras lint
	$(VENV)/bin/pytest -q -p no:cacheprovider
	$(VENV)/bin/nanoflie regress

regress: $(VENV)/.installed
	$(VENV)/bin/nanoflie regress

# The one-minute loop: lint, the ports' type check and the unit tier.
check: lint
	$(VENV)/bin/pytest -q -p no:cacheprovider -m unit

# mypy checks the loop's parts against the ports (tests/typing/check_ports.py) and the ports.
lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy --follow-imports=silent tests/typing/check_ports.py nanoflie/core/ports.py nanoflie/flight/loop.py

bench: $(VENV)/.installed
	$(VENV)/bin/nanoflie bench all --json runs/bench.json

clean:
	rm -rf runs .pytest_cache
