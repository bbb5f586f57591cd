# Two commands a newcomer needs: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The demo installs only what the service needs, at the versions of the lock; the tests'
# tools (pytest, playwright, ruff, mypy, hatchling, uv) come with the first `make test`,
# `make lint` or `make wheel`, from the development lock (the same versions for the rest).
TEST_STAMP := $(VENV)/.installed-test
# The floor pass: a second venv with every direct dependency at the lowest version
# pyproject.toml allows (uv's lowest-direct resolution), for a chosen fast subset.
FLOOR_VENV := .venv-floor
FLOOR_STAMP := $(FLOOR_VENV)/.installed
# pytest-xdist: one worker per core of a 2-core CI machine; a file's tests stay together
# (module fixtures: a running service, a live server), handed out in collection order (the
# longest files first: tests/run_order.py) rather than xdist's most-tests-first, which left
# the single 2-minute fuzz test for last. WORKERS=0 runs in this process.
WORKERS ?= 2
XDIST := -n $(WORKERS) --dist loadfile --no-loadscope-reorder
# The floor pass's subset: the engine's kernels and signals, the service on SQLite
# (database, recordings, lots, reports), the demo, the guarded HTTP protocol's head limits
# (it subclasses uvicorn's httptools protocol), a page in a browser, the imports.
FLOOR_TESTS := tests/test_dependencies.py \
	tests/engine/test_compiled_kernel.py tests/engine/test_dynamics.py \
	tests/engine/test_signals.py tests/engine/test_screening.py \
	tests/app/core/test_db.py tests/app/recordings/test_formats.py \
	tests/app/lots/test_lots.py tests/app/reports/test_reports.py \
	tests/cli/test_acceptance.py \
	tests/reliability/test_hardening.py::test_oversized_request_headers_are_refused \
	tests/reliability/test_hardening.py::test_a_whole_head_over_16_kib_is_refused_and_one_under_it_taken \
	tests/reliability/test_hardening.py::test_bodies_on_a_kept_connection_are_not_counted_as_a_head \
	tests/browser/test_dashboard.py::test_login_required_and_lots_page_lists_the_lot
# The PostgreSQL pass: what differs by database. Every service and concurrency test, the
# database's faults (a backend killed, placed files removed only where no row refers to
# them), and the killed Dask worker under a job, less what touches no database (the parsers, the
# write path's retry rule) and the band variant of the service-equals-offline screening
# (its database path is its sibling's, test_service_verdicts_equal_offline_screen, which
# stays): the model's arithmetic is the same on both.
PG_TESTS := tests/app tests/concurrency \
	tests/reliability/test_db_faults.py tests/reliability/test_placed_files.py \
	tests/cluster/test_cluster_jobs.py::test_a_killed_worker_is_one_attempt_and_the_job_ends_done \
	--ignore=tests/app/recordings/test_formats.py --ignore=tests/app/recordings/test_write.py \
	--deselect=tests/app/lots/test_screening_service.py::test_model_band_measured_rms_service_equals_offline
# What a lock resolves for: every platform, the oldest Python pyproject.toml allows.
LOCK := $(BIN)/uv pip compile pyproject.toml --quiet --universal --python-version 3.11 \
	--generate-hashes --custom-compile-command "make lock"

.PHONY: demo test lint lock floor fuzz bench wheel clean

$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --require-hashes -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/python -m pip check || { echo "requirements.lock lacks what pyproject.toml asks: make lock"; exit 1; }
	touch $(STAMP)

$(TEST_STAMP): $(STAMP) requirements-dev.lock
	$(BIN)/python -m pip install --quiet --require-hashes -r requirements-dev.lock
	$(BIN)/python -m pip check || { echo "requirements-dev.lock lacks what pyproject.toml asks: make lock"; exit 1; }
	touch $(TEST_STAMP)

$(FLOOR_STAMP): $(TEST_STAMP)
	rm -rf $(FLOOR_VENV)
	$(BIN)/uv venv --quiet --no-python-downloads --python $(PYTHON) $(FLOOR_VENV)
	$(BIN)/uv pip install --quiet --python $(FLOOR_VENV)/bin/python --resolution lowest-direct \
		-e '.[test]'
	touch $(FLOOR_STAMP)

demo: $(STAMP)
	$(BIN)/bearing-screen demo --data-dir demo-data

# ruff, mypy ([tool.mypy] of pyproject.toml: strict on engine/), the whole suite on SQLite,
# then what differs by database again on a throwaway PostgreSQL server (PG_TESTS above;
# tests/pg.py; skipped without PostgreSQL's binaries, a failure in CI). Both with the locked
# versions (requirements-dev.lock): a run is reproducible, and the newest releases come in
# when `make lock` is run on purpose, then tested here. Last, the floor pass (`make floor`).
test: $(TEST_STAMP) $(FLOOR_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q $(XDIST) --durations=15
	$(BIN)/python -m pytest -q $(XDIST) --durations=10 --postgres $(PG_TESTS)
	$(MAKE) --no-print-directory floor

# The floor pass alone: the subset above with every direct dependency at its floor.
floor: $(FLOOR_STAMP)
	$(FLOOR_VENV)/bin/python -m tests.floors
	$(FLOOR_VENV)/bin/python -m pytest -q $(XDIST) -p no:cacheprovider $(FLOOR_TESTS)

# schemathesis against a live server on the demo database, every check, for FUZZ_SECONDS
# (600: the long run of docs/RELIABILITY.md; make test runs the same test for 60 s). Its
# configuration, with the rules a schema cannot state: tests/contract/schemathesis.toml.
FUZZ_SECONDS ?= 600
fuzz: $(TEST_STAMP)
	FUZZ_SECONDS=$(FUZZ_SECONDS) $(BIN)/python -m pytest -q -p no:xdist \
		tests/contract/test_fuzz.py

lint: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# Refresh the locks on purpose (the newest versions pyproject.toml allows), then run
# `make test` with them and commit both files: requirements.lock, what a deployment
# installs (the service and its extras pdf, postgres, cluster), and requirements-dev.lock,
# the same versions plus the tests' and developers' tools.
lock: $(TEST_STAMP)
	$(LOCK) --upgrade --extra pdf --extra postgres --extra cluster -o requirements.lock
	$(LOCK) --upgrade --extra test --group dev -c requirements.lock -o requirements-dev.lock

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_sweep.py

# The wheel of the service (static/ and migrations/ inside it; tests/packaging installs one).
wheel: $(TEST_STAMP)
	$(BIN)/python -m pip wheel --quiet --no-deps --no-build-isolation -w dist .

clean:
	rm -rf $(VENV) $(FLOOR_VENV) demo-data test-artifacts dist
