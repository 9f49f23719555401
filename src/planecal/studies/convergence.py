"""Convergence from far starts: how far from the truth can the nominal model be?

The simulated PUMA 560 of the paper's experiment, with random errors scaled from the sizes
of seed Table 3 (error_k ~ N(0, (scale |T3_k|)^2) on each of its 24 parameters): touches of
the true robot (the paper's 8 x 12 grid + 24 random, 0.25 mm and 0.1 mrad noise), ILM with
that noise model and no prior (or NLS), a2 fixed at its true value, started at the nominal
model (a fit that does not fit gets a second start, ``identification.stages``). A trial
counts as converged to the truth when the fit converged and every free parameter, mapped
to the parameterisation nearest the nominal model (``core.model.canonical_vector``), is
within 4 of its reported std of the truth. A simulation that cannot reach the touch poses
is skipped, not counted.

Every trial is seeded by its own ``SeedSequence`` child, so the result is the same whatever
order or process runs it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.core.model import Model, canonical_vector
from planecal.core.problem import Touches, from_display
from planecal.data.simulate import TABLE3_ERRORS_DISPLAY, SimulationError, TouchPlan, simulate
from planecal.errors import PlanecalError
from planecal.identification.stages import CalibrationOptions, fit_touches

Z_LIMIT = 4.0


@dataclass(frozen=True)
class Trial:
    """One far-start trial: ``status`` is 'converged', 'wrong' (a result that is not the
    truth), 'failed' (reported as not converged or refused) or 'unreachable' (skipped)."""

    seed: int
    status: str
    max_z: float
    chi2: float | None
    message: str


DRAWS = ("gaussian", "signs")


def far_truth(nominal: Model, scale: float, rng: np.random.Generator,
              draw: str = "gaussian") -> Model:
    """The nominal model with errors scaled from seed Table 3, a2's error zero (it is fixed).

    ``draw='gaussian'``: error_k ~ N(0, (scale |T3_k|)^2); ``'signs'``: error_k =
    +-scale |T3_k| with a random sign (every error at its full scaled size).
    """
    if draw not in DRAWS:
        raise ValueError(f"draw must be one of {DRAWS}")
    size = (rng.standard_normal(len(TABLE3_ERRORS_DISPLAY)) if draw == "gaussian" else
            rng.choice([-1.0, 1.0], len(TABLE3_ERRORS_DISPLAY)))
    corr = {k: from_display(k, scale * abs(v) * size[i])
            for i, (k, v) in enumerate(TABLE3_ERRORS_DISPLAY.items()) if k != "a2"}
    return nominal.with_corrections(corr, name=f"{nominal.name} ({scale:g} x Table 3)")


def trial(nominal: Model, scale: float, seed: int, *, plan: TouchPlan | None = None,
          method: str = "ilm", draw: str = "gaussian") -> Trial:
    """One trial (see the module docstring).

    ``method='ilm'`` (default) models the noise the simulation adds (0.25 mm on the plane,
    0.1 mrad on the joints) with no prior, so its std are the right yardstick; ``'nls'``
    ignores the joint noise, and its std are known to be 5-8% too small (the paper's Monte
    Carlo, ``planecal montecarlo``), which a 4-sigma test then counts against it.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    true = far_truth(nominal, scale, rng, draw)
    try:
        sim = simulate(true, plan or TouchPlan(), rng)
    except SimulationError as err:
        return Trial(seed, "unreachable", np.nan, None, str(err))
    start = nominal.with_values({"a2": true.value("a2")})
    touches = Touches(theta=sim.theta_read)
    noise = plan or TouchPlan()
    sigma = float(noise.plane_noise_mm[2])
    if method == "nls":
        opts = CalibrationOptions(method="nls", fixed=("a2",), plane_sigma=sigma, guard=False)
    else:
        opts = CalibrationOptions(
            method=method, fixed=("a2",), plane_sigma=sigma, guard=False,
            joint_sigma=np.broadcast_to(np.asarray(noise.joint_noise_rad, float), (6,)).copy(),
            prior_std={nm: np.inf for nm in start.free_names(("a2",))})
    try:
        cal = fit_touches(start, touches, opts).calibration
    except PlanecalError as err:
        return Trial(seed, "failed", np.nan, None, str(err))
    if not cal.converged or "did not fit" in " ".join(cal.warnings):
        return Trial(seed, "failed", np.nan, cal.chi2, cal.message)
    truth_vec, _ = canonical_vector(nominal, true.vector)
    z = max(abs(cal.values[nm] - truth_vec[true.index(nm)]) / cal.std[nm] for nm in cal.free)
    status = "converged" if z <= Z_LIMIT else "wrong"
    return Trial(seed, status, float(z), cal.chi2, cal.message)


def study(nominal: Model, scale: float, seeds: range | list[int], *, method: str = "ilm",
          draw: str = "gaussian") -> list[Trial]:
    """``trial`` for every seed (in order)."""
    return [trial(nominal, scale, s, method=method, draw=draw) for s in seeds]


def summary(trials: list[Trial]) -> dict[str, float | int]:
    """Counts by status and the converged fraction of the reachable trials."""
    counts = {k: sum(t.status == k for t in trials)
              for k in ("converged", "wrong", "failed", "unreachable")}
    reachable = len(trials) - counts["unreachable"]
    return {**counts, "reachable": reachable,
            "converged_fraction": counts["converged"] / reachable if reachable else np.nan}


__all__ = ["Trial", "far_truth", "study", "summary", "trial"]
