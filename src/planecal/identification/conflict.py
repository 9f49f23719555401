"""Prior-data conflict, and the weight of the touches that resolves it.

A MAP calibration combines the touches with a prior (the manufacturing tolerances,
``identification.priors``). The combination is only as right as the weight each side gets.
The touches' weight comes from their misfit: with the plane noise estimated, every touch
counts as one independent measurement with that noise. On a real robot that misfit is
unmodelled error (compliance, gear errors, a probe that is not a sphere: the Motoman's
touches scatter 0.48 mm about any kinematic model, against a 0.02 mm repeatability), and
unmodelled error is a smooth function of the pose: touches within about 40 deg of joint
motion share it (measured on the Motoman run 1: residual correlation 0.3-0.45 below 40 deg,
about 0 beyond 80). m such touches carry far less than m independent measurements, so
directions that the touches see only weakly (an effect on the normal distances that is
nearly affine on each plane: the shoulder and elbow offsets over a flat patch of workspace)
are set by the shared unmodelled error, not by the robot.

The prior-data conflict check (Evans & Moshonov 2006, "Checking for prior-data conflict",
Bayesian Analysis 1(4)) sees that, without any ground truth. Under the model, the MAP
correction delta = theta_hat - theta_prior, in prior units q = delta / sigma_prior, has the
prior-predictive covariance A = I - Sigma_post (Sigma_post in prior units). In the
weakly-informed subspace (the eigen-directions of A with eigenvalue a between
``WEAK_MIN`` and ``WEAK_MAX``: the touches reduce the prior variance by less than 75%),

    M = sum_i (v_i^T q)^2 / a_i  ~  chi-square(dof = number of such directions).

A large M means the touches moved weakly-seen parameters further than their information
allows. ``weigh_touches`` then lowers the touches' weight: the plane noise behind the
information becomes k sigma (the touches count as m / k^2 independent ones), with k the
smallest factor for which M equals its expectation dof (a moment estimate of the data's
variance factor from the prior group, as in Helmert's variance-component estimation with
the prior held as the reference: the tolerances are physical knowledge; the touches' worth
is what the unmodelled error puts in doubt). The test runs at ``CONFLICT_LEVEL``; without a
conflict (white noise, a correct noise model: every simulation of the paper) nothing
changes.

Units: mm and rad.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.identification.identify import DEFAULT_PRIOR_STD, NO_PRIOR_FACTOR, Calibration
from planecal.identification.priors import parameter_group

FloatArray = npt.NDArray[np.float64]

CONFLICT_LEVEL = 0.01
"""The prior-data conflict test's level: M beyond the 99% quantile of its chi-square."""
WEAK_MAX = 0.75
"""Largest variance reduction a of a weakly-informed direction (posterior/prior std above
0.5, the issue's 'posterior/prior > 0.5')."""
WEAK_MIN = 0.01
"""Smallest: below 1% the touches do not see the direction at all and its shift is zero."""
TEMPER_MAX = 10.0
"""Largest weight factor k: the touches worth 1% of their count. A conflict that needs more
is not resolved by weighting: the calibration is kept nominal (``identification.pipeline``)."""
AT_FAULT_CONTRIBUTION = 6.63
"""A weak direction whose own term of M exceeds the 99% point of chi-square(1) names its
parameters as the ones at fault."""


@dataclass(frozen=True)
class ParameterConflict:
    """One robot parameter under the prior.

    z : correction / prior std. r : posterior std / prior std (near 1: the touches barely see
    it). shift_z : correction / sqrt(prior var - posterior var), its size against what the
    model lets it move (prior predictive).
    """

    name: str
    z: float
    r: float
    shift_z: float


@dataclass(frozen=True)
class PriorConflict:
    """The prior-data conflict of a calibration (module docstring).

    statistic : M over the weakly-informed directions; dof : their number; p_value :
    P(chi2_dof > M); parameters : every robot parameter with a finite prior; at_fault : the
    parameters of the weak directions that carry the conflict (largest first).
    """

    statistic: float
    dof: int
    p_value: float
    parameters: tuple[ParameterConflict, ...]
    at_fault: tuple[str, ...]

    @property
    def fires(self) -> bool:
        return self.dof > 0 and self.p_value < CONFLICT_LEVEL

    @property
    def ratio(self) -> float:
        """M / dof (1 at its expectation)."""
        return self.statistic / self.dof if self.dof else 0.0

    def as_dict(self) -> dict:
        return {"statistic": self.statistic, "dof": self.dof, "p_value": self.p_value,
                "fires": self.fires, "level": CONFLICT_LEVEL, "at_fault": list(self.at_fault),
                "parameters": [{"name": p.name, "z": p.z, "r": p.r, "shift_z": p.shift_z}
                               for p in self.parameters]}


def _robot_prior(cal: Calibration) -> tuple[list[str], FloatArray]:
    """The free robot parameters with a finite prior of tolerance size, and that prior."""
    prior = (cal.settings or {}).get("prior_std") or {}
    names, std = [], []
    model = cal.nominal
    for nm in cal.free:
        p = prior.get(nm)
        if p is None or not math.isfinite(p) or nm not in model.names:
            continue
        if parameter_group(nm, model) == "setup":
            continue
        wide = NO_PRIOR_FACTOR * DEFAULT_PRIOR_STD[0 if nm[0] in "ad" and
                                                    not nm.startswith("alpha") else 1]
        if p >= wide:
            continue
        names.append(nm)
        std.append(p)
    return names, np.array(std, dtype=float)


