import os

# The whole suite, and the CLI subprocesses it starts, run the numpy kernel (the tested
# fallback; it also spares every CLI subprocess numba's ~0.4 s import). tests/test_kernel.py
# compares the numba kernel with it under use_kernel("numba").
os.environ.setdefault("PLANECAL_KERNEL", "numpy")
# One BLAS thread in every test process and CLI child: the suite runs on as many processes
# as there are cores (make test: 2), and a threaded BLAS in each of them only spins and
# steals CPU from the other.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
# The CLI children (docs scripts, subprocess tests) may write and reuse bytecode caches, as
# a user's Python does: with PYTHONDONTWRITEBYTECODE (set on some CI machines) each of them
# recompiled planecal's sources, 0.2-0.4 s of CPU a process.
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

import sys
from pathlib import Path

import pytest

from planecal.data.io import load_model

sys.path.insert(0, str(Path(__file__).parent))  # tests/helpers.py


@pytest.fixture(scope="module")
def puma():
    """The built-in PUMA 560 (seed Table 1)."""
    return load_model("puma560")


@pytest.fixture(scope="module")
def true(puma):
    """The simulated real robot: Table 1 + Table 3 (test_identify builds its own, from its
    own copy of Table 3, to stay independent of planecal.data.simulate)."""
    from planecal.data.simulate import true_robot

    return true_robot(puma, "table3")
