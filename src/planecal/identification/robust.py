"""Outlying touches: a robust first pass, detection by normalised residual, refit.

The paper suspects backlash outliers (seed section 5.3). A gross error in one touch pulls a
least-squares fit towards it, so the residuals of a plain fit hide it. Here:

1. rounds of ``scipy.optimize.least_squares`` with a robust loss (Cauchy by default)
   from the nominal model, whose scale follows the robust residual std
   s = 1.4826 median|r| of the current fit (the first round: of the nominal model);
2. every touch gets the normalised residual z_i = r_i / (s sqrt(1 - h_i)), with h_i the
   leverage of touch i in the weighted fit (outliers have weight ~0, so h_i ~0) and s the
   RMS of r_i / sqrt(1 - h_i) over the touches within the threshold (a first s from the
   MAD picks them);
3. touches with |z_i| > ``threshold`` are outliers; ``mode='remove'`` refits with
   ``identify`` on the others, ``mode='report'`` fits all touches and only lists them.

Nothing is dropped silently: the result always lists the outliers, removed or not.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.problem import PlaneProblem, to_display
from planecal.errors import InputError
from planecal.identification.defaults import DEFAULT_THRESHOLD, LOSSES, MODES
from planecal.identification.identify import Calibration, check_identifiable, identify

FloatArray = npt.NDArray[np.float64]

_TUNING = {"cauchy": 2.385, "huber": 1.345, "soft_l1": 1.345}
"""f_scale / s of each loss: 95% efficiency at the normal distribution."""


@dataclass(frozen=True)
class Outliers:
    """Result of the robust pass over m touches.

    Attributes
    ----------
    index : (k,) int, the outlying touches (0-based, into the problem's theta)
    residuals : (m,) plane distance at the robust estimate, mm
    normalised : (m,) normalised residuals z
    weights : (m,) final robust weights in [0, 1]
    scale : robust residual std s, mm
    threshold : |z| limit
    loss : robust loss used
    removed : True when the final fit left the outliers out
    robust_values : free parameter -> robust estimate (mm, rad)
    rounds : reweighting rounds
    """

    index: npt.NDArray[np.intp]
    residuals: FloatArray
    normalised: FloatArray
    weights: FloatArray
    scale: float
    threshold: float
    loss: str
    removed: bool
    robust_values: dict[str, float]
    rounds: int

    @property
    def count(self) -> int:
        return int(self.index.size)


def _plane_functions(problem: PlaneProblem):
    """Residual and Jacobian of the problem's loop (one plane or several) in its free params."""
    theta, free = problem.theta, problem.free
    idx = np.array([problem.index(nm) for nm in free], dtype=np.intp)
    base = problem.phi_bar
    loop = problem.loop()

    def phi(x: FloatArray) -> FloatArray:
        v = base.copy()
        v[idx] = x
        return v

    def fun(x: FloatArray) -> FloatArray:
        return loop(phi(x), theta)[0][:, 0]

    def jac(x: FloatArray) -> FloatArray:
        return loop(phi(x), theta)[1][:, 0, idx]

    return fun, jac, base[idx].copy()


def _robust_scale(r: FloatArray) -> float:
    return float(1.4826 * np.median(np.abs(r)))


def detect_outliers(problem: PlaneProblem, *, loss: str = "cauchy",
                    threshold: float = DEFAULT_THRESHOLD, max_rounds: int = 10) -> Outliers:
    """Robust fit of the plane distances and the touches whose |z| exceeds ``threshold``.

    Parameters
    ----------
    problem : PlaneProblem (model, theta (m, n) rad, fixed); noise settings are not used
    loss : {'cauchy', 'huber', 'soft_l1'}
    threshold : float, |normalised residual| limit (default 4.5)
    max_rounds : int, reweighting rounds after the plain start
    """
    # deferred: scipy.optimize (~0.3 s to import) only for a robust pass, not at import
    from scipy.optimize import least_squares

    if loss not in LOSSES:
        raise InputError(f"outlier loss '{loss}' is not one of {', '.join(LOSSES)}")
    if not threshold > 0:
        raise InputError(f"outlier threshold {threshold} must be > 0")
    m, N = problem.theta.shape[0], len(problem.free)
    if m <= N:
        raise InputError(f"{m} touches cannot determine {N} free parameters")
    check_identifiable(problem)
    fun, jac, x = _plane_functions(problem)
    # graduated: the first round's loss scale is the spread of the nominal model's distances
    # (tens of mm for a robot far from nominal), so a touch on another surface is already
    # down-weighted; each later round takes the scale of the current residuals
    s = max(_robust_scale(fun(x)), 1e-9)
    rounds = 0
    for rounds in range(1, max_rounds + 1):  # noqa: B007 (rounds is reported)
        f_scale = max(_TUNING[loss] * s, 1e-9)
        x = least_squares(fun, x, jac=jac, x_scale="jac", method="trf", loss=loss,
                          f_scale=f_scale, xtol=1e-12).x
        s_new = _robust_scale(fun(x))
        done = abs(s_new - s) <= 1e-3 * s
        s = s_new
        if done:
            break
    r = fun(x)
    s = max(s, 1e-12)
    u = r / (_TUNING[loss] * s)
    if loss == "cauchy":
        w = 1.0 / (1.0 + u**2)
    else:  # huber and soft_l1 weights
        w = np.minimum(1.0, 1.0 / np.maximum(np.abs(u), 1e-300)) if loss == "huber" \
            else 1.0 / np.sqrt(1.0 + u**2)
    J = jac(x)
    Jw = J * np.sqrt(w)[:, None]
    q, _ = np.linalg.qr(Jw)
    h = np.sum(q**2, axis=1)
    root = np.sqrt(np.clip(1.0 - h, 0.05, None))
    # scale: MAD of the leverage-corrected residuals, then (efficient) the RMS of the
    # touches inside the threshold
    s = max(_robust_scale(r / root), 1e-12)
    inside = np.abs(r / (s * root)) <= threshold
    if inside.sum() > N:
        s = max(float(np.sqrt(np.sum(r[inside] ** 2) / np.sum(root[inside] ** 2))), 1e-12)
    z = r / (s * root)
    flagged = np.flatnonzero(np.abs(z) > threshold)
    return Outliers(index=flagged, residuals=r, normalised=z, weights=w, scale=s,
                    threshold=float(threshold), loss=loss, removed=False,
                    robust_values=dict(zip(problem.free, map(float, x), strict=True)),
                    rounds=rounds)


def identify_robust(problem: PlaneProblem, *, mode: str = "report", method: str = "nls",
                    loss: str = "cauchy", threshold: float = DEFAULT_THRESHOLD,
                    **identify_options) -> tuple[Calibration, Outliers]:
    """Detect outliers, then calibrate with ``identify`` on all touches or the kept ones.

    ``mode='report'`` calibrates on every touch and lists the outliers; ``mode='remove'``
    calibrates without them (``Outliers.removed`` is True when any were left out).
    """
    if mode not in MODES:
        raise InputError(f"option outliers={mode}: choose from {', '.join(MODES)}")
    out = detect_outliers(problem, loss=loss, threshold=threshold)
    if mode == "remove" and out.count:
        keep = np.setdiff1d(np.arange(problem.theta.shape[0]), out.index)
        if keep.size <= len(problem.free) and method == "nls":
            raise InputError(
                f"{out.count} of {problem.theta.shape[0]} touches are outliers; the "
                f"{keep.size} left cannot determine {len(problem.free)} free parameters")
        cal = identify(problem.subset(keep), method=method,
                       **identify_options)
        return cal, replace(out, removed=True)
    return identify(problem, method=method, **identify_options), out


def outlier_dict(out: Outliers, cal: Calibration, theta: FloatArray,
                 lines: tuple[int, ...] = (), after: FloatArray | None = None) -> dict:
    """RESULT.json ``outliers`` object.

    ``theta`` (m, n) rad are all touches (kept and removed); ``residuals_all_after_mm`` is
    the plane distance of each with the final calibrated model, so a report can plot them.
    Lengths mm, angles deg.
    """
    if after is None:  # one plane: p_z of the calibrated model
        after = tip_position(cal.model.params, theta)[:, 2]
    return {
        "mode": "remove" if out.removed else "report",
        "removed": bool(out.removed),
        "count": out.count,
        "loss": out.loss,
        "threshold": out.threshold,
        "scale_mm": out.scale,
        "rounds": out.rounds,
        "touches": [
            {"index": int(i), "line": int(lines[i]) if lines else None,
             "residual_mm": float(out.residuals[i]), "normalised": float(out.normalised[i]),
             "after_mm": float(after[i])}
            for i in out.index
        ],
        "normalised_all": out.normalised.tolist(),
        "residuals_robust_mm": out.residuals.tolist(),
        "residuals_all_after_mm": after.tolist(),
        "robust_parameters": {nm: to_display(nm, v) for nm, v in out.robust_values.items()},
    }
