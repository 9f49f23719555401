"""Monte Carlo of a robot description: are the reported uncertainties true on *your* robot?

The description counterpart of ``studies.experiment.montecarlo`` (the paper's PUMA 560).
The touch poses are drawn once: random reachable poses of the nominal robot spread over the
planes (``design.plan.candidate_touches``), what ``planecal plan`` would give the operator.
Every trial, from its own seed:

1. the true robot is the description with random errors (``data.describesim.perturb``,
   default std = the manufacturing tolerances of the 'map' prior), so that over the trials
   the truth is drawn from the prior the calibration assumes;
2. the true robot is taught the planned poses (``data.describesim.simulate_plan``: it touches
   the plane where the nominal robot would, numerical IK), with tip and joint noise;
3. the touches are calibrated with the pipeline's stages (``identification.stages
   .fit_touches``, no guard), default method 'map' (the default of ``planecal calibrate``
   for a description);
4. the truth in the identification parameters is the true robot converted the same way
   (``identification.assemble``) from its noise-free touches of the same poses, whose tips
   lie exactly on the planes: the reference plane then carries the true frame -1.

Reported per free robot parameter (the plane set-up parameters ``<label>.u/.v/.e`` are
parametrised about each fit's own start normal, so they are left out): bias, empirical std
of the error, mean reported std, and the 95% coverage. Units mm and rad.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from planecal.core.model import KINDS, Model
from planecal.core.planes import is_plane_param
from planecal.core.problem import Touches
from planecal.data.describesim import (
    ErrorStd,
    SimulationError,
    TouchSide,
    perturb,
    simulate_plan,
)
from planecal.data.numik import limits_of
from planecal.design.parallel import map_tasks
from planecal.design.plan import candidate_touches
from planecal.errors import PlanecalError
from planecal.identification.assemble import assemble
from planecal.identification.identify import normal_quantile
from planecal.identification.stages import CalibrationOptions, fit_touches
from planecal.robot.describe import RobotDescription
from planecal.studies.experiment import MonteCarloRow, MonteCarloSummary

FloatArray = npt.NDArray[np.float64]

DESCRIPTION_METHODS = ("map", "ilm", "nls")
LIMIT_MARGIN_DEG = 2.0
"""Planned poses keep this far from the joint limits, so that every true robot reaches them."""
PROBES = 4
PROBE_ERROR_SCALE = 3.0
"""A planned pose is kept when PROBES robots with PROBE_ERROR_SCALE times the errors reach it
(a pose next to a singularity or the edge of the workspace is left out)."""


@dataclass(frozen=True)
class DescriptionSetup:
    """One Monte Carlo set-up of a robot description.

    nominal : the description; sides : the planes as touched; readings (m, n) rad and
    labels (m,) : the planned poses; errors : std of the true robot's random errors;
    plane_noise_mm : tip noise per axis; joint_noise_rad : reading noise;
    methods : of DESCRIPTION_METHODS ('map' estimates the plane noise from the touches, as
    ``planecal calibrate`` does; 'ilm' (prior 2 mm, 2 mrad) and 'nls' are told the
    simulated noise and hold the scale by auto-fix).
    """

    nominal: RobotDescription
    sides: tuple[TouchSide, ...]
    readings: FloatArray
    labels: tuple[str, ...]
    errors: ErrorStd = ErrorStd()
    plane_noise_mm: float = 0.25
    joint_noise_rad: float = 1e-4
    methods: tuple[str, ...] = ("map",)


@dataclass(frozen=True)
class DescriptionMonteCarlo:
    setup: DescriptionSetup
    summaries: dict[str, MonteCarloSummary]
    failed: dict[str, int]  # trials per method whose calibration raised (refused)


def description_setup(nominal: RobotDescription, sides: tuple[TouchSide, ...],
                      per_plane: int, tilt_max_deg: float, rng: np.random.Generator,
                      **changes) -> DescriptionSetup:
    """Plan ``per_plane`` random reachable poses of the nominal robot on every plane."""
    if per_plane < 1:
        raise PlanecalError("touches per plane must be >= 1")
    errors = changes.get("errors", ErrorStd())
    probes = [perturb(nominal, errors.scaled(PROBE_ERROR_SCALE), rng) for _ in range(PROBES)]
    lo, hi = limits_of(nominal)
    margin = np.radians(LIMIT_MARGIN_DEG)
    readings: list[FloatArray] = []
    labels: list[str] = []
    for side in sides:  # per plane: poses inside the limits that perturbed robots reach
        have = 0
        for _ in range(20):
            cand = candidate_touches(nominal, (side,), 2 * per_plane, tilt_max_deg, rng)
            ok = np.all((cand.theta >= lo + margin) & (cand.theta <= hi - margin), axis=1)
            for true in probes:
                assert cand.plane is not None
                try:
                    simulate_plan(true, nominal, (side,), cand.theta[ok], cand.plane[:ok.sum()],
                                  rng)
                except SimulationError:
                    good = _reachable(true, nominal, side, cand.theta[ok])
                    ok[np.flatnonzero(ok)[~good]] = False
            take = cand.theta[ok][:per_plane - have]
            readings.append(take)
            labels += [side.plane.label] * len(take)
            have += len(take)
            if have == per_plane:
                break
        else:
            raise PlanecalError(f"plane '{side.plane.label}': too few planned poses that every "
                                "perturbed robot reaches")
    return DescriptionSetup(nominal=nominal, sides=sides, readings=np.vstack(readings),
                            labels=tuple(labels), **changes)


def _reachable(true: RobotDescription, nominal: RobotDescription, side: TouchSide,
               readings: FloatArray) -> npt.NDArray[np.bool_]:
    """(m,) which planned poses ``true`` reaches (one by one)."""
    ok = np.ones(len(readings), bool)
    for k in range(len(readings)):
        try:
            simulate_plan(true, nominal, (side,), readings[k:k + 1], (side.plane.label,),
                          np.random.default_rng(0))
        except SimulationError:
            ok[k] = False
    return ok


def method_options(setup: DescriptionSetup, method: str) -> CalibrationOptions:
    n = setup.nominal.n_joints
    joint = np.full(n, setup.joint_noise_rad) if setup.joint_noise_rad > 0 else None
    if method == "map":
        return CalibrationOptions(method="map", joint_sigma=joint, guard=False)
    if method == "ilm":
        return CalibrationOptions(method="ilm", plane_sigma=setup.plane_noise_mm,
                                  joint_sigma=joint, auto_fix=True, guard=False)
    return CalibrationOptions(method="nls", plane_sigma=setup.plane_noise_mm, auto_fix=True,
                              guard=False)


def description_trial(setup: DescriptionSetup, seed: int) -> dict[str, tuple | None]:
    """One trial (see the module docstring): per method (names, error, std, chi2,
    chi2_expected, rms_after, converged), or None when the calibration was refused."""
    rng = np.random.default_rng(seed)
    true = perturb(setup.nominal, setup.errors, rng)
    s = setup.plane_noise_mm
    try:
        exact = simulate_plan(true, setup.nominal, setup.sides, setup.readings, setup.labels,
                              rng)
        sim = simulate_plan(true, setup.nominal, setup.sides, exact.theta_true, setup.labels,
                            rng, plane_noise_mm=(s, s, s),
                            joint_noise_rad=setup.joint_noise_rad)
    except SimulationError:  # a planned pose out of this true robot's reach
        return {meth: None for meth in setup.methods}
    truth = assemble(true, Touches(theta=exact.theta_true, plane=exact.plane)).problem.model
    touches = Touches(theta=sim.theta_read, plane=sim.plane)
    out: dict[str, tuple | None] = {}
    for meth in setup.methods:
        try:
            cal = fit_touches(setup.nominal, touches, method_options(setup, meth)).calibration
        except PlanecalError:  # refused (plausibility, identifiability): counted
            out[meth] = None
            continue
        names = tuple(nm for nm in cal.free if not is_plane_param(nm))
        aligned = align_branch(truth, cal.model)
        err = np.array([cal.values[nm] - aligned.value(nm) for nm in names])
        std = np.array([cal.std[nm] for nm in names])
        out[meth] = (names, err, std, cal.chi2, cal.chi2_expected, cal.rms_after,
                     cal.converged)
    return out


def align_branch(truth: Model, like: Model) -> Model:
    """``truth`` in the same parametrisation branch as ``like`` (same robot, same frames).

    Where neighbouring axes (nearly) intersect, the direction of the common normal x_j is
    set by the sign of a tiny offset, so a converted true robot can have frame j turned by
    pi about its z axis (and with it frame -1, whose x axis follows x_0): the same
    kinematics, with row j (frame j-1 -> j) right-multiplied by Rz(pi) (gamma_j + pi; a_j,
    alpha_j, beta_j negated) and row j+1 left-multiplied by Rz(-pi) (gamma_{j+1} - pi).
    Every subset of turned frames 0..n is tried (2^(n+1), n <= 8 or so), and the one
    closest to ``like`` (wrapped angles in rad plus lengths per 100 mm) is applied. Angles
    are then wrapped to within pi of ``like``'s.
    """
    p0 = np.array(truth.params, dtype=float)
    ref = like.params
    g, a, al, be = (KINDS.index(k) for k in ("gamma", "a", "alpha", "beta"))
    rows = p0.shape[0]
    best: tuple[float, FloatArray] | None = None
    for bits in range(2 ** rows):
        flip = [(bits >> j) & 1 for j in range(rows)]
        p = p0.copy()
        for j in range(rows):
            before = flip[j - 1] if j > 0 else flip[0]  # frame -1 turns with frame 0
            p[j, g] += np.pi * (flip[j] - before)
            if flip[j]:
                p[j, [a, al, be]] *= -1.0
        cost = float(np.abs(_wrap(p[:, [g, al, be]] - ref[:, [g, al, be]])).sum()
                     + np.abs(p[:, a] - ref[:, a]).sum() / 100.0)
        if best is None or cost < best[0]:
            best = (cost, p)
    assert best is not None
    p = best[1]
    for k in (g, al, be):
        p[:, k] = ref[:, k] + _wrap(p[:, k] - ref[:, k])
    return truth.with_vector(p.ravel())


def _wrap(x: FloatArray | float) -> FloatArray:
    return np.asarray((np.asarray(x) + np.pi) % (2 * np.pi) - np.pi)


def _trial_star(args: tuple) -> dict[str, tuple | None]:
    return description_trial(*args)


def description_montecarlo(setup: DescriptionSetup, trials: int, rng: np.random.Generator, *,
                           jobs: int = 1, scheduler: str | None = None,
                           progress: Callable[[int], object] | None = None
                           ) -> DescriptionMonteCarlo:
    """``trials`` trials with their own seeds (drawn from ``rng``), run by
    ``design.parallel.map_tasks`` (a dask ``scheduler``, else ``jobs`` local processes): the
    result does not depend on either. Parameters absent from some trial's free set (a
    refusal, a different auto-fix) are summarised over the trials that have them."""
    if trials < 2:
        raise PlanecalError("a Monte Carlo needs at least 2 trials")
    seeds = rng.integers(0, 2**63 - 1, size=trials)
    outs = map_tasks(_trial_star, [(setup, int(s)) for s in seeds], jobs=jobs,
                     scheduler=scheduler, progress=progress)
    summaries: dict[str, MonteCarloSummary] = {}
    failed: dict[str, int] = {}
    z = normal_quantile(0.975)
    for meth in setup.methods:
        done: list[tuple] = [d for o in outs if (d := o[meth]) is not None]
        failed[meth] = trials - len(done)
        if len(done) < 2:
            continue
        order = list(dict.fromkeys(nm for d in done for nm in d[0]))
        rows = []
        for nm in order:
            pairs = [(d[1][d[0].index(nm)], d[2][d[0].index(nm)]) for d in done if nm in d[0]]
            if len(pairs) < 2:
                continue
            e = np.array([p[0] for p in pairs])
            sd = np.array([p[1] for p in pairs])
            rows.append(MonteCarloRow(name=nm, bias=float(e.mean()),
                                      empirical_std=float(np.std(e, ddof=1)),
                                      mean_reported_std=float(sd.mean()),
                                      coverage95=float(np.mean(np.abs(e) <= z * sd))))
        summaries[meth] = MonteCarloSummary(
            method=meth, trials=len(done), rows=tuple(rows),
            chi2=np.array([d[3] for d in done], dtype=np.float64),
            chi2_expected=float(np.mean([d[4] for d in done])),
            rms_after=np.array([d[5] for d in done], dtype=np.float64),
            converged=int(sum(bool(d[6]) for d in done)))
    return DescriptionMonteCarlo(setup=replace(setup), summaries=summaries, failed=failed)
