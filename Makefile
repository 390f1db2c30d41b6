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

.PHONY: demo test test-slow bench setup petsc clean distclean help

help:
	@echo "make demo      run the default specimen (output/demo/)"
	@echo "make test      run the test suite (< 10 min)"
	@echo "make test-slow run the long convergence studies too"
	@echo "make bench     run benchmarks/newton_cost.py"
	@echo "make setup     only install (Debian packages, .venv, the package)"

demo: setup
	$(VENV)/bin/ncdtruss run -o output/demo

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

bench: setup
	$(PY) benchmarks/newton_cost.py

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
