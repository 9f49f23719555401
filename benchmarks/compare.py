"""Shared open-loop case side by side: planecal (in-process) and the peers (.venv-peers).

    python benchmarks/compare.py [--repeat N] [--peers-python .venv-peers/bin/python]

Writes the shared data file if missing (``shared_case.DATA_FILE``), times planecal's point
calibration in this process (warm-up, then median of ``repeat`` runs), runs each peer script
in its own process with the peers' interpreter (same data file), and prints one table:
median time, ratio to planecal NLS, RMS residual of the 700 calibration points, tip error of
the fitted model against the true robot on the 300 test poses, and parameter error.
planecal never imports a peer: the peers run in their own venv.
"""

from __future__ import annotations

import os

# One BLAS thread: on a shared 2-core machine OpenBLAS threads spin against other
# processes and make a (1000 x 23) lstsq 15-60x slower (see benchmarks/README.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import shared_case as sc  # noqa: E402

from planecal.core.model import Model  # noqa: E402
from planecal.core.problem import PointProblem  # noqa: E402
from planecal.identification.points import identify_points  # noqa: E402

PLANECAL_FIXED = ("gamma6", "d3", "d4", "a5", "alpha5")
"""Held at nominal: gamma6 (marker on axis 6), d3, d4 (parallel axes 2-4: only the sum of
the d is determined), a5, alpha5 (with the marker on axis 6, the wrist point has 3 DOF)."""


def mdh_to_model(mdh: np.ndarray, name: str = "ur10-mdh") -> Model:
    """planecal Model (all rows 'dh') of an MDH chain, exactly the same kinematics.

    MDH link k is Rx(alpha_k) Tx(a_k) Rz(theta_k + q_k) Tz(d_k); regrouped, planecal row j
    (j = 1..n) is Rz(q_j + theta_{j-1}) Tz(d_{j-1}) Tx(a_j) Rx(alpha_j) with the MDH values
    of links j-1 and j (0-based), row 0 = Tx(a_0) Rx(alpha_0), and row n has a = alpha = 0.
    """
    mdh = np.asarray(mdh, dtype=float)
    n = mdh.shape[0]
    P = np.zeros((n + 1, 5))
    P[0, 2], P[0, 3] = mdh[0, 1], mdh[0, 0]
    for j in range(1, n + 1):
        P[j, 0], P[j, 1] = mdh[j - 1, 2], mdh[j - 1, 3]
        if j < n:
            P[j, 2], P[j, 3] = mdh[j, 1], mdh[j, 0]
    return Model(name=name, params=P, conventions=("dh",) * (n + 1))


def planecal_problem(case: dict, points: np.ndarray | None = None) -> PointProblem:
    return PointProblem(model=mdh_to_model(case["nominal_mdh"]), theta=case["q_train"],
                        points=case["p_train"] if points is None else points,
                        fixed=PLANECAL_FIXED, point_sigma=case["noise_mm"],
                        test_theta=case["q_test"], test_points=case["p_test_true"])


def _robot_vector(cal) -> np.ndarray:
    return np.array([cal.values[nm] for nm in cal.free if not nm.endswith("0")
                     and nm != "gamma1"]), [nm for nm in cal.free if not nm.endswith("0")
                                            and nm != "gamma1"]


def run_planecal(case: dict, method: str, repeat: int) -> dict:
    pb = planecal_problem(case)
    cal = identify_points(pb, method=method)  # warm-up
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        cal = identify_points(pb, method=method)
        times.append(time.perf_counter() - t)
    # truth in planecal's own parameters: the same fit on the noise-free points
    exact = identify_points(planecal_problem(case, case["p_train_true"]), method="nls")
    v, names = _robot_vector(cal)
    vt, _ = _robot_vector(exact)
    d = v - vt
    ln = np.array([nm.startswith(("d", "a")) and not nm.startswith("alpha") for nm in names])
    T_err = cal.instrument_from_base[:3, 3] - exact.instrument_from_base[:3, 3]
    pred_train = cal.residuals_after + case["p_train"]
    pred_test = cal.residuals_test + case["p_test_true"]
    return {"tool": f"planecal {method.upper()}",
            "method": f"Gauss-Newton, analytic Jacobian, {len(cal.free)} params "
                      "(16 robot + 6 instrument frame)",
            "n_params": len(cal.free), "times_s": times, "iterations": cal.iterations,
            "param_error": {"len_max_mm": float(max(np.max(np.abs(d[ln])),
                                                    np.max(np.abs(T_err)))),
                            "ang_max_deg": float(np.degrees(np.max(np.abs(d[~ln]))))},
            "p_fit_train": pred_train, "p_fit_test": pred_test}


