VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.installed

.PHONY: test demo bench lint reproduce clean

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

test: $(STAMP)
	$(PY) -m pytest -q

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
