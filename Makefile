# drake_mpfc — set-up, tests, demo, benchmarks.
#
#   make test              set up .venv and the system packages, run pytest (the long
#                          studies marked slow are left to test-full; each has a reduced
#                          form that runs here)
#   make test-full         the same with the long studies (about 5 more minutes)
#   make demo DEMO=NAME    run one scenario, write metrics and figures to out/NAME
#   make bench             run every benchmarks/*.py script
#   make lint              ruff check
#   make docs              the HTML API reference from the docstrings, in docs/api/
#
# PYTEST_ARGS is passed to pytest, e.g. make test PYTEST_ARGS='-k timing -x'.

SHELL := /bin/bash
.DEFAULT_GOAL := test

VENV := .venv
PYTHON := $(VENV)/bin/python
STAMP := $(VENV)/.stamp
DEMO ?= robot_mpfc
FIGURES ?= car_mpfc robot_mpfc arm_cartesian ship_mpfc cstr_tracking vdv_feedforward ship_followability
PYTEST_ARGS ?=

# Prefix for apt-get when not running as root.
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
APT_GET := DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get

.PHONY: venv system-deps test test-full demo figures bench lint docs

venv: $(STAMP)

# The stamp records that the package and its extras are installed into .venv.
# An existing .venv (made by hand or by an earlier run) is reused; a missing one
# is created with Python 3.12, found on PATH or among pyenv's installed versions
# (a pyenv shim that is not selected fails `--version` and is skipped).
$(STAMP): pyproject.toml
	@set -e; \
	if [ ! -x "$(PYTHON)" ]; then \
	  py=""; \
	  if python3.12 --version >/dev/null 2>&1; then \
	    py=python3.12; \
	  else \
	    for cand in $(HOME)/.pyenv/versions/3.12*/bin/python3.12; do \
	      if [ -x "$$cand" ] && "$$cand" --version >/dev/null 2>&1; then py="$$cand"; fi; \
	    done; \
	  fi; \
	  if [ -z "$$py" ]; then \
	    echo "error: Python 3.12 not found (tried python3.12 on PATH and" \
	         "$(HOME)/.pyenv/versions/3.12*/bin/python3.12); install Python 3.12" >&2; \
	    exit 1; \
	  fi; \
	  echo "creating $(VENV) with $$py ($$("$$py" --version 2>&1))"; \
	  "$$py" -m venv "$(VENV)"; \
	fi; \
	if ! "$(PYTHON)" -c 'import sys; sys.exit(sys.version_info < (3, 12))'; then \
	  echo "error: $(VENV) runs $$("$(PYTHON)" --version 2>&1); drake_mpfc needs" \
	       "Python >= 3.12 (remove $(VENV) and run make venv again)" >&2; \
	  exit 1; \
	fi
	$(PYTHON) -m pip install -q -e '.[test,plot,dev,robots,docs,campaigns]'
	@touch $@

# Debian packages the tests use: graphviz's `dot` (diagram rendering, required)
# and chromium (browser tests, optional: those tests skip without it). A no-op
# when both are present; apt's progress output is discarded, its errors are not.
system-deps:
	@set -e; \
	need_dot=0; need_chromium=0; \
	command -v dot >/dev/null 2>&1 || need_dot=1; \
	command -v chromium >/dev/null 2>&1 || need_chromium=1; \
	if [ $$need_dot = 0 ] && [ $$need_chromium = 0 ]; then exit 0; fi; \
	$(APT_GET) update -qq >/dev/null || echo "warning: apt-get update failed" >&2; \
	if [ $$need_dot = 1 ]; then \
	  if ! $(APT_GET) install -y -qq graphviz >/dev/null || ! command -v dot >/dev/null 2>&1; then \
	    echo "error: could not install graphviz (needed for \`dot\`)" >&2; exit 1; \
	  fi; \
	fi; \
	if [ $$need_chromium = 1 ]; then \
	  $(APT_GET) install -y -qq chromium >/dev/null || true; \
	  command -v chromium >/dev/null 2>&1 || \
	    echo "warning: chromium could not be installed; browser tests will be skipped" >&2; \
	fi

test: venv system-deps
	$(PYTHON) -m pytest -q -m 'not slow' $(PYTEST_ARGS)

test-full: venv system-deps
	$(PYTHON) -m pytest -q $(PYTEST_ARGS)

demo: venv system-deps
	$(PYTHON) -m drake_mpfc run $(DEMO) --out out/$(DEMO)

# The figures shown in README.md, regenerated from the scenarios' closed loops.
figures: venv system-deps
	@set -e; for name in $(FIGURES); do \
	  echo "== $$name"; \
	  $(PYTHON) -m drake_mpfc figures $$name --out docs/figures/$$name; \
	done

# The extra bench (the clarabel package, to time Clarabel's phases outside Drake) only here.
bench: venv
	$(PYTHON) -m pip install -q -e '.[bench]'
	@set -e; found=0; \
	for script in benchmarks/*.py; do \
	  [ -e "$$script" ] || continue; \
	  found=1; \
	  echo "== $$script"; \
	  $(PYTHON) "$$script"; \
	done; \
	[ $$found = 1 ] || echo "no benchmarks/*.py scripts"

# pdoc, one page per layer; fails on a pdoc warning or a broken cross-reference.
docs: venv
	$(PYTHON) docs/build_api.py --out docs/api

lint: venv
	$(PYTHON) -m ruff check .
