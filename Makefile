# ncdtruss: everything a fresh Debian 12 machine needs, installed on demand.
#   make demo   - set up, then run one lambda = 0.5 specimen through the default cycle
#   make test   - set up, then run the test suite
#   make test-paraview - open a fresh series in Debian's ParaView and check it (tests/paraview/)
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

.PHONY: demo test test-slow test-paraview stress paper bench bench-quick bench-accuracy setup petsc clean distclean help

help:
	@echo "make demo      run the default specimen (output/demo/)"
	@echo "make test      run the test suite (< 10 min)"
	@echo "make test-slow run the long convergence studies too"
	@echo "make test-paraview  write a series of the demo (serially and on 2 MPI processes), open it in ParaView with every reader and check it (~2 min)"
	@echo "make stress    fuzz 2 x NCD_FUZZ_EXAMPLES (1000) random specimens, 1-3 hours here, and print the summary"
	@echo "make paper     regenerate the paper's Figs 5-8 and docs/results.md (200 specimens per lambda)"
	@echo "make bench     speed and scale benchmarks: profile, throughput, scaling to 10^6 particles (~1 h)"
	@echo "make bench-quick  the same on small sizes (a few minutes)"
	@echo "make bench-accuracy  run time against error for every scheme (benchmarks/work_precision.py)"
	@echo "make setup     only install (Debian packages, .venv, the package)"

demo: setup
	$(VENV)/bin/ncdtruss run -o output/demo --overwrite

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

# ParaView on a fresh series of the demo specimen (20 increments per branch: still with
# detachments, attachments and seam bonds): every reader at every state, the steps of
# docs/visualization.md, a screenshot in $(PV_DIR)/. Debian's ParaView renders only with an
# X display (--force-offscreen-rendering segfaults, pvbatch aborts), hence xvfb-run.
PV_DIR ?= output/paraview
test-paraview: setup
	@if ! command -v pvpython >/dev/null || ! command -v xvfb-run >/dev/null || ! command -v xauth >/dev/null; then \
	    echo "pvpython or xvfb-run missing: installing Debian's paraview xvfb xauth"; \
	    export DEBIAN_FRONTEND=noninteractive; \
	    apt-get update -qq && apt-get install -y -qq paraview xvfb xauth >/dev/null; \
	fi
	rm -rf $(PV_DIR)
	$(VENV)/bin/ncdtruss run --write vtu,xdmf --set load.increments=20 --no-progress -o $(PV_DIR)
	xvfb-run -a pvpython tests/paraview/check_series.py $(PV_DIR)
	@if command -v mpiexec >/dev/null; then \
	    rm -rf $(PV_DIR)_mpi; \
	    echo "the same on 2 MPI processes (strips: every state in pieces)"; \
	    OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 \
	        mpiexec -n 2 $(VENV)/bin/ncdtruss run --write vtu,xdmf --set load.increments=20 --no-progress \
	        -o $(PV_DIR)_mpi && xvfb-run -a pvpython tests/paraview/check_series.py --pieces $(PV_DIR)_mpi; \
	else echo "no mpiexec: the MPI series check is skipped"; fi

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
	$(PY) benchmarks/per_specimen.py --csv output/bench
	$(PY) benchmarks/newton_cost.py --csv output/bench/newton_cost
	$(PY) benchmarks/throughput.py --csv output/bench/throughput.csv
	$(PY) benchmarks/scaling.py --csv output/bench/scaling

bench-quick: setup
	$(PY) benchmarks/per_specimen.py --quick
	$(PY) benchmarks/newton_cost.py --quick
	$(PY) benchmarks/throughput.py --quick
	$(PY) benchmarks/scaling.py --quick

setup: $(STAMP)
	@$(MPL_TOOLKITS_FIX)

# The venv sees the system site-packages, and so runs their .pth files at start-up.
# Debian's python3-matplotlib (pulled in by python3-paraview, for instance) has one,
# matplotlib-3.6.3-nspkg.pth, that puts its own mpl_toolkits into sys.modules before any
# import; the venv's matplotlib then found Debian's mpl_toolkits.mplot3d, which does not
# import against it, and every `ncdtruss plot`/`render` warned "Unable to import Axes3D".
# The venv's site-packages are processed first: a .pth there imports the venv's own
# mpl_toolkits (a namespace package) before Debian's, which then only appends its
# directory behind the venv's. Written on every `make setup` if missing.
MPL_PTH = ncdtruss-mpl-toolkits.pth
MPL_TOOLKITS_FIX = sp=$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])'); \
	if [ ! -e "$$sp/$(MPL_PTH)" ]; then \
	    printf '%s\n' "\# Written by ncdtruss's make setup (see its Makefile): the venv's mpl_toolkits first, so" \
	        "\# that Debian's matplotlib-*-nspkg.pth (python3-matplotlib) does not shadow it." \
	        'import importlib.util; importlib.util.find_spec("mpl_toolkits") is None or __import__("mpl_toolkits")' \
	        > "$$sp/$(MPL_PTH)"; \
	    echo "matplotlib: $$sp/$(MPL_PTH) written (the venv's mpl_toolkits before Debian's)"; \
	fi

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
