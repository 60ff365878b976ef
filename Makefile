# hydromodal — the two set-up commands: `make demo` and `make test`.
# Each creates the virtual environment and installs what it needs by itself.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
HM := $(VENV)/bin/hydromodal
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(HM) model
	$(HM) simulate step --amplitude 10 --kp 8 --plot demo-step.png
	$(HM) simulate sine --frequency 2 --amplitude 31.66 --kp 8 --plot demo-sine.png

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

test: $(STAMP) lint
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/bench_closed_loop.py

clean:
	rm -rf $(VENV) build dist src/*.egg-info
