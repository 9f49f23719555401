"""Shared open-loop case with pybotics: MDH parameters, scipy least_squares, three configurations.

Run inside .venv-peers:  .venv-peers/bin/python benchmarks/peers/pybotics_case.py [--repeat N]
(``--serve``: driven round by round by compare.py, see ``_common``).

planecal estimates the measurement (instrument) frame, 6 DOF, and the marker's offset from
axis 6 along x6 (its ``a6``): 22 parameters. pybotics is run three ways:

- ``expert`` (**like for like**, the configuration the x300 target is judged against): as a
  knowledgeable user who, like planecal, does not know where the tracker is. The world frame
  is estimated (``world_mask``: its 6 parameters ``[x, y, z, rz, ry, rx]``, Euler ZYX, as
  ``OptimizationHandler`` stores them), and so is the marker's x offset in the flange frame
  (``tool_mask``: tool x = planecal's ``a6``). ``EXPERT_FREE``: 15 MDH + 1 tool + 6 world =
  **22** parameters, exactly planecal's parameter set (the same family of models: planecal's
  rows are the MDH rows regrouped, its ``a6`` is pybotics' tool x, its held ``gamma6`` is the
  held tool y). Why these 22:

  * link 1 is held whole (alpha_1, a_1, theta_1, d_1): ``W Rx(alpha_1) Tx(a_1)
    Rz(theta_1 + q_1) Tz(d_1) = [W Rx(alpha_1) Tx(a_1) Rz(theta_1) Tz(d_1)] Rz(q_1)``
    (Rz(theta_1) Tz(d_1) commutes with Rz(q_1)), so an unknown world frame W absorbs all of
    link 1 exactly, not only to first order;
  * of links 2..6 the 15 kept by the world-known set below (``IDENTIFIABLE``, less link 1);
  * tool x: with the marker off axis 6 the point moves with q_6; tool y is the other
    direction off the axis, which planecal holds (its ``gamma6``, the marker's angle about
    axis 6, is held because its polar parameters are singular at a6 = 0); tool z is d_6.

  Checked by the rank of the finite-difference Jacobian of the 2100 residuals at the nominal
  (``rank_check``; angles scaled by 1000 mm, singular values below 1e-6 of the largest
  counted as zero): all 36 (24 MDH + 6 tool + 6 world) have rank 23, the 22 have rank 22
  (smallest/largest singular value 5.8e-3), and adding any held parameter except tool y
  leaves the rank at 22 (tool y: 23). Without tool x the set would be 21 (world + 15 MDH,
  the most an identity tool allows: the 19 world-known less link 1's 4 plus the world's 6).
- ``expert-world-given``: the same user, **told the world frame** (identity, the truth):
  the 19 identifiable MDH parameters (``IDENTIFIABLE_MASK``, see ``shared_case.identifiable``)
  and the tool known too. It estimates 3 DOF fewer than planecal (22 - 19: the frame's 6
  less link 1's 4 it can then fit, and the marker offset), so it is not like for like: its
  test tip error is lower by about sqrt(22/19) ~ 1.08. Shown for information.
- ``example``: as pybotics' own calibration example (``examples/calibration.ipynb``) runs
  it, world frame and tool given: ``OptimizationHandler`` with the whole kinematic-chain mask
  (24 MDH parameters, 5 of them not identifiable), ``least_squares(optimize_accuracy, ...)``
  with scipy's defaults (trf, 2-point finite differences), residual = the per-pose distance
  |p_meas - p_fk|. (The example fits the 6 joint offsets over +-180 deg; the shared case
  perturbs all 24 parameters, +-60 deg.)

``expert`` and ``expert-world-given``: per-axis residuals (3 per pose) on pybotics' own
``Robot.fk`` (world frame @ chain @ tool, so the predictions are in the measurement frame
as the fitted model places it), ``least_squares(method='lm')`` with 2-point finite
differences (pybotics has no Jacobian w.r.t. its parameters), scipy's default tolerances.

Parameter error (``param_error``): the fitted parameters against the same configuration
fitted to the noise-free points (the truth in the configuration's own parameters; for these
identifiable sets it is the exact truth), largest error over lengths (mm: a, d, tool x,
world x y z) and angles (deg: alpha, theta, the world's three). ``example``, whose 24 are
not identifiable, is scored on the 19 identifiable combinations of the true MDH table
(``shared_case.param_error``). Prints one JSON line per configuration.
"""

