"""Shared open-loop case with pybotics: MDH parameters, scipy least_squares, in two configurations.

Run inside .venv-peers:  .venv-peers/bin/python benchmarks/peers/pybotics_case.py [--repeat N]
(``--serve``: driven round by round by compare.py, see ``_common``).

- ``example``: as pybotics' own calibration example (``examples/calibration.ipynb``) runs it:
  ``OptimizationHandler`` with the whole kinematic-chain mask (24 MDH parameters),
  ``least_squares(optimize_accuracy, ...)`` with scipy's defaults (trf, 2-point finite
  differences), residual = the per-pose distance |p_meas - p_fk|. (The example fits the 6
  joint offsets over +-180 deg; the shared case perturbs all 24 parameters, +-60 deg.)
- ``expert``: as a knowledgeable user would: the 19 identifiable MDH parameters
  (``IDENTIFIABLE_MASK``, see ``shared_case.identifiable``), per-axis residuals (3 per
  pose) on pybotics' own ``Robot.fk``, ``least_squares(method='lm')`` (2-point finite
  differences: pybotics has no Jacobian w.r.t. its parameters), scipy's default tolerances.

Both know the world frame and the tool (identity). Prints one JSON line per configuration.
"""

from __future__ import annotations

import argparse

import numpy as np
import pybotics
from _common import load_case, serve
from pybotics.optimization import OptimizationHandler, optimize_accuracy
from pybotics.robot import Robot
from scipy.optimize import least_squares

# kinematic_chain.vector is the (6, 4) matrix [alpha, a, theta, d] row by row
_FREE = {0: "alpha", 1: "a", 2: "theta", 3: "d"}
IDENTIFIABLE = (
    [(k, 0) for k in range(5)] + [(k, 1) for k in range(5)]  # alpha_1..5, a_1..5
    + [(k, 2) for k in range(5)]  # theta_1..4, and theta_5 (wrist point, x)
    + [(0, 3), (1, 3), (4, 3), (5, 3)]  # d_1, d_2 (for d_2+d_3+d_4), d_5 (z), d_6 (y)
)
"""19 identifiable MDH parameters (link, column): the 24 less theta_6, d_3, d_4 (parallel
axes 2-4: only d_2 + d_3 + d_4), alpha_6 and a_6 (the wrist point has 3 DOF, spanned at the
nominal by theta_5, d_5, d_6)."""
IDENTIFIABLE_MASK = np.zeros(24, bool)
IDENTIFIABLE_MASK[[4 * k + c for k, c in IDENTIFIABLE]] = True


def fk_all(robot: Robot, q: np.ndarray) -> np.ndarray:
    return np.array([robot.fk(qi)[:3, 3] for qi in q])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--serve", action="store_true")
    args = ap.parse_args()
    case = load_case()
    nominal = Robot.from_parameters(case["nominal_mdh"])
    truth = Robot.from_parameters(case["true_mdh"])
    # sanity: pybotics reproduces the shared FK of the true robot (noise-free test points)
    fk_dev = float(np.max(np.abs(fk_all(truth, case["q_test"]) - case["p_test_true"])))
    q, p = case["q_train"], case["p_train"]
    version = f"pybotics {pybotics.__version__}" if hasattr(pybotics, "__version__") \
        else "pybotics"

    def example():
        handler = OptimizationHandler(nominal)
        handler.kinematic_chain_mask = np.ones(nominal.kinematic_chain.num_parameters, bool)
        res = least_squares(optimize_accuracy, handler.generate_optimization_vector(),
                            args=(handler, q, p))
        return handler.robot, res

    def expert():
        handler = OptimizationHandler(nominal)
        handler.kinematic_chain_mask = IDENTIFIABLE_MASK.copy()

        def residual(x):
            handler.apply_optimization_vector(x)
            return (fk_all(handler.robot, q) - p).ravel()

        res = least_squares(residual, handler.generate_optimization_vector(), method="lm")
        handler.apply_optimization_vector(res.x)
        return handler.robot, res

    def report(label: str, method: str):
        def rep(fit):
            robot, res = fit
            return {"tool": f"{version} {label}", "method": method,
                    "n_params": int(res.x.size), "nfev": int(res.nfev),
                    "success": bool(res.success), "fit_mdh": robot.kinematic_chain.matrix,
                    "p_fit_train": fk_all(robot, q),
                    "p_fit_test": fk_all(robot, case["q_test"]), "fk_check_mm": fk_dev}
        return rep

    configs = {
        "example": (example, report("example", "least_squares trf, 2-point FD, 24 MDH, "
                                    "per-pose distance (pybotics' example)")),
        "expert": (expert, report("expert", "least_squares lm, 2-point FD, 19 identifiable "
                                  "MDH, per-axis residuals on Robot.fk")),
    }
    serve(configs, None if args.serve else args.repeat)


if __name__ == "__main__":
    main()
