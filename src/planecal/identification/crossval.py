"""Generalisation, measured: held-out prediction of touches, and the fitting pipeline.

A better fit to the touches is not a better robot (the paper's wandering plane, on real
data). Held-out touches are predicted by the model's tip points with only the held-out
planes' own 3 parameters fitted (a total-least-squares plane per plane label), so a model
cannot win by moving its planes.

Every fit here is ``identification.stages.fit_touches``, the stages of ``calibrate``.

- ``heldout_rms``: RMS distance of touches from their planes refitted to a model's tips.
- ``validate``: leave-one-plane-out and run-split cross-validation, nominal against
  calibrated.
- ``guard``: k-fold cross-validation of a calibration against the nominal model; the default
  of ``planecal calibrate``, which falls back to an ILM prior, then to the nominal model,
  rather than return a model that predicts held-out touches worse than nominal.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.planes import fit_plane_points, multi_plane_loop
from planecal.core.problem import Touches
from planecal.errors import IdentifiabilityError, InputError, PlanecalError
from planecal.identification.stages import CalibrationOptions, Fitted, fit_touches

if TYPE_CHECKING:  # annotations only
    from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]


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


def _split(name: str, robot: Model | RobotDescription, train: Touches, test: Touches,
           options: CalibrationOptions, train_desc: str, test_desc: str) -> Split:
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


def validate(robot: Model | RobotDescription, runs: dict[str, Touches],
             options: CalibrationOptions) -> list[Split]:
    """Leave-one-plane-out within each run, and each run against the others.

    ``runs`` maps a run name (e.g. the file or 'run1') to its touches (with plane labels for
    leave-one-plane-out). The reference plane of a split that holds out the reference is the
    next plane in the file.
    """
    out: list[Split] = []
    names = list(runs)
    for rn in names:
        t = runs[rn]
        planes = t.plane if t.plane is not None else ()
        labels = list(dict.fromkeys(planes))
        if len(labels) >= 2:
            for lab in labels:
                keep = np.array([p != lab for p in planes])
                train, test = t.subset(np.flatnonzero(keep)), t.subset(np.flatnonzero(~keep))
                opts = options
                if options.reference in (None, lab) or options.reference not in (train.plane or ()):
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
    nominal_residuals: FloatArray | None = None  # (m,) mm, each touch predicted held out
    calibrated_residuals: FloatArray | None = None  # (m,) mm, the same touches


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
    phi = pb.solution_phi(fit.calibration.values) if calibrated else pb.phi_bar
    return loop(phi, test.theta)[0][:, 0]


def kfold_residuals(robot: Model | RobotDescription, touches: Touches,
                    options: CalibrationOptions, folds: int, rng: np.random.Generator,
                    warm: tuple[tuple[str, ...], FloatArray] | None = None
                    ) -> tuple[FloatArray, FloatArray]:
    """k-fold held-out residuals (nominal, calibrated), (m,) mm each in touch order; folds
    stratified by plane.

    Each touch is predicted by the fit of the folds it is not in, on the planes as that
    training fit knows them (the reference plane p_z = 0, the others with their fitted
    parameters): the plane poses are part of what a calibration claims. ``warm``: (names,
    phi) of the fit to all touches, where every fold's fit starts (``stages.fit``): the same
    held-out residuals to the fits' stopping tolerance, in fewer steps.
    """
    labels = (np.array(touches.plane, dtype=object) if touches.plane is not None
              else np.array(["reference"] * touches.count, dtype=object))
    fold = np.empty(touches.count, dtype=int)
    for lab in dict.fromkeys(labels):
        idx = np.flatnonzero(labels == lab)
        fold[rng.permutation(idx)] = np.arange(idx.size) % folds
    nom = np.zeros(touches.count)
    cal = np.zeros(touches.count)
    for k in range(folds):
        held = np.flatnonzero(fold == k)
        tr = touches.subset(np.flatnonzero(fold != k))
        te = touches.subset(held)
        fit = fit_touches(robot, tr, options, warm=warm)
        nom[held] = _predict(fit, te, False)
        cal[held] = _predict(fit, te, True)
    return nom, cal


def kfold_heldout(robot: Model | RobotDescription, touches: Touches, options: CalibrationOptions,
                  folds: int, rng: np.random.Generator,
                  warm: tuple[tuple[str, ...], FloatArray] | None = None) -> tuple[float, float]:
    """Pooled k-fold held-out RMS (nominal, calibrated) of ``kfold_residuals``, mm
    (``warm``: as there)."""
    nom, cal = kfold_residuals(robot, touches, options, folds, rng, warm)
    return float(np.sqrt(np.mean(nom**2))), float(np.sqrt(np.mean(cal**2)))


def guard(robot: Model | RobotDescription, touches: Touches, options: CalibrationOptions, *,
          folds: int | None = None, rng: np.random.Generator | None = None,
          baseline: str = "nominal",
          warm: tuple[tuple[str, ...], FloatArray] | None = None
          ) -> tuple[Guard, CalibrationOptions | None]:
    """Check by k-fold cross-validation that calibrating beats the nominal model.

    ``baseline`` names the model compared against in the notes ('nominal', or e.g. 'the
    start model' when the robot given is an ILM start, ``--start``).

    Returns the verdict and the options to use: ``options`` when the calibration predicts
    held-out touches at least as well as the nominal model; else ILM with the default prior
    (2 mm, 2 mrad) if that does; else ``None`` (keep the nominal model). ``warm``: the
    (names, phi) of the calibration being judged, where the folds' fits start (the
    fallback's folds start cold).
    """
    folds = options.guard_folds if folds is None else folds
    rng = np.random.default_rng(options.guard_seed) if rng is None else rng
    state = rng.bit_generator.state  # the ILM fallback is judged on the same folds
    try:
        r_nom, r_cal = kfold_residuals(robot, touches, options, folds, rng, warm)
        nom, cal = _rms(r_nom), _rms(r_cal)
    except (IdentifiabilityError, InputError) as err:
        return Guard(folds, np.nan, np.nan, "kept", f"cross-validation not possible: {err}"), \
            options
    if cal <= nom:
        return Guard(folds, nom, cal, "kept",
                     f"{folds}-fold held-out RMS: calibrated {cal:.4f} mm, {baseline} {nom:.4f} mm",
                     r_nom, r_cal), options
    if options.method == "map":  # already the prior-based fit: no fallback but nominal
        return Guard(folds, nom, cal, "nominal",
                     f"{folds}-fold held-out RMS: calibrated {cal:.4f} mm is worse than "
                     f"{baseline} {nom:.4f} mm: the touches do not support a calibration; the "
                     f"{_model_of(baseline)} is kept", r_nom, r_cal), None
    sigma = options.plane_sigma if options.plane_sigma is not None else \
        options.guard_plane_sigma
    prior_opts = replace(options, method="ilm", plane_sigma=sigma,
                         joint_sigma=options.joint_sigma, prior_std=None)
    rng.bit_generator.state = state
    r_nom2, r_cal2 = kfold_residuals(robot, touches, prior_opts, folds, rng)
    nom2, cal2 = _rms(r_nom2), _rms(r_cal2)
    if cal2 <= nom2:
        return Guard(folds, nom2, cal2, "ilm-prior",
                     f"{folds}-fold held-out RMS: {options.method.upper()} {cal:.4f} mm was worse "
                     f"than {baseline} {nom:.4f} mm; ILM with a 2 mm / 2 mrad prior gives "
                     f"{cal2:.4f} mm and is used", r_nom2, r_cal2), prior_opts
    return Guard(folds, nom, cal, "nominal",
                 f"{folds}-fold held-out RMS: calibrated {cal:.4f} mm (ILM prior {cal2:.4f} mm) "
                 f"is worse than {baseline} {nom:.4f} mm: the touches do not support a "
                 f"calibration; the {_model_of(baseline)} is kept", r_nom, r_cal), None


def _model_of(baseline: str) -> str:
    """'nominal' -> 'nominal model'; 'the start model' -> 'start model'."""
    return "nominal model" if baseline == "nominal" else baseline.removeprefix("the ")


def _rms(r: FloatArray) -> float:
    return float(np.sqrt(np.mean(r**2)))
