# Every target sets itself up: a fresh machine needs only Python 3.11 with venv. The venv gets the
# exact, hash-checked versions of requirements/test.lock (CPython 3.11, x86_64 Linux), then the
# project itself without its dependencies; pyproject.toml keeps the ranges for other installs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
LOCK   := requirements/test.lock
UV     := uv==0.13.8

.PHONY: run test test-fast lint format demo bench bench-sweep bench-storage bench-suggest bench-batch bench-devices \
	bench-realtime lock \
	reference clean

# --no-build-isolation: the editable install builds with the lock's setuptools, nothing unhashed
$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml $(LOCK) | $(PY)
	$(PY) -m pip install --quiet --require-hashes -r $(LOCK)
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

## lock: requirements/test.lock anew, at the newest releases pyproject.toml's ranges allow, for
##       CPython 3.11 on x86_64 Linux (uv installed into the venv); then make test, commit if it passes
lock: | $(PY)
	$(PY) -m pip install --quiet '$(UV)'
	$(PY) -m uv pip compile pyproject.toml requirements/test.in --extra test --upgrade \
		--generate-hashes --python-version 3.11 --python-platform x86_64-unknown-linux-gnu \
		--custom-compile-command 'make lock' --quiet -o $(LOCK)
	$(MAKE) $(STAMP)

## reference: tests/data/default_session.json anew from this program (only after a change meant
##            to alter the default session's numbers: docs/testing.md)
reference: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) tests/default_session.py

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
	$(PY) -c 'import gmr' 2>/dev/null || \
		$(PY) -m pip install --quiet --no-build-isolation -e '.[bench]'  # adds gmr, keeps the lock's
	$(PY) bench/bench.py
	$(PY) bench/sweep_bench.py
	OPENBLAS_NUM_THREADS=1 $(PY) bench/batch_bench.py

## bench-sweep: sweep cases per second on 1 and 2 workers, and its overhead over a bare loop
bench-sweep: $(STAMP)
	$(PY) bench/sweep_bench.py

## bench-storage: a session grown to 300 recordings: one more run stored, opened, its memory, CSV export;
##                then the console on it (open, Play usable after a run, CSV download during runs)
bench-storage: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/storage_bench.py
	OPENBLAS_NUM_THREADS=1 $(PY) bench/console_storage_bench.py

## bench-batch: the batch simulator's step, Suggest's 441-setting map, the sweep on either engine
bench-batch: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/batch_bench.py

## bench-realtime: the loop's deadlines (lateness p50/p99/p99.9/max, periods > 5 ms late) during
##                 assisted runs while a learn, a save into a 300-recording session, a samples CSV
##                 download and 3 tabs run: the loop's process, then the old in-thread loop
bench-realtime: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/realtime_bench.py

## bench-suggest: Suggest gains latency (7 settings previewed, the pick), median and max of 10
bench-suggest: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/suggest_bench.py

## bench-devices: the watchdogs' reaction times and the link's latency over the emulator (docs/devices.md)
bench-devices: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) bench/devices.py

lint: $(STAMP)
	$(PY) -m ruff check app tests bench

format: $(STAMP)
	$(PY) -m ruff format app tests bench
	$(PY) -m ruff check --fix app tests bench


clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
