"""A prior from manufacturing tolerances, and its scale from the touches alone (evidence).

Plane touches see the robot only through distances to planes whose poses are unknown. They
cannot see the robot's scale, and they see some combinations of lengths and plane offsets
only weakly: unconstrained least squares on real data moves lengths by centimetres
(issue 13: a2, a3, d7 and d0 by +14 mm, std 7-15 mm) to soak up effects no kinematic model
has (a non-spherical ball, compliance), and the robot gets worse in 3-D. A real robot does
not err that way. Its links are machined to about 0.1 mm and its twists to about 0.1 mrad,
while its joint zeros (encoder offsets, mastering) are typically off by a few mrad. That
knowledge is a prior, and the MAP (ILM) estimate with it is the Bayesian answer.

Parameter groups of an identification model (``core.model``) and of a plane problem:

- ``setup``: row 0 (frame -1, the reference plane, to frame 0 on axis 1), ``gamma1`` (rotation
  of frame 0 about axis 1: the plane's orientation about it, plus joint 1's zero), and every
  extra plane's ``u, v, e``. The set-up is unknown, so these parameters get no prior (inf).
- ``offset``: ``gamma_j``, j = 2..n: joint zeros (``gamma_n`` also holds the tool point's
  angle about the last axis: with the probe ``a_n`` off that axis its std is the joint
  zero's and ``tool_mm / |a_n|`` in quadrature). In the perpendicular base case ``d1``
  carries the reference plane's height and is a set-up parameter.
- ``length``: ``d_j``, ``a_j``, j = 1..n-1: machined link lengths.
- ``twist``: ``alpha_j``, ``beta_j``, j = 1..n-1: machined axis angles.
- ``tool``: ``d_n``, ``a_n``: the probe (ball centre) on the last link, a part made and
  mounted by the user, known less well than the robot's own links.

Default tolerances (``Tolerances()``): joint zeros 3 mrad (0.17 deg: the mastering accuracy
of an industrial arm is of order 0.1-0.2 deg), link lengths 0.1 mm (machining), twists
0.1 mrad (0.06 mm over a 600 mm link), probe 1 mm (a user-made part). On the Motoman data
(FINDINGS.md of issue 13) the 3-D result is insensitive to the joint-zero std (1-10 mrad)
and degrades once lengths/twists are allowed 0.2 mm / 0.3 mrad or more: the touches then
explain unmodelled effects with lengths. ``evidence_scale`` (type-II maximum likelihood,
linearised) is provided as a diagnostic; on real data it is fooled by the same unmodelled
effects and prefers loose length priors, so it does not set the default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model, parse_name
from planecal.core.problem import PlaneProblem, is_length
from planecal.identification.identify import (
    DEFAULT_PRIOR_STD,
    NO_PRIOR_FACTOR,
    Calibration,
    identify,
)

FloatArray = npt.NDArray[np.float64]

GROUPS = ("setup", "offset", "length", "twist", "tool")


@dataclass(frozen=True)
class Tolerances:
    """One-sigma manufacturing tolerances of a serial robot (mm, rad).

    ``inf`` for any group means no prior on it; ``setup`` is always inf by default.
    """

    offset_rad: float = 3e-3
    length_mm: float = 0.1
    twist_rad: float = 0.1e-3
    tool_mm: float = 1.0
    setup: float = math.inf

    def scaled(self, factor: float) -> Tolerances:
        """Every robot tolerance (not the set-up) multiplied by ``factor``."""
        return Tolerances(self.offset_rad * factor, self.length_mm * factor,
                          self.twist_rad * factor, self.tool_mm * factor, self.setup)

    def std_of(self, group: str) -> float:
        return {"setup": self.setup, "offset": self.offset_rad, "length": self.length_mm,
                "twist": self.twist_rad, "tool": self.tool_mm}[group]


def parameter_group(name: str, model: Model) -> str:
    """Group of a parameter name (see the module docstring): setup, offset, length, twist, tool."""
    head, dot, kind = name.rpartition(".")
    if dot and head and kind in ("u", "v", "e"):
        return "setup"
    k, j = parse_name(name)
    n = model.n_joints
    if j == 0 or (j == 1 and k == "gamma"):
        return "setup"
    if j == 1 and k == "d" and model.conventions[0] == "hayati":
        return "setup"  # perpendicular case: d1 carries the reference plane's height
    if k == "gamma":
        return "offset"
    if j == n:
        return "tool" if k in ("d", "a") else "twist"
    return "length" if k in ("d", "a") else "twist"


def tolerance_prior(model: Model, free: tuple[str, ...],
                    tolerances: Tolerances | None = None, *,
                    wide_setup: bool = True) -> dict[str, float]:
    """Prior std per free parameter (mm, rad) from ``tolerances``.

    An infinite tolerance becomes, with ``wide_setup``, ``NO_PRIOR_FACTOR`` (1e4) times the
    ILM default (20 m, 20 rad): no prior in effect and in the chi-square's degrees of freedom
    (``identification.identify``), but an exactly undeterminable set-up direction (exactly parallel
    planes in simulated data) stays at its start instead of drifting. ``wide_setup=False``
    keeps ``inf``.
    """
    tol = Tolerances() if tolerances is None else tolerances
    out = {}
    n = model.n_joints
    a_n = abs(float(model.params[n, 2]))
    for nm in free:
        v = tol.std_of(parameter_group(nm, model))
        if nm == f"gamma{n}" and a_n > 1.0:
            # the probe off the last axis by a_n: its angle about the axis is the joint zero
            # and the probe's own placement (tool_mm over its lever a_n), in quadrature
            v = math.hypot(v, tol.tool_mm / a_n)
        if wide_setup and math.isinf(v):
            v = NO_PRIOR_FACTOR * DEFAULT_PRIOR_STD[0 if is_length(nm) else 1]
        out[nm] = v
    return out


# ---------------------------------------------------------------------------------------
# evidence (type-II maximum likelihood) of the prior scale and the plane noise
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Evidence:
    """Linearised log marginal likelihood of the touches (restricted: set-up integrated out).

    ``scale`` multiplies every finite prior std; ``sigma_mm`` is the plane noise.
    """

    scale: float
    sigma_mm: float
    log_evidence: float


def log_evidence(J: FloatArray, r: FloatArray, prior_std: FloatArray, sigma: float) -> float:
    """Restricted log marginal likelihood of residuals ``r`` (m,) under a Gaussian prior.

    Linear model ``r = J delta + e``, ``e ~ N(0, sigma^2 I)``, ``delta_k ~ N(0, prior_std_k^2)``
    where the std is finite, flat (integrated out, REML) where it is ``inf``. ``J`` (m, N) in
    mm per mm or rad. Returns ``-0.5 [r'^T C'^-1 r' + log det C' + m' log 2 pi]`` with
    ``C' = Q^T (J_p P J_p^T + sigma^2 I) Q``, Q an orthonormal basis of the complement of the
    flat columns (m' = m - their rank).
    """
    J = np.asarray(J, dtype=float)
    r = np.asarray(r, dtype=float)
    p = np.asarray(prior_std, dtype=float)
    flat = ~np.isfinite(p)
    m = r.size
    if flat.any():
        U, s, _ = np.linalg.svd(J[:, flat], full_matrices=True)
        rank = int(np.sum(s > s[0] * 1e-10)) if s.size else 0
        Q = U[:, rank:]
    else:
        Q = np.eye(m)
    Jp = Q.T @ J[:, ~flat]
    rq = Q.T @ r
    C = (Jp * p[~flat] ** 2) @ Jp.T + sigma**2 * np.eye(Q.shape[1])
    L = np.linalg.cholesky(C)
    z = np.linalg.solve(L, rq)
    return float(-0.5 * (z @ z + 2 * np.sum(np.log(np.diag(L)))
                         + Q.shape[1] * np.log(2 * np.pi)))


def evidence_scale(J: FloatArray, r: FloatArray, prior_std: FloatArray, *,
                   scales: FloatArray | None = None, sigmas: FloatArray | None = None
                   ) -> tuple[Evidence, FloatArray]:
    """Grid search of the prior scale and plane noise maximising ``log_evidence``.

    Returns the best ``Evidence`` and the (len(scales), len(sigmas)) table of log evidence.
    Defaults: scales 10^(-1.5 .. 2) (29 values), sigmas 0.01 .. 1 mm (log-spaced, 41).
    """
    scales = np.logspace(-1.5, 2, 29) if scales is None else np.asarray(scales, dtype=float)
    sigmas = np.logspace(-2, 0, 41) if sigmas is None else np.asarray(sigmas, dtype=float)
    p = np.asarray(prior_std, dtype=float)
    table = np.array([[log_evidence(J, r, p * k, s) for s in sigmas] for k in scales])
    i, j = np.unravel_index(int(np.argmax(table)), table.shape)
    return Evidence(float(scales[i]), float(sigmas[j]), float(table[i, j])), table


# ---------------------------------------------------------------------------------------
# MAP calibration with the tolerance prior, plane noise from the data
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TolerancePriorFit:
    """Result of ``calibrate_with_tolerances``.

    Attributes
    ----------
    calibration : planecal.identify.Calibration (method 'ilm')
    problem : PlaneProblem as solved (prior_std and plane_sigma set)
    sigma_mm : float
        Plane noise used: given, or estimated so that chi-square equals its expectation.
    sigma_iterations : int
    prior_std : dict name -> std (mm, rad; inf = no prior)
    """

    calibration: Calibration
    problem: PlaneProblem
    sigma_mm: float
    sigma_iterations: int
    prior_std: dict


SIGMA_FLOOR_MM = 1e-3
"""Smallest plane noise the variance-component iteration may reach (mm): 1 um, far below any
probing repeatability; it keeps the iteration well scaled on exact simulated data."""


def calibrate_with_tolerances(problem: PlaneProblem, tolerances: Tolerances | None = None, *,
                              sigma: float | None = None, max_iter: int = 50,
                              sigma_iter: int = 10, rtol: float = 0.01,
                              warm: FloatArray | None = None) -> TolerancePriorFit:
    """MAP (ILM) calibration of a plane problem with the tolerance prior.

    ``sigma`` (mm) is the plane noise; if None it is estimated from the touches by the
    variance-component iteration ``sigma <- sigma sqrt(chi2 / E[chi2])`` (start: the RMS of
    the nominal residuals), until chi-square is within ``rtol`` of its expectation. The
    residuals of a real robot are dominated by what no kinematic model holds (the ball's
    shape, compliance), not by the 0.02 mm repeatability: this sigma says how much of the
    misfit the prior lets the robot parameters explain.

    ``warm`` (N_all,): a warm start for the first fit (``identify``'s ``warm``); each later
    fit of the iteration then starts at the one before. The same fit to the stopping
    tolerance, in fewer steps (the guard's folds).
    """
    prior = tolerance_prior(problem.model, problem.free, tolerances)
    if sigma is not None:
        pb = replace(problem, prior_std=prior, plane_sigma=float(sigma))
        cal = identify(pb, method="ilm", max_iter=max_iter, check_rank=False, warm=warm)
        return TolerancePriorFit(cal, pb, float(sigma), 0, prior)
    r0 = problem.loop()(problem.phi_bar, problem.theta)[0][:, 0]
    s = max(float(np.sqrt(np.mean(r0**2))), SIGMA_FLOOR_MM)
    it = 0
    while True:
        pb = replace(problem, prior_std=prior, plane_sigma=s)
        cal = identify(pb, method="ilm", max_iter=max_iter, check_rank=False, warm=warm)
        if warm is not None:
            warm = pb.solution_phi(cal.values)
        assert cal.chi2 is not None and cal.chi2_expected is not None  # ILM always has them
        ratio = cal.chi2 / cal.chi2_expected
        it += 1
        if abs(ratio - 1) < rtol or it >= sigma_iter or s <= SIGMA_FLOOR_MM:
            if s <= SIGMA_FLOOR_MM and ratio < 1 - rtol:
                cal = replace(cal, warnings=cal.warnings + (
                    f"the plane noise estimate reached its floor ({SIGMA_FLOOR_MM:g} mm) with "
                    f"chi-square {cal.chi2:.3g} still below its expectation "
                    f"{cal.chi2_expected:g}: the touches are fitted exactly (simulated, "
                    "noise-free data?); the reported std assume that floor and are too small "
                    "along the directions the prior, not the data, determines",))
            return TolerancePriorFit(cal, pb, s, it, prior)
        s = max(s * float(np.sqrt(ratio)), SIGMA_FLOOR_MM)
