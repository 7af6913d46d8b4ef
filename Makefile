VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: install test check demo bench lint reproduce clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	# torch first: the CPU wheel; the project's range is satisfied so no CUDA build is pulled.
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e '.[dev]'
	# the Rerun web viewer the pages serve (its Wasm and loader, the rerun-sdk version); without its
	# notebook dependencies (Jupyter, ipykernel), which the service never imports
	$(PIP) install -q --no-deps 'rerun-notebook==0.41.0'
	touch $(STAMP)

install: $(STAMP)
	@echo "installed into $(VENV): . $(VENV)/bin/activate, then beacon-lab up (README, quick start)"

# the whole suite (real processes, PostgreSQL, the browser, Slurm), in parallel processes:
# most long tests wait on other processes, so more workers than cores pays; worksteal lets an
# idle process take tests queued on a busy one (docs/testing.md)
TEST_WORKERS ?= 4
# one BLAS/OpenMP thread per test process: four processes of two spinning threads each on two
# cores thrash (a 2 s training test took minutes at load 30); the worker processes tests start
# run one thread too (BEACON_THREADS, set in tests/conftest.py)
test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist worksteal

# the fast loop: unit tests only (no real processes, no built-in maps, no PostgreSQL)
check: $(STAMP)
	PYTHONDONTWRITEBYTECODE= OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(PY) -m pytest -q -n 2 --dist worksteal -m "not slow and not postgres"

demo: $(STAMP)
	$(PY) examples/demo.py

bench: $(STAMP)
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

reproduce: $(STAMP)
	$(PY) benchmarks/reproduce.py --jobs 2
	$(PY) benchmarks/reproduce_figure.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) artifacts demo-out *.db
