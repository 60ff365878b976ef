# hydromodal — the two set-up commands: `make demo` and `make test`.
# Each creates the virtual environment and installs what it needs by itself.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
HM := $(VENV)/bin/hydromodal
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench clean chromium screenshots
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	$(HM) warmup
	touch $(STAMP)

# The main job on the simulated rig: validate the Table 2.3 plan, run it as an automatic
# modal test (0 kg and 450 kg), record to HDF5 and export CSV; then the automatic EMA of
# the simulated footbridge (report in demo-ema/report.md).
demo: $(STAMP)
	$(HM) plan check
	$(HM) modal run --out demo-run.h5 --overwrite
	$(HM) modal run --config 450kg --out demo-run-450kg.h5 --quiet --overwrite
	$(HM) export demo-run.h5 --csv
	$(HM) ema run --out demo-ema --overwrite

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks scripts

# Debian's Chromium drives the front-panel tests (Playwright uses it; no browser download)
chromium:
	@command -v chromium >/dev/null 2>&1 || { $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq chromium; }

test: $(STAMP) lint chromium
	$(PY) -m pytest -q

# the inner loop: everything but the tests marked slow (tests/conftest.py)
test-fast: $(STAMP) lint
	$(PY) -m pytest -q -m "not slow"

screenshots: $(STAMP) chromium
	$(PY) scripts/panel_screenshots.py docs

bench: $(STAMP)
	$(PY) benchmarks/bench_closed_loop.py
	$(PY) benchmarks/bench_tune.py
	$(PY) benchmarks/bench_ema.py --survey auto
	$(PY) benchmarks/bench_ema_suite.py --n 50 --jobs 2
	$(PY) benchmarks/bench_modal_id.py --n 50
	$(PY) benchmarks/bench_paced_loop.py --seconds 60
	$(PY) benchmarks/bench_recording.py

clean:
	rm -rf $(VENV) build dist src/*.egg-info
