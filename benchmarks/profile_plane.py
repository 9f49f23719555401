"""Profile one plane calibration (NLS and ILM, 1000 poses) and compare with its flop count.

    python benchmarks/profile_plane.py [nls|ilm]

Flop model: ``run.floors`` (FK + Jacobian ~108 flops per row and pose, 7 rows, + sin/cos;
the plane fit uses the z row, ~60 %; lstsq ~2 m N^2 per iteration; final SVD + Gram), against
the best numpy ufunc rate measured on this machine (``run.numpy_flop_rate``).
"""

from __future__ import annotations

import os

# One BLAS thread: on a shared 2-core machine OpenBLAS threads spin against other
# processes and make a (1000 x 23) lstsq 15-60x slower (see benchmarks/README.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import cProfile
import io
import os
import pstats
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from run import _plane_problem, numpy_flop_rate  # noqa: E402


def main() -> int:
    method = sys.argv[1] if len(sys.argv) > 1 else "nls"
    fn = _plane_problem(1000, method)
    cal = fn()
    t = time.perf_counter()
    for _ in range(10):
        cal = fn()
    dt = (time.perf_counter() - t) / 10
    m, N, it = 1000, len(cal.free), cal.iterations
    fk_flops = 7 * 108 + 240
    evals = it if method == "nls" else 2 * it
    flops = evals * m * 0.6 * fk_flops + it * 2 * m * N * N + 6 * m * N * N
    rate = numpy_flop_rate()
    print(f"plane {method.upper()} 1000 poses: {1e3 * dt:.1f} ms, {it} iterations, N = {N}")
    print(f"flop count ~ {flops / 1e6:.1f} Mflop; at {rate / 1e9:.2f} Gflop/s (best numpy "
          f"ufunc rate, in cache, one core) the floor is {1e3 * flops / rate:.1f} ms -> "
          f"{dt / (flops / rate):.1f}x the floor")
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(5):
        fn()
    pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(12)
    print(buf.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
