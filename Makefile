# Every target sets itself up: a fresh machine needs only Python 3.11+ with venv.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test test-fast lint format demo bench bench-sweep bench-storage bench-suggest clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

## run: the therapist's console on http://127.0.0.1:8080 (opens the browser)
run: $(STAMP)
	$(PY) -m app serve

## demo: the whole method headless on the default scenario, printed as a table
demo: $(STAMP)
	$(PY) -m app demo

## test: lint, format check and the test suite
test: $(STAMP)
	$(PY) -m ruff check app tests bench
	$(PY) -m ruff format --check app tests bench
	$(PY) -m pytest

## test-fast: lint and the tests not marked slow (no crash, browser, fuzz, property or real-time console tests)
test-fast: $(STAMP)
	$(PY) -m ruff check app tests bench
	$(PY) -m ruff format --check app tests bench
	$(PY) -m pytest -m "not slow"

## bench: speed and size figures against the targets and the peers (installs the gmr peer),
##        then the sweep's figures (bench-sweep)
bench: $(STAMP)
	$(PY) -c 'import gmr' 2>/dev/null || $(PY) -m pip install --quiet -e '.[test,bench]'
	$(PY) bench/bench.py
	$(PY) bench/sweep_bench.py

## bench-sweep: sweep cases per second on 1 and 2 workers, and its overhead over a bare loop
bench-sweep: $(STAMP)
	$(PY) bench/sweep_bench.py

## bench-storage: a session grown to 300 recordings: one more run stored, opened, its memory, CSV export;
##                then the console on it (open, Play usable after a run, CSV download during runs)
bench-storage: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/storage_bench.py
	OPENBLAS_NUM_THREADS=1 $(PY) bench/console_storage_bench.py

## bench-suggest: Suggest gains latency (7 settings previewed, the pick), median and max of 10
bench-suggest: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/suggest_bench.py

lint: $(STAMP)
	$(PY) -m ruff check app tests bench

format: $(STAMP)
	$(PY) -m ruff format app tests bench
	$(PY) -m ruff check --fix app tests bench


clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
