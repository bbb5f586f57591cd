# Two commands a newcomer needs: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The demo installs only what the service needs; the tests' tools (pytest, playwright,
# ruff, mypy, hatchling) come with the first `make test`, `make lint` or `make wheel`.
TEST_STAMP := $(VENV)/.installed-test

.PHONY: demo test lint bench wheel clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(TEST_STAMP)

demo: $(STAMP)
	$(BIN)/bearing-screen demo --data-dir demo-data

# ruff, mypy ([tool.mypy] of pyproject.toml: strict on engine/), the whole suite on SQLite,
# then the service and concurrency tests again on a throwaway PostgreSQL server (tests/pg.py;
# skipped without PostgreSQL's binaries, a failure in CI), with the Dask worker killed under
# a job (the job table's rules on PostgreSQL too).
test: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q --durations=15
	$(BIN)/python -m pytest -q --durations=10 --postgres tests/app tests/concurrency \
		tests/cluster/test_cluster_jobs.py::test_a_killed_worker_is_one_attempt_and_the_job_ends_done

lint: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_sweep.py

# The wheel of the service (static/ and migrations/ inside it; tests/packaging installs one).
wheel: $(TEST_STAMP)
	$(BIN)/python -m pip wheel --quiet --no-deps --no-build-isolation -w dist .

clean:
	rm -rf $(VENV) demo-data test-artifacts dist
