# Two commands on a fresh machine: `make demo` and `make test` (`make test-fast` while you work).
SHELL := /bin/bash
PY := .venv/bin/python
PIP := .venv/bin/pip
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

APT_PKGS := libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri libosmesa6

.PHONY: setup demo test test-fast lint format clean

setup: .stamp-apt .stamp-venv

# Debian packages for headless rendering (EGL, OSMesa fallback). Skipped when already present.
.stamp-apt:
	@if dpkg -s $(APT_PKGS) >/dev/null 2>&1; then echo "apt: rendering packages present"; \
	else SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(APT_PKGS); fi
	@touch $@

# torch is pinned to the CPU wheel on this machine's disk; a bare `torch` pulls a multi-GB CUDA build.
.stamp-venv: pyproject.toml
	@test -x $(PY) || python3 -m venv .venv
	$(PIP) install -q --upgrade pip
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e '.[dev]'
	@touch $@

# The main job: simulate a new occluded in-hand reorientation episode, track it with the shipped V-only and
# KineFuse checkpoints, print the error table, write a side-by-side video, an error plot and a Rerun recording.
DEMO_OUT ?= out/demo
demo: setup
	.venv/bin/kinefuse demo --out $(DEMO_OUT)

test: setup
	.venv/bin/ruff check src tests
	.venv/bin/ruff format --check src tests
	.venv/bin/lint-imports
	@.venv/bin/pytest || { rc=$$?; if [ $$rc -eq 5 ]; then echo 'pytest: no tests collected'; else exit $$rc; fi; }

# The unit tests, under a minute: everything but the tests marked slow (@pytest.mark.slow: those that simulate,
# train, track or render a lot, ~1 s and more each), plus ruff check. `make test` above is the full gate.
test-fast: setup
	.venv/bin/ruff check src tests
	@.venv/bin/pytest -m "not slow" || { rc=$$?; if [ $$rc -eq 5 ]; then echo 'pytest: no tests collected'; else exit $$rc; fi; }

lint: setup
	.venv/bin/ruff check src tests && .venv/bin/ruff format --check src tests && .venv/bin/lint-imports

format: setup
	.venv/bin/ruff format src tests && .venv/bin/ruff check --fix src tests

clean:
	rm -rf .venv .stamp-* build *.egg-info src/*.egg-info .pytest_cache .ruff_cache
