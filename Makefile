# Fresh-machine set-up (Debian 12, as root) and the two main commands.
#   make setup  apt packages + project venv   make demo  the main job   make test  all tests
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
APT_PACKAGES := python3-dolfinx python3-petsc4py python3-slepc4py python3-mpi4py \
	python3-meshio python3-h5py python3-scipy python3-numpy python3-matplotlib python3-numba \
	python3-venv python3-dev
export SETUPTOOLS_USE_DISTUTILS := stdlib
export PYVISTA_OFF_SCREEN := true
export MPLBACKEND := Agg

.PHONY: setup demo lint test test-fast bench clean
setup: $(VENV)/.stamp

$(VENV)/.stamp: requirements.txt constraints.txt
	@if ! /usr/bin/python3 -c "import dolfinx, petsc4py, slepc4py, mpi4py, meshio, h5py, matplotlib, numba" 2>/dev/null; then \
	  echo "installing Debian packages: $(APT_PACKAGES)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(APT_PACKAGES); \
	fi
	/usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -r requirements.txt
	$(PY) -c "import dolfinx, numpy, pyvista; assert numpy.__version__.startswith('1.24'), numpy.__version__"
	touch $@

demo: setup
	$(PY) -m solver.case steady_coiling

lint: setup
	$(VENV)/bin/ruff check .

test: setup lint
	$(PY) -m pytest -q tests

test-fast: setup
	$(PY) -m pytest -q -m "not slow" tests

bench: setup
	$(PY) bench/bench_steady.py
	$(PY) bench/bench_gm.py

clean:
	rm -rf out $(VENV) .pytest_cache
