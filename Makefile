PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test fuzz lint bench bench-peers screenshots clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	# compile the numba kernels into numba's cache now, so that no first run pays for it
	PLANECAL_KERNEL=auto $(BIN)/python -c "from planecal.core.kinematics import kernel_name; \
		print('planecal kinematics kernel:', kernel_name())"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/planecal demo --out demo_out

# The suite runs on TEST_JOBS processes (pytest-xdist; the machines it is kept fast on have 2
# cores): TEST_JOBS=0 runs it in this process alone.
TEST_JOBS ?= 2
test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/python -m pytest -n $(TEST_JOBS)

# The fuzz suite with a large budget: FUZZ_EXAMPLES examples per input format and
# FAULT_KILLS kill moments (make test runs tests/fuzz with a fixed small budget).
FUZZ_EXAMPLES ?= 2000
FAULT_KILLS ?= 40
fuzz: $(STAMP)
	PLANECAL_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) PLANECAL_FAULT_KILLS=$(FAULT_KILLS) \
		$(BIN)/python -m pytest -q tests/fuzz -p no:cacheprovider -m "slow or not slow" \
		-n $(TEST_JOBS)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py
	$(BIN)/python benchmarks/scale.py
	$(BIN)/python benchmarks/report_time.py

# Screenshots of the report's verdict and 3-D sections in docs/screenshots/ (headless
# Chromium; the real Motoman case when ../shared/data/motoman is there). Not part of test.
screenshots: $(STAMP)
	$(BIN)/python docs/screenshots.py

PEERS := .venv-peers
PEERS_STAMP := $(PEERS)/.installed

# pybotics declares numpy<2 but runs on numpy 2; figaroh 1.x needs pin>=3 (numpy 2):
# install pybotics without its pin, then its two dependencies.
$(PEERS_STAMP):
	test -x $(PEERS)/bin/python || $(PY) -m venv $(PEERS)
	$(PEERS)/bin/python -m pip install -q numpy scipy pandas attrs 'pin>=3' 'figaroh>=1'
	$(PEERS)/bin/python -m pip install -q --no-deps pybotics
	touch $(PEERS_STAMP)

bench-peers: $(STAMP) $(PEERS_STAMP)
	$(BIN)/python benchmarks/compare.py --peers-python $(PEERS)/bin/python

clean:
	rm -rf $(VENV) $(PEERS) demo_out build src/*.egg-info