from __future__ import annotations

import argparse
import importlib.metadata

import numpy as np
from _common import load_case, serve
from pybotics.optimization import OptimizationHandler, optimize_accuracy
from pybotics.robot import Robot
from scipy.optimize import least_squares
from shared_case import param_error

# kinematic_chain.vector is the (6, 4) matrix [alpha, a, theta, d] row by row
_FREE = {0: "alpha", 1: "a", 2: "theta", 3: "d"}
IDENTIFIABLE = (
    [(k, 0) for k in range(5)] + [(k, 1) for k in range(5)]  # alpha_1..5, a_1..5
    + [(k, 2) for k in range(5)]  # theta_1..4, and theta_5 (wrist point, x)
    + [(0, 3), (1, 3), (4, 3), (5, 3)]  # d_1, d_2 (for d_2+d_3+d_4), d_5 (z), d_6 (y)
)
"""19 identifiable MDH parameters (link, column), world frame and tool known: the 24 less
theta_6, d_3, d_4 (parallel axes 2-4: only d_2 + d_3 + d_4), alpha_6 and a_6 (the wrist
point has 3 DOF, spanned at the nominal by theta_5, d_5, d_6)."""
IDENTIFIABLE_MASK = np.zeros(24, bool)
IDENTIFIABLE_MASK[[4 * k + c for k, c in IDENTIFIABLE]] = True

EXPERT_KC_MASK = IDENTIFIABLE_MASK.copy()
EXPERT_KC_MASK[:4] = False  # link 1: absorbed by the unknown world frame
EXPERT_TOOL_MASK = [True, False, False, False, False, False]  # tool x (planecal's a6)
EXPERT_WORLD_MASK = [True] * 6
EXPERT_FREE = int(EXPERT_KC_MASK.sum()) + 1 + 6
"""22 = 15 MDH + tool x + 6 world frame (see the module docstring)."""

_TRANSFORM = ("x", "y", "z", "rz", "ry", "rx")  # pybotics' 6-vector of a frame (Euler ZYX)


def names_of(handler: OptimizationHandler) -> list[str]:
    """Names of the optimisation vector, in pybotics' order (chain, tool, world)."""
    kc = [f"{_FREE[c]}{k + 1}" for k in range(6) for c in range(4)]
    return ([n for n, m in zip(kc, handler.kinematic_chain_mask, strict=True) if m]
            + [f"tool_{n}" for n, m in zip(_TRANSFORM, handler.tool_mask, strict=True) if m]
            + [f"world_{n}" for n, m in zip(_TRANSFORM, handler.world_mask, strict=True) if m])


def fk_all(robot: Robot, q: np.ndarray) -> np.ndarray:
    return np.array([robot.fk(qi)[:3, 3] for qi in q])