def prior_conflict(cal: Calibration) -> PriorConflict | None:
    """The prior-data conflict of ``cal`` (module docstring), or None without a finite prior
    on any robot parameter (NLS, ILM without a prior)."""
    names, p = _robot_prior(cal)
    if not names:
        return None
    ix = [cal.free.index(nm) for nm in names]
    q = np.array([cal.corrections[nm] for nm in names]) / p
    post = cal.covariance[np.ix_(ix, ix)] / np.outer(p, p)
    A = np.eye(len(names)) - post
    A = 0.5 * (A + A.T)
    a, V = np.linalg.eigh(A)
    weak = (a > WEAK_MIN) & (a < WEAK_MAX)
    c = V[:, weak].T @ q
    terms = c**2 / a[weak]
    M = float(np.sum(terms))
    dof = int(weak.sum())
    from scipy.special import chdtrc  # here, not at the top: --help stays light

    pval = float(chdtrc(dof, M)) if dof else 1.0
    r = np.sqrt(np.clip(np.diag(post), 0.0, None))
    var_shift = np.clip(np.diag(A), 1e-12, None)
    params = tuple(ParameterConflict(nm, float(q[k]), float(r[k]),
                                     float(q[k] / np.sqrt(var_shift[k])))
                   for k, nm in enumerate(names))
    fault: list[str] = []
    Vw = V[:, weak]
    for i in np.argsort(-terms):
        if terms[i] < AT_FAULT_CONTRIBUTION:
            break
        v = Vw[:, i]
        for k in np.argsort(-np.abs(v)):
            if abs(v[k]) < 0.3:
                break
            if names[k] not in fault:
                fault.append(names[k])
    return PriorConflict(M, dof, pval, params, tuple(fault))


@dataclass(frozen=True)
class Weighting:
    """What ``weigh_touches`` did.

    factor : k (1 = unchanged); the touches' information is that of a plane noise k times
    the one used before, i.e. of m / k^2 independent touches. before / after : the conflict
    at k = 1 and at the chosen k. resolved : False when even ``TEMPER_MAX`` leaves a conflict.
    fits : the fits it took.
    """

    factor: float
    before: PriorConflict | None
    after: PriorConflict | None
    resolved: bool
    fits: int

    def as_dict(self, touches: int) -> dict:
        return {"factor": self.factor, "effective_touches": touches / self.factor**2,
                "resolved": self.resolved,
                "conflict_before": None if self.before is None else self.before.as_dict(),
                "conflict_after": None if self.after is None else self.after.as_dict()}


def weigh_touches(cal: Calibration, refit: Callable[[float], Calibration], *,
                  rtol: float = 0.15, max_fits: int = 6) -> tuple[Calibration, Weighting]:
    """The calibration with the touches weighted so that the prior-data conflict is resolved.

    ``cal`` is the fit at weight 1; ``refit(k)`` fits again with the plane noise behind the
    touches' information multiplied by ``k``. Without a conflict ``cal`` is returned as it
    is. Otherwise k is the smallest factor in [1, ``TEMPER_MAX``] with M(k) <= dof(k): the
    root of log(M / dof) is bracketed (k doubling from 1) and found by regula falsi in
    (log k, log M / dof), where it is nearly straight, until the bracket is within ``rtol``;
    the upper end (no conflict) is returned, so the chosen k errs on the safe side by at
    most ``rtol``. At most ``max_fits`` refits.
    """
    before = prior_conflict(cal)
    if before is None or not before.fires:
        return cal, Weighting(1.0, before, before, True, 0)
    fits = 0

    def g(cf: PriorConflict | None) -> float:
        """log(M / dof): <= 0 without a conflict."""
        if cf is None or cf.dof == 0:
            return -np.inf
        return math.log(max(cf.statistic, 1e-300) / cf.dof)

    lo, g_lo = 1.0, g(before)
    last: tuple[Calibration, PriorConflict | None] = (cal, before)
    hi: float | None = None
    best = last
    g_hi = 0.0
    k = 2.0
    while fits < max_fits:
        c = refit(k)
        cf = prior_conflict(c)
        fits += 1
        last = (c, cf)
        gk = g(cf)
        if gk <= 0:
            hi, g_hi, best = k, gk, (c, cf)
            break
        lo, g_lo = k, gk
        if k >= TEMPER_MAX:
            break
        k = min(2 * k, TEMPER_MAX)
    if hi is None:
        return last[0], Weighting(lo, before, last[1], False, fits)
    while hi / lo > 1 + rtol and fits < max_fits:
        if np.isfinite(g_hi) and g_lo > g_hi:
            t = g_lo / (g_lo - g_hi)  # the root of the line through both ends, in log k
            k = math.exp(math.log(lo) + t * (math.log(hi) - math.log(lo)))
        else:
            k = math.sqrt(lo * hi)
        # stay inside the bracket, away from its ends, so that it shrinks every step
        k = min(max(k, lo * (1 + rtol / 4)), hi / (1 + rtol / 4))
        c = refit(k)
        cf = prior_conflict(c)
        fits += 1
        gk = g(cf)
        if gk <= 0:
            hi, g_hi, best = k, gk, (c, cf)
        else:
            lo, g_lo = k, gk
    return best[0], Weighting(hi, before, best[1], True, fits)
