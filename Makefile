# Two entry points: `make demo` (set up and run the main job) and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test setup clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pushvs reproduce-paper --out out/paper

test: $(STAMP)
	$(PY) -m pytest -n auto --dist loadgroup -q

clean:
	rm -rf $(VENV) build *.egg-info
