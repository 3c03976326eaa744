# Two commands do everything on a fresh machine (Python 3.11, root):
#   make run    set up if needed, then run the workflow on config/config.yaml
#   make test   set up if needed, then run the test suite
# Set-up is idempotent: a second call checks a stamp and installs nothing.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.indoornav-installed
CORES  ?= 2
# The suite on two pytest-xdist workers; tests/conftest.py keeps each file (and the tiny
# reference run) on one worker. PYTEST_ARGS='-n 0' runs it in one process.
PYTEST_ARGS ?= -n 2 --dist loadgroup

.PHONY: run test setup system-deps lint lock clean-results

run: setup
	$(BIN)/snakemake --cores $(CORES) --profile workflow/profiles/default

test: setup
	$(BIN)/python -m pytest -ra $(PYTEST_ARGS)

lint: setup
	$(BIN)/ruff check .
	$(BIN)/snakemake --lint
	$(BIN)/snakefmt --check Snakefile workflow/rules

# Rewrite constraints.txt from the venv (after an upgrade that the tests passed with).
lock:
	{ sed -n '1,/^[^#]/{/^#/p}' constraints.txt; $(BIN)/python -m pip freeze --exclude-editable \
	  | sed -E 's/^torch==([0-9.]+)\+cpu$$/torch==\1/'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

setup: system-deps $(STAMP)

# open3d links libusb-1.0; install it through apt only when the loader cannot find it.
# The browser test of `indoornav serve` (tests/test_serve.py) drives Debian's headless
# Chromium through its chromedriver; installed only when either is missing.
system-deps:
	@ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || { \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; }
	@command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1 || { \
	  echo "installing chromium and chromium-driver (browser test of indoornav serve)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver; }

# pyproject.toml has compatible ranges; constraints.txt the exact versions installed here.
$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch is pinned (CPU build from the local wheel); plain `torch` would pull CUDA.
	$(BIN)/python -m pip install -q -c constraints.txt 'torch==2.13.0'
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test]'
	@touch $(STAMP)

clean-results:
	rm -rf results logs benchmarks .snakemake
