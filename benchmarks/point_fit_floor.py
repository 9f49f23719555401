"""How far the 700-point NLS fit of the shared case can go in numpy: planecal's fit against a
bare Gauss-Newton loop on the same kernel (issue 25, the x20 over figaroh with its QR step
outside the timing).

    python benchmarks/point_fit_floor.py [--rounds 200]

The bare loop evaluates the same point loop function (``pointmodel.point_loop``, numba when
installed) from the same start and takes undamped Cholesky steps until the step is below
1e-8 of the estimate, then one covariance: no step control, no rank check, no start-model
fit, no statistics, no canonical form. Its time is a floor for any numpy implementation of
the fit; planecal's ``identify_points`` does all of the above in the time printed beside it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import compare  # noqa: E402
import shared_case  # noqa: E402

from planecal.core.kinematics import kernel_name  # noqa: E402
from planecal.core.pointmodel import point_loop  # noqa: E402
from planecal.identification.points import identify_points, start_model  # noqa: E402


def bare_gauss_newton(problem, xtol: float = 1e-8, max_iter: int = 20):
    """(phi, covariance) of undamped Gauss-Newton on the whitened point residuals."""
    start, T_iw = start_model(problem)
    idx = np.array([start.index(nm) for nm in problem.free])
    g = point_loop(start, T_iw, idx)
    sig = problem.sigma_vector
    phi = start.vector.copy()
    out, K, _ = g(phi, problem.theta)
    r = ((out - problem.points) / sig).ravel()
    G = np.eye(idx.size)
    for _ in range(max_iter):
        J = (K / sig[None, :, None]).reshape(-1, idx.size)
        G = J.T @ J
        c = np.linalg.cholesky(G)
        dx = np.linalg.solve(c.T, np.linalg.solve(c, J.T @ r))
        phi = phi.copy()
        phi[idx] -= dx
        out, K, _ = g(phi, problem.theta)
        r = ((out - problem.points) / sig).ravel()
        if np.all(np.abs(dx) < xtol * (1 + np.abs(phi[idx]))):
            break
    return phi, np.linalg.inv(G) * (r @ r) / (r.size - idx.size)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=200)
    args = ap.parse_args()
    if not shared_case.DATA_FILE.exists():
        shared_case.write_case()
    kernel = kernel_name()  # as compare.py: loads numba (when installed) before any timing
    problem = compare.planecal_problem(shared_case.load_case())
    timed = {"bare Gauss-Newton": lambda: bare_gauss_newton(problem),
             "planecal identify_points (NLS, xtol 1e-8)":
                 lambda: identify_points(problem, method="nls", xtol=1e-8)}
    for f in timed.values():  # warm-up (and the kernel's load)
        for _ in range(20):
            f()
    times: dict[str, list[float]] = {k: [] for k in timed}
    for _ in range(args.rounds):  # interleaved
        for k, f in timed.items():
            t = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t)
    print(f"kernel: {kernel}; {args.rounds} interleaved rounds; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for k, ts in times.items():
        print(f"  {k:44s} median {1e3 * statistics.median(ts):6.2f} ms, "
              f"min {1e3 * min(ts):6.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
