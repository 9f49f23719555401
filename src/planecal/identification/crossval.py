"""Generalisation, measured: held-out prediction of touches, and the fitting pipeline.

A better fit to the touches is not a better robot (the paper's wandering plane, on real
data). Held-out touches are predicted by the model's tip points with only the held-out
planes' own 3 parameters fitted (a total-least-squares plane per plane label), so a model
cannot win by moving its planes.

- ``fit_touches``: the pipeline behind ``planecal calibrate`` for plane touches: assemble the
  problem (descriptions, several planes, frozen joints), optionally fix what the touches
  cannot determine (two passes: at the start, and at the solution with the noise level the
  fit shows), then identify.
- ``heldout_rms``: RMS distance of touches from their planes refitted to a model's tips.
- ``validate``: leave-one-plane-out and run-split cross-validation, nominal against
  calibrated.
- ``guard``: k-fold cross-validation of a calibration against the nominal model; the default
  of ``planecal calibrate``, which falls back to an ILM prior, then to the nominal model,
  rather than return a model that predicts held-out touches worse than nominal.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.planes import fit_plane_points, multi_plane_loop
from planecal.data.io import Touches
from planecal.errors import IdentifiabilityError, InputError, PlanecalError
from planecal.identification.assemble import Assembled, assemble
from planecal.identification.identify import Calibration, PlaneProblem, identify, solution_phi
from planecal.identification.observability import auto_fix

FloatArray = npt.NDArray[np.float64]

AUTO_FIX_SIGMA = 0.1
"""Plane noise (mm) assumed by --auto-fix when none is given: a direction whose one-std
displacement under this noise exceeds 1 m or 1 rad is fixed (observability's noise test)."""


@dataclass(frozen=True)
class FitOptions:
    """How ``fit_touches`` calibrates (see ``planecal calibrate --help``)."""

    method: str = "nls"
    fixed: tuple[str, ...] = ()
    auto_fix: bool = False
    reference: str | None = None
    parallel: tuple[str, ...] = ()
    separations: dict[str, float] = field(default_factory=dict)
    plane_sigma: float | None = None
    joint_sigma: FloatArray | None = None
    prior_std: dict[str, float] | None = None
    max_iter: int = 50


@dataclass(frozen=True)
class Fitted:
    calibration: Calibration
    assembled: Assembled
    problem: PlaneProblem  # as solved (with the auto-fixed names held)
    auto_fixed: tuple[str, ...]
    reasons: tuple[str, ...]


def _auto_fix_at(problem: PlaneProblem, phi: FloatArray, sigma: float | None
                 ) -> tuple[tuple[str, ...], list[str]]:
    free = problem.free
    g, K, _ = problem.loop()(phi, problem.theta)
    idx = [problem.index(nm) for nm in free]
    J = K[:, 0, idx]
    r = g[:, 0]
    if np.linalg.norm(r) > 0:
        rhat = r / np.linalg.norm(r)
        J = J - np.outer(rhat, rhat @ J)
    return auto_fix(J, free, values=phi[idx], sigma=sigma)


def auto_fix_problem(problem: PlaneProblem, method: str, max_iter: int,
                     sigma: float | None) -> tuple[PlaneProblem, tuple[str, ...], list[str]]:
    """Fix what the touches cannot determine, in two passes (``observability.auto_fix``).

    Pass 1 at the start, with the noise test at ``sigma`` (default ``AUTO_FIX_SIGMA``);
    pass 2 at the solution of a fit of the rest, with the noise level that fit shows (at
    least ``AUTO_FIX_SIGMA``): some directions are exactly null only at the solution.
    Returns the problem with the names held, the names, and one reason line per name.
    """
    def hold(pb: PlaneProblem, more) -> PlaneProblem:
        pb = replace(pb, fixed=pb.fixed + tuple(more))
        if pb.prior_std:
            pb = replace(pb, prior_std={k: v for k, v in pb.prior_std.items() if k in pb.free})
        return pb

    more, reasons = _auto_fix_at(problem, problem.phi_bar, sigma or AUTO_FIX_SIGMA)
    names = list(more)
    problem = hold(problem, more)
    first = identify(problem, method=method, max_iter=max_iter, check_rank=False)
    P, N = first.poses, len(first.free)
    s2 = sigma or max(first.rms_after * np.sqrt(P / max(P - N, 1)), AUTO_FIX_SIGMA)
    phi = problem.phi_bar.copy()
    for nm, v in first.values.items():
        phi[problem.index(nm)] = v
    more, why = _auto_fix_at(problem, phi, s2)
    if more:
        names += more
        reasons += [w + f" (found at the solution, noise level {s2:.3g} mm)" for w in why]
        problem = hold(problem, more)
    return problem, tuple(names), reasons


def fit_touches(robot, touches: Touches, options: FitOptions,
                test: Touches | None = None) -> Fitted:
    """Assemble, optionally auto-fix, and identify (see the module docstring)."""
    asm = assemble(robot, touches, fixed=options.fixed, reference=options.reference,
                   parallel=options.parallel, separations=options.separations,
                   plane_sigma=options.plane_sigma)
    pb = asm.problem
    if options.method == "ilm":
        pb = replace(pb, joint_sigma=options.joint_sigma, prior_std=options.prior_std)
    if test is not None:
        if test.plane is not None:
            unknown = sorted(set(test.plane) - set(asm.labels))
            if unknown:
                raise InputError(f"{test.source}: plane(s) {unknown} are not in the data "
                                 f"(planes: {', '.join(asm.labels)})")
            tp = np.array([asm.labels.index(p) for p in test.plane], dtype=np.intp)
        else:
            tp = None
        pb = replace(pb, test_theta=test.theta, test_plane_of=tp)
    fixed_more: tuple[str, ...] = ()
    reasons: list[str] = []
    if options.auto_fix:
        pb, fixed_more, reasons = auto_fix_problem(pb, options.method, options.max_iter,
                                                   options.plane_sigma)
    cal = identify(pb, method=options.method, max_iter=options.max_iter)
    return Fitted(calibration=cal, assembled=asm, problem=pb, auto_fixed=tuple(fixed_more),
                  reasons=tuple(reasons))


def heldout_rms(model: Model, theta: FloatArray, planes: tuple[str, ...] | None
                ) -> tuple[float, dict[str, float]]:
    """RMS distance of touches from the planes refitted (3 parameters each) to ``model``'s tips.

    Returns the pooled RMS over all touches (mm) and the RMS per plane label.
    """
    tips = tip_position(model.params, theta)
    labels = np.array(["reference"] * len(theta) if planes is None else planes, dtype=object)
    per: dict[str, float] = {}
    sq = 0.0
    for lab in dict.fromkeys(labels):
        sel = labels == lab
        if sel.sum() < 4:
            raise InputError(f"plane '{lab}' has {sel.sum()} held-out touches; at least 4 are "
                             "needed to refit its plane and judge the rest")
        rms = fit_plane_points(tips[sel])[2]
        per[str(lab)] = rms
        sq += rms**2 * sel.sum()
    return float(np.sqrt(sq / len(theta))), per


@dataclass(frozen=True)
class Split:
    """One validation split: calibrate on ``train``, predict ``test``."""

    name: str
    train: str
    test: str
    nominal_rms: float
    calibrated_rms: float
    nominal_per_plane: dict[str, float]
    calibrated_per_plane: dict[str, float]
    fit_rms: float
    free: int
    fixed: tuple[str, ...]
    error: str | None = None

    @property
    def better(self) -> bool:
        return self.error is None and self.calibrated_rms <= self.nominal_rms


def _split(name: str, robot, train: Touches, test: Touches, options: FitOptions,
           train_desc: str, test_desc: str) -> Split:
    try:
        fit = fit_touches(robot, train, options)
    except PlanecalError as err:
        return Split(name, train_desc, test_desc, np.nan, np.nan, {}, {}, np.nan, 0, (),
                     error=str(err))
    nominal = fit.assembled.problem.model
    nom, nom_per = heldout_rms(nominal, test.theta, test.plane)
    cal, cal_per = heldout_rms(fit.calibration.model, test.theta, test.plane)
    return Split(name, train_desc, test_desc, nom, cal, nom_per, cal_per,
                 fit.calibration.rms_after, len(fit.calibration.free), fit.problem.fixed)


def validate(robot, runs: dict[str, Touches], options: FitOptions) -> list[Split]:
    """Leave-one-plane-out within each run, and each run against the others.

    ``runs`` maps a run name (e.g. the file or 'run1') to its touches (with plane labels for
    leave-one-plane-out). The reference plane of a split that holds out the reference is the
    next plane in the file.
    """
    out: list[Split] = []
    names = list(runs)
    for rn in names:
        t = runs[rn]
        labels = list(dict.fromkeys(t.plane)) if t.plane is not None else []
        if len(labels) >= 2:
            for lab in labels:
                keep = np.array([p != lab for p in t.plane])
                train, test = t.subset(np.flatnonzero(keep)), t.subset(np.flatnonzero(~keep))
                opts = options
                if options.reference in (None, lab) or options.reference not in train.plane:
                    rest = [p for p in labels if p != lab]
                    ref = options.reference if options.reference in rest else rest[0]
                    opts = replace(options, reference=ref)
                opts = replace(opts, parallel=tuple(p for p in opts.parallel if p != lab
                                                    and p != opts.reference),
                               separations={k: v for k, v in opts.separations.items()
                                            if k != lab and k != opts.reference})
                out.append(_split(f"{rn}: leave out {lab}", robot, train, test, opts,
                                  f"{rn} without {lab}", f"{rn} {lab}"))
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for tr, te in ((a, b), (b, a)):
                out.append(_split(f"{tr} -> {te}", robot, runs[tr], runs[te], options, tr, te))
    return out


@dataclass(frozen=True)
class Guard:
    """k-fold held-out RMS of the calibrated and the nominal model (mm)."""

    folds: int
    nominal_rms: float
    calibrated_rms: float
    action: str  # 'kept' | 'ilm-prior' | 'nominal'
    note: str


def _predict(fit: Fitted, test: Touches, calibrated: bool) -> FloatArray:
    """Residuals of held-out touches on the planes of ``fit`` (no refit), (mt,) mm.

    The nominal prediction uses the start values (the plane fits of the nominal tips of the
    training touches); the calibrated one the calibrated robot and planes.
    """
    pb = fit.problem
    labels = fit.assembled.labels
    tp = (np.zeros(test.count, dtype=np.intp) if test.plane is None or not pb.planes
          else np.array([labels.index(p) for p in test.plane], dtype=np.intp))
    loop = multi_plane_loop(pb.model.params.shape, tp, pb.planes)
    phi = solution_phi(pb, fit.calibration) if calibrated else pb.phi_bar
    return loop(phi, test.theta)[0][:, 0]


def kfold_heldout(robot, touches: Touches, options: FitOptions, folds: int,
                  rng: np.random.Generator) -> tuple[float, float]:
    """Pooled k-fold held-out RMS (nominal, calibrated), folds stratified by plane.

    Held-out touches are predicted on the planes as the training fit knows them (the
    reference plane p_z = 0, the others with their fitted parameters): the plane poses are
    part of what a calibration claims.
    """
    labels = (np.array(touches.plane, dtype=object) if touches.plane is not None
              else np.array(["reference"] * touches.count, dtype=object))
    fold = np.empty(touches.count, dtype=int)
    for lab in dict.fromkeys(labels):
        idx = np.flatnonzero(labels == lab)
        fold[rng.permutation(idx)] = np.arange(idx.size) % folds
    nom_sq = cal_sq = 0.0
    for k in range(folds):
        tr = touches.subset(np.flatnonzero(fold != k))
        te = touches.subset(np.flatnonzero(fold == k))
        fit = fit_touches(robot, tr, options)
        nom_sq += float(np.sum(_predict(fit, te, False) ** 2))
        cal_sq += float(np.sum(_predict(fit, te, True) ** 2))
    return float(np.sqrt(nom_sq / touches.count)), float(np.sqrt(cal_sq / touches.count))


def guard(robot, touches: Touches, options: FitOptions, *, folds: int = 5,
          rng: np.random.Generator | None = None) -> tuple[Guard, FitOptions | None]:
    """Check by k-fold cross-validation that calibrating beats the nominal model.

    Returns the verdict and the options to use: ``options`` when the calibration predicts
    held-out touches at least as well as the nominal model; else ILM with the default prior
    (2 mm, 2 mrad) if that does; else ``None`` (keep the nominal model).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    try:
        nom, cal = kfold_heldout(robot, touches, options, folds, rng)
    except (IdentifiabilityError, InputError) as err:
        return Guard(folds, np.nan, np.nan, "kept", f"cross-validation not possible: {err}"), \
            options
    if cal <= nom:
        return Guard(folds, nom, cal, "kept",
                     f"{folds}-fold held-out RMS: calibrated {cal:.4f} mm, nominal {nom:.4f} mm"
                     ), options
    sigma = options.plane_sigma or 0.25
    prior_opts = replace(options, method="ilm", plane_sigma=sigma,
                         joint_sigma=options.joint_sigma, prior_std=None)
    nom2, cal2 = kfold_heldout(robot, touches, prior_opts, folds, np.random.default_rng(0))
    if cal2 <= nom2:
        return Guard(folds, nom2, cal2, "ilm-prior",
                     f"{folds}-fold held-out RMS: {options.method.upper()} {cal:.4f} mm was worse "
                     f"than nominal {nom:.4f} mm; ILM with a 2 mm / 2 mrad prior gives "
                     f"{cal2:.4f} mm and is used"), prior_opts
    return Guard(folds, nom, cal, "nominal",
                 f"{folds}-fold held-out RMS: calibrated {cal:.4f} mm (ILM prior {cal2:.4f} mm) "
                 f"is worse than nominal {nom:.4f} mm: the touches do not support a "
                 "calibration; the nominal model is kept"), None