def rank_check(nominal: Robot, q: np.ndarray) -> dict:
    """Numerical rank at the nominal (central differences, step 1e-4; angles scaled by
    1000 mm; singular values below 1e-6 of the largest are zero) of all 36 parameters
    (24 MDH, 6 tool, 6 world), of the ``expert`` set and of that set plus each held one."""
    h = OptimizationHandler(nominal, kinematic_chain_mask=True, tool_mask=True,
                            world_mask=True)
    x0, names = h.generate_optimization_vector(), names_of(h)

    def f(x):
        h.apply_optimization_vector(x)
        return fk_all(h.robot, q).ravel()

    J = np.empty((3 * q.shape[0], x0.size))
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = 1e-4
        J[:, i] = (f(x0 + e) - f(x0 - e)) / 2e-4
    ang = np.array([n.startswith(("alpha", "theta")) or n.endswith(("_rx", "_ry", "_rz"))
                    for n in names])
    J /= np.where(ang, 1000.0, 1.0)

    def rank(cols):
        s = np.linalg.svd(J[:, cols], compute_uv=False)
        return int(np.sum(s > 1e-6 * s[0])), float(s[-1] / s[0])

    e = OptimizationHandler(nominal, kinematic_chain_mask=EXPERT_KC_MASK.copy(),
                            tool_mask=list(EXPERT_TOOL_MASK), world_mask=True)
    free = [names.index(n) for n in names_of(e)]
    return {"rank_all": rank(list(range(len(names))))[0], "n_free": len(free),
            "rank_free": rank(free)[0], "cond_free": rank(free)[1],
            "raising_rank": [names[i] for i in range(len(names)) if i not in free
                             and rank(free + [i])[0] > len(free)]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--serve", action="store_true")
    ap.add_argument("--once", metavar="CONFIG", help="one calibration of CONFIG, as a whole "
                    "process would run it (compare.py's whole-process rows), then exit")
    ap.add_argument("--rank", action="store_true", help="print the rank check and exit")
    args = ap.parse_args()
    case = load_case()
    nominal = Robot.from_parameters(case["nominal_mdh"])
    truth = Robot.from_parameters(case["true_mdh"])
    if args.rank:
        print(rank_check(nominal, case["q_train"]))
        return
    # sanity: pybotics reproduces the shared FK of the true robot (noise-free test points)
    fk_dev = float(np.max(np.abs(fk_all(truth, case["q_test"]) - case["p_test_true"])))
    q = case["q_train"]
    try:
        version = f"pybotics {importlib.metadata.version('pybotics')}"
    except importlib.metadata.PackageNotFoundError:
        version = "pybotics"

    def example(p):
        handler = OptimizationHandler(nominal)
        handler.kinematic_chain_mask = np.ones(nominal.kinematic_chain.num_parameters, bool)
        res = least_squares(optimize_accuracy, handler.generate_optimization_vector(),
                            args=(handler, q, p))
        handler.apply_optimization_vector(res.x)
        return handler, res

    def lm(handler, p):
        def residual(x):
            handler.apply_optimization_vector(x)
            return (fk_all(handler.robot, q) - p).ravel()

        res = least_squares(residual, handler.generate_optimization_vector(), method="lm")
        handler.apply_optimization_vector(res.x)
        return handler, res

    def expert(p):
        return lm(OptimizationHandler(nominal, kinematic_chain_mask=EXPERT_KC_MASK.copy(),
                                      tool_mask=list(EXPERT_TOOL_MASK),
                                      world_mask=list(EXPERT_WORLD_MASK)), p)

    def expert_world_given(p):
        return lm(OptimizationHandler(nominal, kinematic_chain_mask=IDENTIFIABLE_MASK.copy()),
                  p)

    def report(label: str, method: str, told: str, calibrate):
        exact = None if calibrate is example else calibrate(case["p_train_true"])

        def rep(fit):
            handler, res = fit
            robot = handler.robot
            if exact is None:  # 24 MDH, not identifiable: the 19 identifiable combinations
                err = param_error(robot.kinematic_chain.matrix, case["true_mdh"])
            else:
                names = names_of(handler)
                d = res.x - exact[1].x
                ang = np.array([n.startswith(("alpha", "theta"))
                                or n.endswith(("_rx", "_ry", "_rz")) for n in names])
                d[ang] = np.angle(np.exp(1j * d[ang]))
                err = {"len_max_mm": float(np.max(np.abs(d[~ang]))),
                       "ang_max_deg": float(np.degrees(np.max(np.abs(d[ang]))))}
            return {"tool": f"{version} {label}", "method": method, "told": told,
                    "n_params": int(res.x.size), "nfev": int(res.nfev),
                    "success": bool(res.success), "fit_mdh": robot.kinematic_chain.matrix,
                    "world_frame": robot.world_frame, "tool_frame": robot.tool.matrix,
                    "param_error": err, "p_fit_train": fk_all(robot, q),
                    "p_fit_test": fk_all(robot, case["q_test"]), "fk_check_mm": fk_dev}
        return rep

    p = case["p_train"]
    configs = {
        "expert": (lambda: expert(p), report(
            "expert", "least_squares lm, 2-point FD, per-axis residuals on Robot.fk; 15 MDH "
            "+ tool x + world frame (planecal's parameter set)", "-", expert)),
        "expert-world-given": (lambda: expert_world_given(p), report(
            "expert, world given", "least_squares lm, 2-point FD, per-axis residuals on "
            "Robot.fk; 19 identifiable MDH", "world frame, marker", expert_world_given)),
        "example": (lambda: example(p), report(
            "example, world given", "least_squares trf, 2-point FD, 24 MDH, per-pose "
            "distance (pybotics' example)", "world frame, marker", example)),
    }
    serve(configs, None if args.serve else args.repeat, once=args.once)


if __name__ == "__main__":
    main()
