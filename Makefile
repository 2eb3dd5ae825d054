# The documented entry points. `make test` and `make bench` set everything up on a fresh
# machine: .venv is (re)created when missing or older than pyproject.toml, and the package is
# (re)installed in editable mode when any source file changed.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
SUITE  ?= default
SOURCES := $(shell find dispbench harness methods datasets -name '*.py' -o -name '*.cpp' -o -name '*.hpp' -o -name '*.cmake') \
           CMakeLists.txt pyproject.toml

.PHONY: setup test test-slow lint bench figures clean

setup: $(VENV)/.installed

$(VENV)/.created: pyproject.toml
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "scikit-build-core>=0.10" "nanobind>=2.4" cmake ninja
	touch $@

# The native Embree methods (embree, embreegrid, embreesubdiv) need the system Embree 3 with
# its headers (Debian/Ubuntu: libembree-dev). Installed here, quietly, when we are root with
# apt-get; otherwise the one command is printed and the build skips those three methods (they
# are then listed as unavailable). Installing it later rebuilds (its include folder is new).
EMBREE_HEADER  := /usr/include/embree3/rtcore.h
EMBREE_INSTALL := apt-get install -y libembree-dev
EMBREE_DIR     := $(wildcard /usr/include/embree3)

$(VENV)/.installed: $(VENV)/.created $(SOURCES) Makefile $(EMBREE_DIR)
	@if [ ! -f $(EMBREE_HEADER) ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get > /dev/null; then \
	    echo "installing the system Embree 3 ($(EMBREE_INSTALL))"; \
	    { apt-get install -y -qq libembree-dev || { apt-get update -qq && \
	      apt-get install -y -qq libembree-dev; }; } > /dev/null 2>&1 || \
	      echo "note: could not install libembree-dev: embree, embreegrid and embreesubdiv will be unavailable"; \
	  else \
	    echo "note: embree, embreegrid and embreesubdiv need the system Embree 3: run 'sudo $(EMBREE_INSTALL)', then 'make setup'"; \
	  fi; \
	fi
	$(BIN)/python -m pip install -q --no-build-isolation -e ".[test,dask]"
	touch $@

# Test workers (pytest-xdist): the suite is CPU-bound and the reference machine has 2 cores;
# a test file's tests stay on one worker (its module fixtures are built once).
TEST_WORKERS ?= 2

test: lint
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# The tests marked slow (CI runs them after `make test`).
test-slow: setup
	$(BIN)/python -m pytest -q -m slow

lint: setup
	$(BIN)/ruff check dispbench harness methods datasets tests
	$(BIN)/lint-imports

bench: setup
	$(BIN)/dispbench bench --suite $(SUITE)

figures: setup
	$(BIN)/dispbench figures

clean:
	rm -rf build dist $(VENV) .pytest_cache
