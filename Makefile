# Fresh-machine set-up (Debian 12 or 13, as root) and the main commands.
#   make setup  apt packages + project venv   make demo  the main job   make test  all tests
#   make test-debian12 / test-debian13  the same in a bare Debian root made by debootstrap
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python

# The Debian release (12 bookworm: dolfinx 0.5.2; 13 trixie: dolfinx 0.9). Override with
# `make DEBIAN_RELEASE=13 ...` on a derivative whose os-release says otherwise.
DEBIAN_RELEASE ?= $(shell . /etc/os-release 2>/dev/null; \
	case "$$VERSION_CODENAME" in (bookworm) echo 12;; (trixie) echo 13;; (*) echo "$${VERSION_ID%%.*}";; esac)

# What a bare machine lacks besides the FEniCSx stack: certificates for pip, git, make,
# venv, the C compiler and Python headers for the FFCx JIT (setuptools: cffi's build on
# Python >= 3.12).
APT_BASE := ca-certificates git make gcc python3-venv python3-dev python3-setuptools
APT_FEM  := python3-dolfinx python3-petsc4py python3-slepc4py python3-mpi4py python3-meshio \
	python3-h5py python3-scipy python3-numpy python3-matplotlib python3-numba
# Debian 12: pyvista's VTK wheel (PyPI) renders off-screen through EGL or OSMesa, loaded at
# run time; a bare system has neither (VTK then crashes: "libOSMesa not found").
# Debian 13: Debian's own VTK 9.3 renders only through an X server: Xvfb provides one.
APT_12 := $(APT_BASE) $(APT_FEM) libosmesa6
APT_13 := $(APT_BASE) $(APT_FEM) python3-pyvista python3-pytest python3-tqdm xvfb xauth
APT_PACKAGES = $(APT_$(DEBIAN_RELEASE))

ifeq ($(DEBIAN_RELEASE),12)
# stdlib distutils keeps cffi's JIT builds quiet; Python 3.13 (Debian 13) has no distutils
export SETUPTOOLS_USE_DISTUTILS := stdlib
endif
ifeq ($(DEBIAN_RELEASE),13)
# no display: run under a private Xvfb that xvfb-run starts and stops (no abstract socket:
# an Xvfb of another root on the same display number must not be reached by mistake)
HEADLESS := $(if $(DISPLAY),,xvfb-run -a -s "-nolisten local -screen 0 1280x1024x24")
endif
export PYVISTA_OFF_SCREEN := true
export MPLBACKEND := Agg

.PHONY: setup demo lint test test-fast bench clean test-debian12 test-debian13
setup: $(VENV)/.stamp

$(VENV)/.stamp: requirements/common.txt requirements/debian$(DEBIAN_RELEASE).txt constraints/debian$(DEBIAN_RELEASE).txt
	@if [ -z "$(APT_PACKAGES)" ]; then \
	  echo "make setup: supported are Debian 12 and 13, this is '$(DEBIAN_RELEASE)' (set DEBIAN_RELEASE=12 or 13)" >&2; exit 2; fi
	@missing=$$(for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q '^install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian $(DEBIAN_RELEASE) packages:" $$missing; \
	  if [ "$$(id -u)" != 0 ]; then echo "make setup: apt-get needs root; missing:" $$missing >&2; exit 2; fi; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	fi
	/usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints/debian$(DEBIAN_RELEASE).txt \
	  -r requirements/debian$(DEBIAN_RELEASE).txt
	@# numpy and scipy must be the distribution's (the ones petsc4py was built against)
	$(PY) -c "import dolfinx, numpy, scipy, pyvista, petsc4py.PETSc; \
	  bad = [m.__name__ for m in (numpy, scipy) if not m.__file__.startswith('/usr/lib/python3/')]; \
	  assert not bad, f'{bad} not from Debian: {numpy.__file__}'; \
	  print('dolfinx', dolfinx.__version__, 'numpy', numpy.__version__, 'pyvista', pyvista.__version__)"
	touch $@

demo: setup
	$(HEADLESS) $(PY) -m solver.case steady_coiling

lint: setup
	$(VENV)/bin/ruff check .

# PYTEST_ARGS: what pytest runs (default: the whole suite), e.g.
#   make test PYTEST_ARGS='tests/test_parallel.py -k mpirun'
PYTEST_ARGS ?= tests
test: setup lint
	$(HEADLESS) $(PY) -m pytest -q $(PYTEST_ARGS)

test-fast: setup
	$(HEADLESS) $(PY) -m pytest -q -m "not slow" tests

bench: setup
	$(PY) bench/bench_steady.py
	$(PY) bench/bench_gm.py

# A bare Debian root (debootstrap, cached base only), the project cloned into it from this
# checkout's HEAD, then `make demo` and `make test` inside; see .ci/root-test.
test-debian12:
	.ci/root-test bookworm

test-debian13:
	.ci/root-test trixie

clean:
	rm -rf out $(VENV) .pytest_cache
