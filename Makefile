# Two entry points: `make demo` (set up and run the main job) and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test lint setup clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@# An environment made with mujoco 3.x: pip's upgrade to mujoco 4 (a meta-package over mujoco-core)
	@# removes files that mujoco-core had just installed; reinstalling mujoco-core at the pinned version repairs it.
	$(PY) -c "import mujoco" 2>/dev/null || $(PY) -m pip install -q --force-reinstall --no-deps \
	  "mujoco-core==$$($(PY) -c 'import importlib.metadata as m; print(m.version("mujoco"))')"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pushvs reproduce-paper --out out/paper

test: lint $(STAMP)
	$(PY) -m pytest -n auto --dist loadgroup -q

# lint and format check (ruff) and types (mypy) on the package: settings in pyproject.toml
lint: $(STAMP)
	$(PY) -m ruff check pushvs_jax
	$(PY) -m ruff format --check pushvs_jax
	$(PY) -m mypy

clean:
	rm -rf $(VENV) build *.egg-info