def run_peer(script: str, python: str, repeat: int) -> dict:
    cmd = [python, str(HERE / "peers" / script), "--repeat", str(repeat)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=3600)
    except (OSError, subprocess.CalledProcessError, subprocess.TimeoutExpired) as err:
        tail = getattr(err, "stderr", "") or str(err)
        return {"tool": script.split("_")[0], "error": tail.strip().splitlines()[-1][:120]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20, help="planecal timed runs")
    ap.add_argument("--peer-repeat", type=int, default=3, help="peer timed runs")
    ap.add_argument("--peers-python", default=str(HERE.parent / ".venv-peers" / "bin" / "python"))
    args = ap.parse_args(argv)
    if not sc.DATA_FILE.exists():
        sc.write_case()
    case = sc.load_case()
    rows = [run_planecal(case, "nls", args.repeat), run_planecal(case, "ilm", args.repeat)]
    for script in ("pybotics_case.py", "figaroh_case.py"):
        rows.append(run_peer(script, args.peers_python, args.peer_repeat))
    true = case["true_mdh"]
    base = float(np.median(rows[0]["times_s"]))
    from run import machine
    print(f"machine: {machine()}")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M:%S')}")
    print(f"shared case: {sc.DATA_FILE.name}, UR10 MDH, 700 calibration + 300 test poses, "
          f"noise {case['noise_mm']} mm per axis")
    hdr = (f"{'tool':34}{'N':>4}{'median':>11}{'IQR':>20}{'x NLS':>9}{'rms mm':>9}"
           f"{'tip rms':>9}{'tip max':>9}{'param err mm / deg':>22}")
    print(hdr)
    for r in rows:
        if "error" in r:
            print(f"{r['tool']:34}  cannot run this case: {r['error']}")
            continue
        t = np.asarray(r["times_s"], dtype=float)
        med = float(np.median(t)) if t.size else float("nan")
        q1, q3 = (np.percentile(t, [25, 75]) if t.size else (np.nan, np.nan))
        pm = sc.point_metrics(np.asarray(r["p_fit_train"]), case["p_train"],
                              np.asarray(r["p_fit_test"]), case["p_test_true"])
        pe = r.get("param_error") or (sc.param_error(np.asarray(r["fit_mdh"]), true)
                                      if "fit_mdh" in r else None)
        pes = "n/a" if pe is None else f"{pe['len_max_mm']:.3f} / {pe['ang_max_deg']:.4f}"
        print(f"{r['tool'][:34]:34}{r['n_params']:>4}{_fmt(med):>11}"
              f"{_fmt(q1) + '-' + _fmt(q3):>20}{med / base:>9.1f}{pm['rms_mm']:>9.4f}"
              f"{pm['tip_rms_mm']:>9.4f}{pm['tip_max_mm']:>9.4f}{pes:>22}")
    print("param err: largest error of the identifiable parameters against the truth "
          "(planecal, figaroh: truth in the tool's own parameters, fitted to the noise-free "
          "points; pybotics: the 19 identifiable MDH combinations, see shared_case.py)")
    return 0


def _fmt(s: float) -> str:
    return "nan" if not np.isfinite(s) else (f"{1e3 * s:.1f} ms" if s < 1 else f"{s:.2f} s")


if __name__ == "__main__":
    sys.exit(main())
