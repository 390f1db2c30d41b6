# ncdtruss: everything a fresh Debian 12 machine needs, installed on demand.
#   make demo   - set up, then run one lambda = 0.5 specimen through the default cycle
#   make test   - set up, then run the test suite
# Every target is idempotent: a second call only checks and goes straight to work.

SHELL      := /bin/bash
PY_SYS     := /usr/bin/python3
VENV       := .venv
PY         := $(VENV)/bin/python
STAMP      := $(VENV)/.ncdtruss-installed
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export OMPI_ALLOW_RUN_AS_ROOT ?= 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM ?= 1
export OMPI_MCA_rmaps_base_oversubscribe ?= 1

.PHONY: demo test test-slow stress paper bench bench-quick bench-accuracy setup petsc clean distclean help

help:
	@echo "make demo      run the default specimen (output/demo/)"
	@echo "make test      run the test suite (< 10 min)"
	@echo "make test-slow run the long convergence studies too"
	@echo "make stress    fuzz 2 x NCD_FUZZ_EXAMPLES (1000) random specimens, 1-3 hours here, and print the summary"
	@echo "make paper     regenerate the paper's Figs 5-8 and docs/results.md (200 specimens per lambda)"
	@echo "make bench     speed and scale benchmarks: profile, throughput, scaling to 10^6 particles (~1 h)"
	@echo "make bench-quick  the same on small sizes (a few minutes)"
	@echo "make bench-accuracy  run time against error for every scheme (benchmarks/work_precision.py)"
	@echo "make setup     only install (Debian packages, .venv, the package)"

demo: setup
	$(VENV)/bin/ncdtruss run -o output/demo

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

paper: setup
	$(VENV)/bin/ncdtruss paper --jobs 2 --docs -o output/paper

# Two fuzz processes with different seeds (one per core), NCD_FUZZ_EXAMPLES each.
NCD_FUZZ_EXAMPLES ?= 1000
stress: setup
	@mkdir -p output/stress && rm -f output/stress/fuzz-*.jsonl
	@for s in 1 2; do \
	    NCD_FUZZ_PROFILE=stress NCD_FUZZ_EXAMPLES=$(NCD_FUZZ_EXAMPLES) NCD_FUZZ_LOG=output/stress/fuzz-$$s.jsonl \
	    $(PY) -m pytest -q -p no:cacheprovider tests/test_fuzz.py --hypothesis-seed=$$s \
	        > output/stress/pytest-$$s.log 2>&1 & \
	done; fail=0; for j in $$(jobs -p); do wait $$j || fail=1; done; \
	tail -n 3 output/stress/pytest-*.log; \
	$(PY) benchmarks/stress_summary.py output/stress/fuzz-*.jsonl | tee output/stress/summary.txt; \
	exit $$fail

bench-accuracy: setup
	$(PY) benchmarks/work_precision.py -o output/bench

# speed and scale (issue 7): per-phase profile and floor ratio (10^2, 10^4, 10^6 particles),
# ensemble throughput (serial, --jobs 2, mpiexec -n 2), scaling 10^3..10^6 particles with
# solver configurations and strong scaling on 1 and 2 ranks; tables in output/bench/
bench: setup
	@mkdir -p output/bench
	$(PY) benchmarks/newton_cost.py --csv output/bench/newton_cost
	$(PY) benchmarks/throughput.py --csv output/bench/throughput.csv
	$(PY) benchmarks/scaling.py --csv output/bench/scaling

bench-quick: setup
	$(PY) benchmarks/newton_cost.py --quick
	$(PY) benchmarks/throughput.py --quick
	$(PY) benchmarks/scaling.py --quick

setup: $(STAMP)

# petsc4py: use whatever the system Python can already import (Debian's, a
# pip or conda build on the path); otherwise install Debian's packages.
petsc:
	@if $(PY_SYS) ncdtruss/_petsc.py 2>/dev/null; then \
	    echo "petsc4py: found"; \
	else \
	    echo "petsc4py: not importable, installing Debian's python3-petsc4py python3-mpi4py"; \
	    export DEBIAN_FRONTEND=noninteractive; \
	    apt-get update -qq && apt-get install -y -qq python3-petsc4py python3-mpi4py python3-venv >/dev/null; \
	fi
	@$(PY_SYS) -c "import ensurepip" 2>/dev/null || (export DEBIAN_FRONTEND=noninteractive; apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null)

$(VENV)/bin/python: | petsc
	$(PY_SYS) -m venv --system-site-packages $(VENV)

# Reinstall only when the package metadata changes; the install is editable.
$(STAMP): pyproject.toml | $(VENV)/bin/python
	@$(MAKE) --no-print-directory petsc
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[all]'
	$(PY) -c "import ncdtruss; ncdtruss.check_environment()"
	@touch $(STAMP)

clean:
	rm -rf output/*/ .pytest_cache build *.egg-info

distclean: clean
	rm -rf $(VENV)
