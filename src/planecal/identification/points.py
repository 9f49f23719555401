"""Open-loop calibration from 3-D point measurements (laser tracker, Optotrak, motion capture).

The measuring instrument reports the position of a marker on the last link in its own frame I.
The loop equation has C = 3 components per pose and runs on the same Gauss-Helmert engine as
the plane (``planecal.core.solver``):

    y_i = T_I,W  p_W(theta_i; phi),     p_W = (A_0 A_1(theta_1) ... A_n(theta_n))[:3, 3]

Parametrisation (27 free parameters for the PUMA 560, method note section 2: 24 + 6 - 3):

- Rows 1..n are the robot's rows, exactly as in the plane model (same names, same meaning):
  O_0 is where the common normal x_1 meets joint axis 1 (``d1`` defined = 0), every ``dh`` row
  has ``beta_j`` = 0, every ``hayati`` row ``d_j`` = 0, and the last row's orientation plays no
  role (``alpha_n`` = ``beta_n`` = 0). The marker position on the last link is the 3 free
  parameters ``gamma_n, d_n, a_n`` (cylindrical coordinates in frame n-1).
- The instrument frame to frame 0 is a full, unknown 6-DOF transform. It is carried by row 0
  (``gamma0, d0, a0, alpha0, beta0``) together with ``gamma1`` (rotation of frame 0 about
  axis 1), all six free. Compared with the plane model (23), the three plane symmetries
  (``gamma0``, ``a0``, ``beta0``) and the scale (no length has to be fixed) come back:
  23 + 3 + 1 = 27.
- Row 0 is written relative to a *working frame* W, a constant rigid transform of the
  instrument frame chosen from the closed-form initial guess (``initial_instrument_frame``)
  so that row 0 starts at (gamma0, d0, a0, alpha0, beta0) = (0, 0, ``WORKING_A0_MM``, 0, 0).
  There the six base parameters are a regular chart of SE(3) (rotations about z through W and
  about z_0 through O_0, 1 m apart, translations along x and z, rotations about x and y), so
  no instrument pose lands on a gimbal lock. Their values are coordinates in W; the
  meaningful quantity is the instrument pose ``PointCalibration.instrument_from_base``.

``PointCalibration.model`` is the calibrated robot with row 0 = identity, i.e. frame -1 =
frame 0 of the robot (tips in the robot's base frame).

Units: mm and rad inside; the touch CSV holds q1..qn in degrees and x, y, z in mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.pointmodel import (
    BASE_NAMES,
    base_transform,
    initial_instrument_frame,
    point_defined_names,
    point_loop,
    with_identity_base,
)
from planecal.core.problem import PointProblem, is_length
from planecal.core.solver import (
    Evaluation,
    LoopFunction,
    LoopProblem,
    LoopSolution,
    MemoLoop,
    solve,
)
from planecal.errors import InputError
from planecal.identification.identify import (
    DEFAULT_PRIOR_STD,
    METHODS,
    NO_PRIOR_FACTOR,
    Calibration,
    canonical_solution,
    check_jacobian,
    fit_statistics,
    prior_vector,
)
from planecal.identification.observability import (
    indices_from_singular_values,
    unit_column_singular_values,
)

FloatArray = npt.NDArray[np.float64]

WORKING_A0_MM = 1000.0
"""a0 of the working frame W at the start (mm): the lever between gamma0 and gamma1."""
@dataclass(frozen=True)
class PointCalibration(Calibration):
    """Result of ``identify_points``: an ``identify.Calibration`` with the point-model fields.

    Values in mm and rad. ``residuals_*`` are (m, 3) predicted minus measured marker
    positions in the instrument frame, mm. ``rms_*`` are 3-D RMS
    distances sqrt(mean |r_i|^2); ``rms_per_axis`` (3,) per instrument axis.
    ``instrument_from_base`` (4, 4): instrument frame from the robot's frame 0 (mm), frame 0
    turned about axis 1 so that ``model`` keeps the nominal ``gamma1`` (the two cannot be
    told apart).
    ``values``/``std`` of the base names (``BASE_NAMES``) are coordinates in the working
    frame W, ``instrument_from_working`` (4, 4).
    """

    defined: tuple[str, ...] = ()
    rms_per_axis: FloatArray = field(default_factory=lambda: np.zeros(3))
    instrument_from_base: FloatArray = field(default_factory=lambda: np.eye(4))
    instrument_from_working: FloatArray = field(default_factory=lambda: np.eye(4))
    measurement: str = "points"


def start_model(problem: PointProblem) -> tuple[Model, FloatArray]:
    """Start model in the working frame and the (4, 4) instrument-from-working transform."""
    T_i0 = initial_instrument_frame(problem.model, problem.theta, problem.points)
    A0 = np.eye(4)
    A0[0, 3] = WORKING_A0_MM  # row 0 = Tx(a0): W from frame 0
    T_iw = T_i0 @ np.linalg.inv(A0)
    vec = problem.model.vector.copy()
    vec[:5] = (0.0, 0.0, WORKING_A0_MM, 0.0, 0.0)
    return problem.model.with_vector(vec), T_iw


def check_identifiable_points(model: Model, theta: FloatArray, T_iw: FloatArray,
                              free: tuple[str, ...], sigma: float | None,
                              loop: LoopFunction | None = None) -> None:
    """Raise ``IdentifiabilityError`` naming the directions the points cannot determine.

    The one check of the plane model too (``identify.check_jacobian``). ``loop``: the point
    loop of (model, T_iw) when the caller holds one (``identify_points`` passes its memo).
    """
    idx = [model.index(nm) for nm in free]
    _, K, _ = (point_loop(model, T_iw, idx) if loop is None else loop)(model.vector, theta)
    check_jacobian(K.reshape(-1, len(idx)), free, sigma=sigma)


def identify_points(problem: PointProblem, *, method: str = "nls", max_iter: int = 50,
                    xtol: float = 1e-10, check_rank: bool = True,
                    correlation_flag: float = 0.95) -> PointCalibration:
    """Calibrate from measured marker points (NLS or the Implicit Loop Method).

    ``'nls'``: Gauss-Newton on the 3m marker residuals, covariance s^2 (J^T W J)^-1 with
    s^2 = chi2_w / (3P - N). ``'ilm'``: joint noise, per-axis instrument noise and a prior
    (paper eq. 7 covariance). The instrument frame starts from ``initial_instrument_frame``.
    """
    if method not in METHODS:
        raise InputError(f"method '{method}' is not one of {', '.join(METHODS)}")
    theta, pts = problem.theta, problem.points
    m, n = theta.shape
    free = problem.free
    N = len(free)
    sig = problem.sigma_vector
    if method == "ilm" and sig is None:
        raise InputError("ILM needs the instrument noise sigma (option point_sigma)")
    if 3 * m <= N:
        raise InputError(f"{m} points ({3 * m} equations) cannot determine {N} free "
                         f"parameters: give at least {N // 3 + 1} poses (the paper uses 60)")
    start, T_iw = start_model(problem)
    idx = np.array([start.index(nm) for nm in free], dtype=np.intp)
    # K of the free parameters only; the start is evaluated once (check, solver)
    g_loop = MemoLoop(point_loop(start, T_iw, idx))
    if check_rank:
        check_identifiable_points(start, theta, T_iw, free,
                                  None if sig is None else float(np.max(sig)), g_loop)
    if method == "nls":
        sigma_theta = np.zeros(n)
        sigma_y = np.ones(3) if sig is None else sig
        prior = np.full(N, np.inf)
    else:
        js = problem.joint_sigma
        sigma_theta = np.zeros(n) if js is None else np.broadcast_to(
            np.asarray(js, dtype=float), (n,)).copy()
        assert sig is not None  # checked above for 'ilm'
        sigma_y = sig
        prior = prior_vector(free, problem.prior_std, no_prior=BASE_NAMES)
    loop = LoopProblem(g=g_loop, phi_bar=start.vector.copy(), free=idx,
                       theta_bar=theta, y_bar=pts, sigma_theta=sigma_theta, sigma_y=sigma_y,
                       prior_std=prior, k_free_only=True)
    sol = canonical_solution(start, solve(loop, max_iter=max_iter, xtol=xtol,
                                          directions=method == "ilm"), idx,
                             fixed_rows=(0, 1))
    return _result(problem, method, start, T_iw, sol, free, idx, prior, correlation_flag,
                   g_loop(start.vector, theta))


def _predict(model: Model, T_iw: FloatArray, theta: FloatArray) -> FloatArray:
    """(m, 3) marker in the instrument frame: ``point_loop(model, T_iw)(...)[0]``, without
    the Jacobians (same numbers)."""
    return tip_position(model.params, theta, base=T_iw)


def _rms(r: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


def _result(problem: PointProblem, method: str, start: Model, T_iw: FloatArray,
            sol: LoopSolution, free: tuple[str, ...], idx: npt.NDArray[np.intp],
            prior: FloatArray, flag: float,
            sol_start: Evaluation | None = None) -> PointCalibration:
    nominal = problem.model
    fitted = start.with_vector(sol.phi)
    m, N = problem.theta.shape[0], len(free)
    # The rotation of frame 0 about axis 1 cannot be told from gamma1: keep gamma1 at its
    # nominal value in the reported model and put the difference into the instrument frame.
    g1 = nominal.index("gamma1")
    spin = np.eye(4)
    c, s = np.cos(sol.phi[g1] - nominal.vector[g1]), np.sin(sol.phi[g1] - nominal.vector[g1])
    spin[:2, :2] = [[c, -s], [s, c]]
    T_i0 = T_iw @ base_transform(fitted) @ spin
    model = with_identity_base(fitted.with_values({"gamma1": nominal.vector[g1]}),
                               name=f"{nominal.name} (calibrated from points, {method})")
    before = (sol_start[0] if sol_start is not None
              else _predict(start, T_iw, problem.theta)) - problem.points
    after = sol.misclosure
    sig = problem.sigma_vector
    whitened = after / (np.ones(3) if sig is None else sig)
    chi2_w = float(np.sum(whitened**2))
    default = np.array([np.inf if nm in BASE_NAMES else DEFAULT_PRIOR_STD[0] if is_length(nm)
                        else DEFAULT_PRIOR_STD[1] for nm in free])
    n_prior = int(np.sum(np.isfinite(prior) & ~(prior >= NO_PRIOR_FACTOR * np.where(
        np.isfinite(default), default, np.inf))))
    if method == "nls":
        dof = 3 * m - N
        s2 = chi2_w / dof
        cov = sol.covariance * s2
        chi2 = chi2_w if sig is not None else None
        normalised = whitened / np.sqrt(s2)
    else:
        dof = 3 * m - (N - n_prior)
        cov = sol.covariance
        chi2 = sol.chi2
        normalised = sol.normalised
    stats = fit_statistics(sol, cov, free, chi2, dof, method, flag)
    # indices of the whitened identification Jacobian at the solution (sol.D up to column
    # scale, which the unit-column normalisation removes)
    ind = indices_from_singular_values(unit_column_singular_values(sol.D), 3 * m)
    res_test = rms_test = rms_test_before = None
    if (problem.test_theta is not None and problem.test_points is not None
            and len(problem.test_theta)):
        res_test = _predict(fitted, T_iw, problem.test_theta) - problem.test_points
        rms_test = _rms(res_test)
        rms_test_before = _rms(_predict(start, T_iw, problem.test_theta) - problem.test_points)
    js = problem.joint_sigma
    return PointCalibration(
        method=method, nominal=nominal, model=model, free=free,
        fixed=tuple(problem.fixed), defined=point_defined_names(nominal),
        values={nm: float(sol.phi[i]) for nm, i in zip(free, idx, strict=True)},
        corrections={nm: float(sol.phi[i] - start.vector[i])
                     for nm, i in zip(free, idx, strict=True)},
        residuals_before=before, residuals_after=after, residuals_test=res_test,
        rms_before=_rms(before), rms_after=_rms(after),
        rms_per_axis=np.sqrt(np.mean(after**2, axis=0)),
        rms_test=rms_test, rms_test_before=rms_test_before,
        condition_number=ind.condition_number, noise_amplification_index=ind.O4,
        observability=ind.as_dict(), singular_values=ind.singular_values, poses=m,
        theta_corrected=sol.theta if method == "ilm" else None,
        normalised_residuals=normalised, **stats,
        instrument_from_base=T_i0, instrument_from_working=T_iw,
        settings={"point_sigma_mm": None if sig is None else sig.tolist(),
                  "joint_sigma_rad": None if js is None
                  else np.broadcast_to(js, (problem.theta.shape[1],)).tolist(),
                  "prior_std": {nm: float(p) for nm, p in zip(free, prior, strict=True)}
                  if method == "ilm" else None,
                  "working_a0_mm": WORKING_A0_MM},
    )
