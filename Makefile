# The two entry points of the README: `make demo` (main job on a built-in track) and `make test`.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
export MUJOCO_GL ?= egl

.PHONY: setup demo test

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt scripts/install_render_deps.sh
	bash scripts/install_render_deps.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

demo: setup
	$(PY) scripts/reproduce.py --quick --out results/quick

test: setup
	$(PY) -m pytest -n 2 -q
