"""Identification from plane touches: nonlinear least squares (NLS) and the Implicit Loop Method.

One problem description (``PlaneProblem``), one entry point (``identify``), one result
(``Calibration``). Both methods run the same Gauss-Helmert engine (``planecal.core.solver``):
NLS is the special case without joint noise and without a prior.

The calibration equation (paper section 3.2.1): relative to frame -1 every touched tip point
satisfies p_z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_jacobian
from planecal.core.model import Model, canonical_vector
from planecal.core.planes import multi_plane_loop, normal_of
from planecal.core.problem import PlaneProblem, is_length
from planecal.core.solver import (
    LoopFunction,
    LoopProblem,
    LoopSolution,
    MemoLoop,
    Normal,
    blocked_r,
    blocked_residuals,
    is_blocked,
    normal_equations,
    row_loop,
    solve,
)
from planecal.errors import IdentifiabilityError, InputError
from planecal.identification.defaults import METHODS
from planecal.identification.observability import (
    clearly_identifiable,
    gram_clearly_identifiable,
    identifiability,
    indices,
    indices_from_r,
)

FloatArray = npt.NDArray[np.float64]

DEFAULT_PRIOR_STD = (2.0, 2e-3)  # mm, rad: the paper's 0.002 (rad, m)
NO_PRIOR_FACTOR = 1e4


@dataclass(frozen=True)
class ErrorDirection:
    """One column of V from the SVD of the scaled Jacobian D (paper section 5.3)."""

    singular_value: float
    remaining: float  # 1 / sqrt(s^2 + 1): fraction of the prior std that remains
    parameters: tuple[str, ...]
    weights: tuple[float, ...]


@dataclass(frozen=True)
class Calibration:
    """Result of ``identify``. Values in mm and rad.

    ``values``, ``corrections`` and ``std`` are keyed by the free parameter names.
    """

    method: str
    nominal: Model
    model: Model
    free: tuple[str, ...]
    fixed: tuple[str, ...]
    values: dict[str, float]
    corrections: dict[str, float]
    std: dict[str, float]
    covariance: FloatArray
    correlation: FloatArray
    residuals_before: FloatArray  # (m,) plane distance with the nominal model, mm
    residuals_after: FloatArray  # (m,) plane distance with the calibrated model, mm
    residuals_test: FloatArray | None
    rms_before: float
    rms_after: float
    rms_test: float | None
    rms_test_before: float | None
    chi2: float | None
    chi2_expected: float | None
    chi2_std: float | None
    chi2_region: tuple[float, float] | None
    chi2_verdict: str | None
    dof: int
    condition_number: float
    noise_amplification_index: float
    observability: dict[str, float]
    singular_values: FloatArray  # of the unit-column Jacobian at the solution
    iterations: int
    converged: bool
    message: str
    poses: int
    theta_corrected: FloatArray | None
    normalised_residuals: FloatArray  # (m,)
    error_directions: tuple[ErrorDirection, ...]
    high_correlations: tuple[tuple[str, str, float], ...]
    settings: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    planes: dict = field(default_factory=dict)  # label -> normal, offset_mm and their std
    rms_per_plane: dict = field(default_factory=dict)  # label -> RMS distance after, mm
    fixed_values: dict = field(default_factory=dict)  # held parameter -> value (mm, rad)
    # a blocked fit (core.solver.BLOCKED_ROWS): (N_all, N_all) K^T K of every parameter at
    # the solution over the fitted touches (mm^2/unit^2; the Jacobian itself is never held)
    gram_all: FloatArray | None = field(default=None, repr=False, compare=False)


def solution_phi(problem: PlaneProblem, cal: Calibration) -> FloatArray:
    """(N_all,) every parameter of ``problem`` at the calibration (held ones at their start)."""
    return problem.solution_phi(cal.values)


def plane_jacobian(model: Model, theta: FloatArray, free: tuple[str, ...]) -> FloatArray:
    """(m, N) d p_z / d free parameters at ``model`` (mm/mm, mm/rad)."""
    idx = [model.index(nm) for nm in free]
    return tip_jacobian(model.params, theta).d_params[:, 2, idx]


def chi2_region(dof: float, level: float = 0.99) -> tuple[float, float]:
    """Two-sided acceptance region of a chi-square with ``dof`` degrees of freedom."""
    return _chi2_region(float(dof), float(level))


@lru_cache(maxsize=256)
def _chi2_region(dof: float, level: float) -> tuple[float, float]:
    # deferred: scipy.special loads at the first chi-square, not at import (--help stays fast)
    from scipy.special import gammaincinv

    a = (1 - level) / 2  # scipy.stats.chi2.ppf(p, dof) is 2 gammaincinv(dof / 2, p)
    return float(2 * gammaincinv(dof / 2, a)), float(2 * gammaincinv(dof / 2, 1 - a))


def normal_quantile(p: float) -> float:
    """The standard normal quantile (``scipy.stats.norm.ppf(p)``, which is ``ndtri(p)``)."""
    from scipy.special import ndtri  # deferred, as in _chi2_region

    return float(ndtri(p))


DID_NOT_FIT_FACTOR = 3.0
"""A chi-square above this many times the upper end of its 99% region is no fit at all (a
wrong minimum, a wrong model or noise sigmas off by more than sqrt(3)): 'did not fit'."""


def did_not_fit(cal: Calibration) -> str | None:
    """Why ``cal`` is not a result (not converged, or chi-square far above its region), or
    None when it is one."""
    if not cal.converged:
        return f"the iteration did not converge ({cal.message})"
    if cal.chi2 is not None and cal.chi2_region is not None and \
            cal.chi2 > DID_NOT_FIT_FACTOR * cal.chi2_region[1]:
        return (f"chi-square {cal.chi2:.4g} is more than {DID_NOT_FIT_FACTOR:g} times the upper "
                f"end {cal.chi2_region[1]:.4g} of its 99% region (expected "
                f"{cal.chi2_expected:g}): a wrong minimum, a wrong nominal model, or noise "
                "sigmas far too small")
    return None


def chi2_verdict(chi2: float, dof: float, level: float = 0.99) -> str:
    """One sentence judging chi-square against its two-sided region."""
    lo, hi = chi2_region(dof, level)
    pct = f"{100 * level:g}%"
    if chi2 < lo:
        return (f"chi-square {chi2:.1f} is below its {pct} region [{lo:.1f}, {hi:.1f}] "
                f"(expected {dof:g}): the assumed noise sigmas are too large, or the data are "
                "more consistent than assumed.")
    if chi2 > hi:
        return (f"chi-square {chi2:.1f} is above its {pct} region [{lo:.1f}, {hi:.1f}] "
                f"(expected {dof:g}): the assumed noise sigmas are too small, the prior is "
                "too tight for the start model, or an effect is not modelled (outliers, "
                "backlash, a wrong plane).")
    return (f"chi-square {chi2:.1f} is inside its {pct} region [{lo:.1f}, {hi:.1f}] "
            f"(expected {dof:g}).")


def prior_vector(free: tuple[str, ...], given: dict[str, float] | None,
                 no_prior: tuple[str, ...] = ()) -> FloatArray:
    """(N,) ILM prior std of the free parameters (mm, rad): ``given`` where named, else
    infinite for ``no_prior`` names (set-up parameters a model estimates freely, e.g. the
    point model's instrument frame) and ``DEFAULT_PRIOR_STD`` by kind. One rule for the plane
    and the point model."""
    given = given or {}
    unknown = set(given) - set(free)
    if unknown:
        raise InputError(
            f"prior std given for {sorted(unknown)}, which are not free parameters "
            f"(free: {', '.join(free)})"
        )
    out = np.empty(len(free))
    for k, nm in enumerate(free):
        default = (np.inf if nm in no_prior else
                   DEFAULT_PRIOR_STD[0] if is_length(nm) else DEFAULT_PRIOR_STD[1])
        out[k] = given.get(nm, default)
    if np.any(out <= 0):
        raise InputError("every prior std must be positive (use inf for no prior)")
    return out


def check_jacobian(J: FloatArray, free: tuple[str, ...], *, sigma: float | None,
                   values: FloatArray | None = None,
                   length_mask: npt.NDArray[np.bool_] | None = None) -> None:
    """Raise ``IdentifiabilityError`` naming every direction the Jacobian ``J`` (rows,
    len(free)) cannot determine: the one identifiability check of the plane and the point
    model (``observability.identifiability``: relative singular value 1e-8 of the unit-column
    Jacobian; with ``sigma`` a one-std displacement beyond 1 m or 1 rad). The screen
    ``observability.clearly_identifiable`` (Gram matrix, same rule with a margin) vouches
    first; the full analysis runs only when it cannot."""
    lengths = (np.array([is_length(nm) for nm in free], dtype=bool) if length_mask is None
               else length_mask)
    if clearly_identifiable(J, sigma=sigma, length_mask=lengths):
        return
    ident = identifiability(J, free, values=values, sigma=sigma, length_mask=lengths)
    if not ident.ok:
        raise IdentifiabilityError(ident.message(), [d.__dict__ for d in ident.null_directions])


def check_identifiable(problem: PlaneProblem, phi: FloatArray | None = None,
                       sigma: float | None = None) -> None:
    """Raise ``IdentifiabilityError`` naming every direction the data cannot determine.

    The Jacobian is taken at ``phi`` (all parameters; default: the problem's start) with its
    component
    along the current residual removed. The plane constraint is homogeneous in the lengths:
    scaling every length by (1 + e) changes p_z into (1 + e) p_z, so J v_scale = r exactly.
    That direction is "observed" only through the misfit of the current model, never
    through the geometry (at the truth, with exact data, it is an exact null vector).
    Projecting r out of J removes this spurious information and nothing else worth
    having (one of m >> N dimensions).
    """
    _check_identifiable(problem, phi, sigma, None)


def _check_identifiable(problem: PlaneProblem, phi: FloatArray | None, sigma: float | None,
                        loop: LoopFunction | None) -> None:
    """``check_identifiable`` with the loop function given (``identify`` passes its memo).

    The full analysis (``observability.identifiability``, which names the null directions)
    runs only when the screen ``observability.clearly_identifiable`` cannot vouch for the
    verdict; the screen uses the same rule, with a margin, on the Gram matrix alone.
    """
    phi = problem.phi_bar if phi is None else phi
    sigma = problem.plane_sigma if sigma is None else sigma
    J, _ = problem.projected_jacobian(phi, loop)
    check_jacobian(J, problem.free, sigma=sigma, values=phi[problem.free_index()],
                   length_mask=problem.length_mask())


def _check_identifiable_blocked(problem: PlaneProblem, phi: FloatArray, sigma: float | None,
                                loop: LoopFunction,
                                gram: tuple[FloatArray, FloatArray, float]) -> None:
    """``_check_identifiable`` of a blocked fit (``solver.BLOCKED_ROWS``): the screen on the
    Gram matrix of the projected Jacobian, J_p^T J_p = J^T J - (J^T r)(r^T J) / r^T r, from
    ``gram`` = (J^T J, J^T r, r^T r) at ``phi`` (the fit's own normal equations, by blocks).
    Where the screen cannot vouch, the full analysis runs on the whole Jacobian (and names
    the directions)."""
    sigma = problem.plane_sigma if sigma is None else sigma
    G, t, ee = gram
    Gp = G - np.outer(t, t) / ee if ee > 0 else G
    if not gram_clearly_identifiable(Gp, problem.count, sigma=sigma,
                                     length_mask=problem.length_mask()):
        _check_identifiable(problem, phi, sigma, loop)


def _raw_gram(normal: Normal, sigma_y: float) -> tuple[FloatArray, FloatArray, float]:
    """(J^T J, J^T r, r^T r) of the unwhitened distances from a plane fit's whitened normal
    equations (W = 1 / sigma_y)."""
    w2 = sigma_y**2
    return normal.G * w2, normal.t * w2, normal.ee * w2


def identifiability_of(problem: PlaneProblem, phi: FloatArray | None = None,
                       sigma: float | None = None):
    """``observability.Identifiability`` of the problem's free parameters at ``phi``.

    The Jacobian's component along the current residual is removed first (see
    ``check_identifiable``).
    """
    phi = problem.phi_bar if phi is None else phi
    J, _ = problem.projected_jacobian(phi)
    return identifiability(J, problem.free, values=phi[problem.free_index()],
                           sigma=problem.plane_sigma if sigma is None else sigma,
                           length_mask=problem.length_mask())


def identify(problem: PlaneProblem, *, method: str = "nls", max_iter: int = 50,
             xtol: float = 1e-10, check_rank: bool = True,
             correlation_flag: float = 0.95, start: FloatArray | None = None,
             warm: FloatArray | None = None) -> Calibration:
    """Calibrate from plane touches.

    Parameters
    ----------
    problem : PlaneProblem
    method : {'nls', 'ilm'}
        ``'nls'``: Gauss-Newton on the plane distances, covariance s^2 (J^T J)^-1 with
        s^2 = RSS / (P - N). ``'ilm'``: the Implicit Loop Method with joint noise, plane noise
        and a prior; covariance Sigma_phi^1/2 (D^T D + I)^-1 Sigma_phi^1/2 (paper eq. 7).
    max_iter, xtol
        Iteration limit and step tolerance of the Gauss-Helmert engine.
    check_rank : bool
        Check identifiability before solving (default). Never disable it for user data.
    correlation_flag : float
        Pairs with |rho| above this are listed in ``high_correlations``.
    start : (N_all,) or None
        Where the iteration starts (default: the nominal ``problem.phi_bar``, against which
        the corrections are reported). Only without a prior (NLS, or ILM with every prior
        std infinite): with a prior the start is its mean.
    warm : (N_all,) or None
        A warm start (``solver.LoopProblem.phi_start``): only where the iteration starts.
        The rank check, the corrections and the prior stay at ``problem.phi_bar``; the
        solution is the same as without it to the stopping tolerance, in fewer steps (the
        guard's folds start at the full fit's solution).
    """
    if method not in METHODS:
        raise InputError(f"method '{method}' is not one of {', '.join(METHODS)}")
    model = problem.model
    theta = np.asarray(problem.theta, dtype=float)
    m, n = theta.shape
    if n != model.n_joints:
        raise InputError(f"touches have {n} joints but the model has {model.n_joints}")
    free = problem.free
    N = len(free)
    if method == "ilm" and not problem.plane_sigma:
        raise InputError("ILM needs the plane/probe noise sigma (option plane_sigma)")
    if m <= N and method == "nls":
        raise InputError(
            f"{m} touches cannot determine {N} free parameters: NLS needs more touches than "
            f"free parameters (at least {N + 1}; the paper uses 100)"
        )
    g_loop = MemoLoop(problem.loop())  # each (phi, theta) evaluated once per call
    js = problem.joint_sigma
    # a fit the solver blocks (solver.BLOCKED_ROWS; plane touches, with or without joint
    # noise): the checks run on Gram matrices too
    blocked = is_blocked(m) and row_loop(g_loop, 0, 1) is not None
    phi0 = problem.phi_bar if start is None else np.asarray(start, dtype=float)
    idx = problem.free_index()
    sigma_y = np.array([float(problem.plane_sigma or 1.0)])  # ILM: given (checked above)
    start_nq = None  # a blocked fit's normal equations at the start: the check's and the fit's
    if check_rank and blocked:
        start_nq = normal_equations(g_loop, phi0, theta, idx, np.zeros((m, 1)), sigma_y)
        _check_identifiable_blocked(problem, phi0, None, g_loop,
                                    _raw_gram(start_nq, float(sigma_y[0])))
    elif check_rank:
        _check_identifiable(problem, None if start is None else np.asarray(start), None, g_loop)

    if method == "nls":
        sigma_theta = np.zeros(n)
        prior = np.full(N, np.inf)
    else:
        sigma_theta = np.zeros(n) if js is None else np.broadcast_to(
            np.asarray(js, dtype=float), (n,)).copy()
        prior = prior_vector(free, problem.prior_std)
        if start is not None and np.any(np.isfinite(prior)):
            raise InputError("a separate start is for a fit without a prior; with a prior, "
                             "ILM starts at its prior mean")

    loop = LoopProblem(
        g=g_loop, phi_bar=problem.phi_bar if start is None else np.asarray(start),
        free=idx, theta_bar=theta,
        y_bar=np.zeros((m, 1)), sigma_theta=sigma_theta, sigma_y=sigma_y, prior_std=prior,
        phi_start=None if warm is None or start is not None else np.asarray(warm, dtype=float),
    )
    sol = canonical_solution(model, solve(
        loop, max_iter=max_iter, xtol=xtol, directions=method == "ilm",
        start_normal=start_nq if warm is None or start is not None else None), idx)
    if check_rank:  # again at the solution, with the noise level the fit shows
        rms = float(np.sqrt(np.mean(sol.misclosure**2)))
        sig = problem.plane_sigma or max(rms, 1e-12)
        if sol.blocked and sol.normal is not None:
            _check_identifiable_blocked(problem, sol.phi, sig, g_loop,
                                        _raw_gram(sol.normal, float(sigma_y[0])))
        else:
            _check_identifiable(problem, sol.phi, sig, g_loop)
    return _result(problem, method, sol, free, idx, prior, correlation_flag, g_loop,
                   None if start_nq is None or start is not None else start_nq.e[:, 0])


def canonical_solution(nominal: Model, sol: LoopSolution, idx: npt.NDArray[np.intp],
                       fixed_rows: tuple[int, ...] = ()) -> LoopSolution:
    """``sol`` mapped to the kinematically equivalent parameters nearest ``nominal``.

    Angles are wrapped to within pi of nominal, and a joint offset more than pi/2 away is
    replaced by its equivalent (offset + pi, a, alpha, beta negated, next offset - pi;
    ``core.model.canonical_vector``). The covariance and the error directions follow the
    sign changes. ``idx`` are the free parameters' positions in the full vector (robot
    parameters first); ``fixed_rows`` are rows never flipped (the point model's instrument
    frame).
    """
    n_robot = nominal.vector.size
    movable = np.zeros(n_robot, dtype=bool)
    movable[idx[idx < n_robot]] = True
    for j in fixed_rows:
        movable[5 * j:5 * j + 5] = False
    vec, sign = canonical_vector(nominal, sol.phi[:n_robot], movable)
    if np.array_equal(vec, sol.phi[:n_robot]):
        return sol
    phi = sol.phi.copy()
    phi[:n_robot] = vec
    full = np.ones(sol.phi.size)
    full[:n_robot] = sign
    s = full[idx]
    nq = sol.normal
    return replace(sol, phi=phi, covariance=sol.covariance * np.outer(s, s),
                   D=sol.D * s[None, :], right_vectors=sol.right_vectors * s[:, None],
                   r_factor=None if sol.r_factor is None else sol.r_factor * s[None, :],
                   normal=None if nq is None else replace(
                       nq, G=nq.G * np.outer(s, s), t=nq.t * s,
                       G_all=None if nq.G_all is None else nq.G_all * np.outer(full, full)))


def fit_statistics(sol: LoopSolution, cov: FloatArray, free: tuple[str, ...],
                   chi2: float | None, dof: int, method: str, flag: float) -> dict:
    """The statistics every calibration result carries, as ``Calibration`` field values.

    From the covariance (mm, rad): ``std``, ``correlation`` and the pairs with |rho| above
    ``flag``; the chi-square fields and verdict (when ``chi2`` is given); for ILM the error
    directions of the scaled Jacobian (paper section 5.3); warnings for no convergence and
    a chi-square outside its 99% region.
    """
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    iu, ju = np.nonzero(np.triu(np.abs(corr) > flag, 1))  # row-major: (i, j), i < j
    high = tuple((free[i], free[j], float(corr[i, j])) for i, j in zip(iu, ju, strict=True))
    directions: list[ErrorDirection] = []
    if method == "ilm":
        for k, s in enumerate(sol.singular_values):
            vk = sol.right_vectors[:, k]
            order = np.argsort(-np.abs(vk))
            keep = [i for i in order if abs(vk[i]) >= 0.3] or [int(order[0])]
            directions.append(ErrorDirection(
                singular_value=float(s), remaining=float(1 / np.sqrt(s**2 + 1)),
                parameters=tuple(free[i] for i in keep),
                weights=tuple(float(vk[i]) for i in keep)))
    verdict = chi2_verdict(chi2, dof) if chi2 is not None else None
    warnings: list[str] = []
    if not sol.converged:
        warnings.append(f"the iteration did not converge: {sol.message}")
    if verdict is not None and "inside" not in verdict:
        warnings.append(verdict)
    has = chi2 is not None
    return {
        "std": {nm: float(v) for nm, v in zip(free, std, strict=True)},
        "covariance": cov, "correlation": corr, "high_correlations": high,
        "error_directions": tuple(directions),
        "chi2": chi2, "chi2_expected": float(dof) if has else None,
        "chi2_std": float(np.sqrt(2 * dof)) if has else None,
        "chi2_region": chi2_region(dof) if has else None,
        "chi2_verdict": verdict, "dof": dof,
        "iterations": sol.iterations, "converged": sol.converged, "message": sol.message,
        "warnings": tuple(warnings),
    }


def _result(problem: PlaneProblem, method: str, sol: LoopSolution, free: tuple[str, ...],
            idx: npt.NDArray[np.intp], prior: FloatArray, flag: float,
            loop: LoopFunction | None = None,
            before: FloatArray | None = None) -> Calibration:
    nominal = problem.model
    n_robot = nominal.vector.size
    phi_bar = problem.phi_bar
    model = nominal.with_vector(sol.phi[:n_robot], name=f"{nominal.name} (calibrated, {method})")
    theta = problem.theta
    m, N = theta.shape[0], len(free)
    loop = problem.loop() if loop is None else loop
    if before is None:  # the distances at the start (given when the rank check had them)
        before = (blocked_residuals(loop, phi_bar, theta) if sol.blocked
                  else loop(phi_bar, theta)[0])[:, 0]
    after = sol.misclosure[:, 0]
    rss = float(after @ after)
    # A prior 1e4 times wider than the default counts as "no prior" for the degrees of
    # freedom: the paper's Sigma_phi -> infinity (1e5 x) reconstruction of NLS, expected P*C - N.
    default = np.where(problem.length_mask(), DEFAULT_PRIOR_STD[0], DEFAULT_PRIOR_STD[1])
    n_prior = int(np.sum(np.isfinite(prior) & (prior < NO_PRIOR_FACTOR * default)))
    sigma = problem.plane_sigma
    if method == "nls":
        dof = m - N
        s2 = rss / dof
        cov = sol.covariance * s2 / (sigma or 1.0) ** 2
        chi2 = rss / sigma**2 if sigma else None
        normalised = after / np.sqrt(s2)
    else:
        dof = m - (N - n_prior)
        cov = sol.covariance
        chi2 = sol.chi2
        normalised = sol.normalised[:, 0]
    stats = fit_statistics(sol, cov, free, chi2, dof, method, flag)
    exact = problem.joint_sigma is None or method == "nls" or not np.any(problem.joint_sigma)
    if sol.blocked and sol.r_factor is not None and exact:
        # the fit never held the Jacobian; with exact joints D = K S / sigma has J's unit
        # columns, so its factor gives J's indices
        ind = indices_from_r(sol.r_factor, m)
    elif sol.blocked and sol.normal is not None:  # joint noise: D is whitened per touch
        ind = indices_from_r(blocked_r(loop, sol.phi, theta, idx, np.zeros((m, 1)),
                                       np.ones(1), sol.normal.G), m)
    else:
        ind = indices(loop(sol.phi, theta)[1][:, 0, idx])
    rms_test = rms_test_before = None
    res_test = None
    if problem.test_theta is not None and len(problem.test_theta):
        tp = problem.test_plane_of
        tp = np.zeros(len(problem.test_theta), dtype=np.intp) if tp is None else np.asarray(tp)
        tloop = multi_plane_loop(nominal.params.shape, tp, problem.planes)
        res_test = tloop(sol.phi, problem.test_theta)[0][:, 0]
        rms_test = float(np.sqrt(np.mean(res_test**2)))
        rms_test_before = float(np.sqrt(np.mean(tloop(phi_bar, problem.test_theta)[0] ** 2)))
    plane_of = (np.zeros(m, dtype=np.intp) if problem.plane_of is None
                else np.asarray(problem.plane_of, dtype=np.intp))
    labels = ("reference",) + tuple(sp.label for sp in problem.planes)
    rms_per_plane = {labels[k]: float(np.sqrt(np.mean(after[plane_of == k] ** 2)))
                     for k in range(len(labels)) if np.any(plane_of == k)}
    planes_out = {}
    for k, sp in enumerate(problem.planes):
        b = n_robot + 3 * k
        u, v, e = sol.phi[b:b + 3]
        n_hat = normal_of(sp, u, v)[0]
        var = [cov[free.index(nm), free.index(nm)] if nm in free else 0.0 for nm in sp.names()]
        planes_out[sp.label] = {"normal": n_hat.tolist(), "offset_mm": float(e),
                                "std_normal_rad": float(np.sqrt(var[0] + var[1])),
                                "std_offset_mm": float(np.sqrt(var[2]))}
    return Calibration(
        method=method, nominal=nominal, model=model, free=free,
        fixed=tuple(nm for nm in problem.names if nm not in free and (
            nm in problem.fixed or nm in nominal.fixed
            or any(nm in sp.held() for sp in problem.planes))),
        values=dict(zip(free, sol.phi[idx].tolist(), strict=True)),
        corrections=dict(zip(free, (sol.phi[idx] - phi_bar[idx]).tolist(), strict=True)),
        residuals_before=before, residuals_after=after, residuals_test=res_test,
        rms_before=float(np.sqrt(np.mean(before**2))), rms_after=float(np.sqrt(rss / m)),
        rms_test=rms_test, rms_test_before=rms_test_before,
        condition_number=ind.condition_number, noise_amplification_index=ind.O4,
        observability=ind.as_dict(), singular_values=ind.singular_values, poses=m,
        theta_corrected=sol.theta if method == "ilm" else None,
        normalised_residuals=normalised, **stats,
        settings={"plane_sigma_mm": sigma,
                  "joint_sigma_rad": None if problem.joint_sigma is None
                  else np.broadcast_to(problem.joint_sigma, (theta.shape[1],)).tolist(),
                  "prior_std": {nm: float(p) for nm, p in zip(free, prior, strict=True)}
                  if method == "ilm" else None},
        planes=planes_out, rms_per_plane=rms_per_plane,
        fixed_values={nm: float(phi_bar[problem.index(nm)]) for nm in problem.fixed},
        gram_all=None if sol.normal is None or sol.normal.G_all is None
        else sol.normal.G_all * float(sigma or 1.0) ** 2,
    )
