"""One calibration pipeline: ``calibrate(robot, touches, options) -> CalibrationRun``.

In the spirit of scipy's ``least_squares`` and robot_cal_tools' one ``optimize`` per problem:
one function, keyword options with every default visible (``CalibrationOptions``), and one
result object that holds the calibration, what was fixed and why, the guard's outcome and
the warnings, as data. ``planecal calibrate`` only parses options, calls this, prints and
writes; a user of the Python API gets exactly the same numbers.

Plane touches run the stages of ``identification.stages`` (prepare, fit), then the guard
(``identification.crossval.guard``). Touches with measured 3-D points (x, y, z columns) run
the open-loop point model (``identification.points``).

Units: mm and rad.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, overload

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.pointmodel import BASE_NAMES, point_free_names
from planecal.core.problem import PlaneProblem, PointProblem, Touches
from planecal.core.solver import outputs
from planecal.data.validate import (
    FarTouches,
    badly_conditioned,
    check_pose_count,
    check_touches,
    conditioning,
    far_from_planes,
    far_off_plane,
    far_text,
)
from planecal.errors import IdentifiabilityError, InputError, PlanecalError
from planecal.identification.assemble import Assembled
from planecal.identification.conflict import PriorConflict, Weighting, prior_conflict
from planecal.identification.crossval import Guard, guard
from planecal.identification.identify import Calibration, did_not_fit, identify
from planecal.identification.plausibility import (
    RESIDUAL_LIMIT_MM,
    ImplausibleError,
    check_calibrated,
    check_fit,
    nominal_misfit_hint,
)
from planecal.identification.points import identify_points
from planecal.identification.robust import Outliers, detect_outliers
from planecal.identification.stages import (
    CalibrationOptions,
    Prepared,
    fit,
    fit_touches,
    message_in_terms,
    prepare,
    resolve_method,
    resolve_prior,
    sample_index,
    separation_of,
)
from planecal.identification.trust import (
    NoiseCheck,
    chi2_by_construction,
    noise_check,
    touched_span,
    unmodelled_split,
)
from planecal.identification.uncertainty import (
    frame_free_tip_std,
    held_sensitivity,
    held_text,
    limits_text,
    predicted_tip_std,
    prior_bound,
    scale_info,
)
from planecal.robot.terms import (
    LENGTH_COLUMNS,
    Entry,
    HeldEntry,
    auto_fix_in_terms,
    entry_of_parameters,
    entry_value,
    has_table,
    in_user_terms,
    joint_names,
    parameter_terms,
    undetermined_entries,
)

if TYPE_CHECKING:  # annotations only
    from planecal.robot.convert import Conversion
    from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CalibrationRun:
    """Everything one calibration produced, as data (the library never prints).

    Attributes
    ----------
    calibration : Calibration (a ``PointCalibration`` for point data)
        The final fit: values, std, chi-square, indices, residuals.
    options : CalibrationOptions, as used.
    touches : Touches, all of them (kept and removed).
    test : Touches or None, the independent test touches.
    problem : PlaneProblem or PointProblem, as solved (auto-fixed names held).
    assembled : Assembled or None: how the plane problem was built (planes, frozen joints,
        the description's conversion); None for point data.
    auto_fixed, auto_fix_reasons : names held by auto-fix, and one line why each.
    guard : Guard or None: the k-fold cross-validation against the nominal model.
    outliers : Outliers or None: the robust first pass.
    kept : (m,) bool, the touches the final fit used.
    residuals_all_after : (m,) mm, plane distance of every touch (kept and removed) with
        the calibrated model; None for point data.
    model : Model, the model to use: the calibrated one, or the nominal one when the guard
        kept it.
    kept_nominal : True when the guard found that the touches do not support a calibration.
    notes : one line per decision (assembly, guard) and what a plane cannot check.
    warnings : every warning of the fit and of the checks, one sentence each.
    predicted_tip_std : {'mean', 'max' (mm), 'configurations'}: the posterior covariance
        propagated to tip positions (``identification.uncertainty``); None for points.
    scale : what sets the absolute scale, one sentence (in the user's terms).
    prior_bound : free parameters that rest on the prior, not on the data.
    held_sensitivity : ``uncertainty.held_sensitivity``: the held parameters the std are
        conditional on, and the std with their stated tolerances included.
    did_not_fit : why the fit is not a result (not converged, or chi-square far above its
        region, ``identify.did_not_fit``), or None. Such a run's model must not be used.
    description : the robot description as given (before ``fixed_entries`` were set), or
        None for an identification model.
    held_entries : the DH-table entries held in the user's terms, and what they hold.
    scale_detail : ``uncertainty.scale_info`` (source, lengths, measured, warning).
    parameter_terms : identification parameter -> the user's term for it (a description;
        ``robot.terms.parameter_terms``): the notes, warnings and auto-fix reasons of a
        description's run are already written with it.
    decision : 'calibrated' (use the calibrated model), 'nominal' (keep the nominal model),
        'refused' (a fragile result: nothing to export) or 'did_not_fit'; decision_reason :
        one sentence why.
    verdict : the trust checks: 'ok' or 'fragile'; trust_reasons : one sentence per finding.
    noise : ``trust.NoiseCheck`` (the misfit against the touch repeatability).
    weighting : ``conflict.Weighting`` (the prior-data conflict test and the touches'
        weight), None without the tolerance prior; conflict : the prior-data conflict of the
        final fit (None without a prior).
    chi2_note : why the chi-square is no test (estimated noise, weighting), or None.
    touched_span : ``trust.touched_span``: the joint readings the touches covered (deg).
    parameter_entries : identification name -> the user's DH-table entry (descriptions).
    """

    calibration: Calibration
    options: CalibrationOptions
    touches: Touches
    test: Touches | None
    problem: PlaneProblem | PointProblem
    assembled: Assembled | None
    auto_fixed: tuple[str, ...]
    auto_fix_reasons: tuple[str, ...]
    guard: Guard | None
    outliers: Outliers | None
    kept: npt.NDArray[np.bool_]
    residuals_all_after: FloatArray | None
    model: Model
    kept_nominal: bool
    notes: tuple[str, ...]
    warnings: tuple[str, ...]
    predicted_tip_std: dict[str, Any] | None = None
    scale: str = ""
    prior_bound: tuple[str, ...] = ()
    did_not_fit: str | None = None
    held_sensitivity: dict | None = None
    description: RobotDescription | None = None
    held_entries: tuple[HeldEntry, ...] = ()
    scale_detail: dict | None = None
    decision: str = "calibrated"
    decision_reason: str = ""
    verdict: str = "ok"
    trust_reasons: tuple[str, ...] = ()
    noise: NoiseCheck | None = None
    weighting: Weighting | None = None
    conflict: PriorConflict | None = None
    chi2_note: str | None = None
    touched_span: dict | None = None
    parameter_entries: dict[str, str] = field(default_factory=dict)
    parameter_terms: dict[str, str] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return bool(self.calibration.converged)


def _with_outlier_hint(err: IdentifiabilityError, problem: PlaneProblem,
                       touches: Touches) -> IdentifiabilityError:
    """A failed plain fit may be the work of a few gross outliers: say so if it is."""
    try:
        found = detect_outliers(problem)
    except PlanecalError:
        return err
    if not found.count:
        return err
    where = ", ".join(f"line {touches.lines[i]}" if touches.lines else f"touch {i}"
                      for i in found.index[:5])
    return IdentifiabilityError(
        f"{err} ({found.count} touch(es) look like outliers ({where}); if the rank problem "
        "comes from them, try removing outliers (option outliers=remove)", err.directions)


def _assembled_tips(prepared: Prepared) -> FloatArray | None:
    """The nominal tips (m, 3) the assembly fitted its planes to, when the prepared
    problem's model is still the assembled one (not given values or a start), else None."""
    asm = prepared.assembled
    if asm.tips is None or not np.array_equal(prepared.problem.model.params,
                                              asm.problem.model.params):
        return None
    return asm.tips


class _TouchNames(Sequence[str]):
    """Touch i's name in messages ('line 17', or 'touch 3 (p5)' without lines), made when
    a message asks for it (not for every one of 1e6 touches)."""

    def __init__(self, touches: Touches):
        self.touches = touches

    def __len__(self) -> int:
        return self.touches.count

    @overload
    def __getitem__(self, i: int) -> str: ...

    @overload
    def __getitem__(self, i: slice) -> list[str]: ...

    def __getitem__(self, i: int | slice) -> str | list[str]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        t = self.touches
        i = int(i)
        if t.lines:
            return f"line {t.lines[i]}"
        return f"touch {i + 1}" + (f" ({t.pose[i]})" if t.pose else "")


def _drop_far(robot: Model | RobotDescription, touches: Touches, prepared: Prepared,
              options: CalibrationOptions, test: Touches | None
              ) -> tuple[Touches, Prepared, list[str], str]:
    """Each touch scored by its distance to its plane under the nominal model
    (``validate.far_from_planes``); with option outliers=remove the far ones are dropped
    before the fit. Returns the touches, the prepared problem, a warning per drop, and the
    sentence that names the touch farthest from its plane (for a refusal's hint)."""
    def score(touches: Touches, prepared: Prepared) -> tuple[FarTouches, _TouchNames]:
        problem, tips = prepared.problem, _assembled_tips(prepared)
        far = far_from_planes(tip_position(problem.model.params, problem.theta)
                              if tips is None else tips, touches.plane)
        return far, _TouchNames(touches)

    far, where = score(touches, prepared)
    dropped: list[str] = []
    if options.outliers == "remove" and far.count:
        dropped.append(f"{touches.source or 'the touches'}: {far.count} touch(es) far from "
                       f"their plane under the nominal model removed before the fit: "
                       f"{far_text(far, where)}")
        touches = touches.subset(np.setdiff1d(np.arange(touches.count), far.index))
        prepared = prepare(robot, touches, options, test)
        far, where = score(touches, prepared)
    worst = far.farthest()
    if worst is None:
        return touches, prepared, dropped, ""
    hint = ("; option outliers=remove drops the touches this far from their plane first"
            if far.count and options.outliers != "remove" else "")
    return touches, prepared, dropped, (
        f"the touch farthest from its plane is {where[worst]} ({far.distance[worst]:+.1f} mm, "
        f"the plane's robust spread {far.scale[worst]:.1f} mm){hint}")


def _check_plane_options(options: CalibrationOptions) -> None:
    if options.point_sigma is not None:
        raise InputError("a point noise sigma is for point data (x, y, z columns); these "
                         "touches have none")


def calibrate(robot: Model | RobotDescription, touches: Touches,
              options: CalibrationOptions | None = None, *,
              test: Touches | None = None) -> CalibrationRun:
    """Calibrate ``robot`` from ``touches``.

    Parameters
    ----------
    robot : Model (identification form) or RobotDescription (DH/URDF in its base frame)
    touches : Touches, joint readings (m, n) rad, with plane labels for several planes, or
        with measured 3-D points (m, 3) mm for the open-loop point model.
    options : CalibrationOptions (default: NLS, guard on)
    test : independent test touches (predicted, never fitted)

    Returns
    -------
    CalibrationRun

    Raises
    ------
    InputError, IdentifiabilityError (both ``PlanecalError``): bad input, or a direction
    the touches cannot determine (named, with what to fix).
    """
    options = CalibrationOptions() if options is None else options
    baseline = "the start model" if options.start is not None else "nominal"
    if options.start is not None:  # the ILM prior mean replaces the robot's nominal values
        start = options.start
        if not isinstance(robot, Model):
            raise InputError("a start model needs an identification model as the robot; a "
                             "robot description's identification model is built from the "
                             "touches")
        if start.params.shape != robot.params.shape or start.conventions != robot.conventions:
            raise InputError("the start model's rows do not match the robot's")
        robot, options = start, replace(options, start=None)
    if touches.points is not None:
        if options.method in ("auto", "map"):
            options = replace(options, method="nls")
        return _calibrate_points(robot, touches, options, test)
    _check_plane_options(options)
    options = resolve_method(robot, options)
    if isinstance(robot, Model):
        return _calibrate_plane(robot, touches, options, test, baseline)
    try:
        run = _calibrate_plane(robot, touches, options, test, baseline)
    except (InputError, IdentifiabilityError) as err:  # named in the user's terms
        text = message_in_terms(robot, touches, options.reference, str(err))
        if text == str(err):
            raise
        if isinstance(err, IdentifiabilityError):
            raise IdentifiabilityError(text, err.directions) from err
        raise InputError(text) from err
    return in_users_terms(run)


def in_users_terms(run: CalibrationRun) -> CalibrationRun:
    """A run of a robot description with its notes, warnings and auto-fix reasons in the
    user's terms (``robot.terms.in_user_terms``; ``parameter_terms`` records the mapping).
    The notes of the conversion to the identification model stay in
    ``run.assembled.notes`` only (they are about its own parameters)."""
    asm = run.assembled
    if asm is None or asm.conversion is None:
        return run
    terms = parameter_terms(asm.conversion, asm.problem.model)
    internal = set(asm.conversion.notes)
    return replace(
        run, parameter_terms=terms,
        notes=tuple(in_user_terms(nt, terms) for nt in run.notes if nt not in internal),
        warnings=tuple(in_user_terms(w, terms) for w in run.warnings),
        trust_reasons=tuple(in_user_terms(w, terms) for w in run.trust_reasons),
        decision_reason=in_user_terms(run.decision_reason, terms),
        auto_fix_reasons=auto_fix_in_terms(asm.conversion, asm.problem.model,
                                           run.auto_fix_reasons, terms))


def _calibrate_plane(robot: Model | RobotDescription, touches: Touches,
                     options: CalibrationOptions, test: Touches | None,
                     baseline: str = "nominal") -> CalibrationRun:
    """Plane touches: prepare, fit, guard and the checks (``calibrate``); ``baseline``
    names what the guard compares against ('nominal' or 'the start model')."""
    real_robot = not isinstance(robot, Model)
    check_touches(touches, robot)  # units, joint limits, duplicated poses: before computing
    if test is not None:
        check_touches(test, robot)
    prepared = prepare(robot, touches, options, test)
    problem = prepared.problem
    touches, prepared, dropped, blame = _drop_far(robot, touches, prepared, options, test)
    problem = prepared.problem
    fits = prepared.assembled.plane_fits  # the nominal tips' own planes: label -> (n, e, rms)
    hint = nominal_misfit_hint(problem, touches, {  # the likely cause, if the fit fails
        k: float(fits[lab][2]) for k, lab in enumerate(prepared.assembled.labels)
        if lab in fits} if _assembled_tips(prepared) is not None else None)
    if hint and blame:
        hint = f"{hint}; {blame}"
    check_pose_count(touches, len(problem.free), options.method)
    loop = problem.loop()
    warnings = list(dropped)
    try:
        fitted = fit(prepared, options)
    except IdentifiabilityError as err:
        if hint:
            raise ImplausibleError(f"{hint}; the fit then found a direction the touches cannot "
                                   f"determine ({err})") from err
        if options.outliers:
            raise
        raise _with_outlier_hint(err, problem, touches) from err
    cal = fitted.calibration
    # the nominal distances: the fit's own when it fitted these very touches
    same = (fitted.problem.count == problem.count and cal.residuals_before.size == problem.count
            and (fitted.outliers is None or not fitted.outliers.removed))
    warnings += far_off_plane(touches, cal.residuals_before if same
                              else outputs(loop, problem.phi_bar, touches.theta)[:, 0])
    notes = list(prepared.assembled.notes)
    guard_result = None
    kept_nominal = False
    unfit = did_not_fit(cal)
    if unfit is not None and hint:
        raise ImplausibleError(f"{hint}; the fit did not fit either ({unfit})")
    estimated = options.plane_sigma is None and prepared.tolerance_prior
    noise = noise_check(
        cal, given_sigma=options.plane_sigma,
        estimated_sigma=(cal.settings or {}).get("plane_sigma_fit_mm") if estimated else None,
        probe_repeatability=options.probe_repeatability)
    if unfit is None and (noise.gross or cal.rms_after > RESIDUAL_LIMIT_MM):
        explained = _explain_gross(robot, touches, options, noise)
        if explained:  # a given constraint the touches contradict: refused before the guard
            raise ImplausibleError(explained)
    if options.guard and not options.outliers and unfit is None:
        guard_opts = replace(options, fixed=problem.fixed, fixed_values={}, auto_fix=False,
                             start=None, prior_std=problem.prior_std,
                             joint_sigma=problem.joint_sigma)
        guard_touches, share = touches, 1.0
        if options.sample is not None and touches.count > options.sample:
            rows = sample_index(problem.plane_index(), options.sample,
                                np.random.default_rng(options.guard_seed))
            guard_touches, share = touches.subset(rows), rows.size / touches.count
        if fitted.weighting is not None:  # the folds weigh their touches as the fit did
            # (a sample keeps the touches' effective number: its noise scales by sqrt(share))
            guard_opts = replace(guard_opts, temper=False, sample=None,
                                 plane_sigma=float(fitted.problem.plane_sigma or 0.0)
                                 * float(np.sqrt(share)))
        guard_robot = robot
        if isinstance(robot, Model) and options.fixed_values:
            guard_robot = robot.with_values(options.fixed_values)
        guard_result, use = guard(guard_robot, guard_touches, guard_opts, baseline=baseline,
                                  warm=(fitted.problem.names,
                                        fitted.problem.solution_phi(cal.values)))
        notes.append("guard: " + guard_result.note + (
            f" (folds of a plane-stratified sample of {guard_touches.count} of the "
            f"{touches.count} touches)" if share < 1 else ""))
        if guard_result.action == "ilm-prior" and use is not None:
            problem = replace(problem, plane_sigma=use.plane_sigma, prior_std=None)
            cal = identify(problem, method="ilm", max_iter=options.max_iter)
        elif guard_result.action == "nominal":
            kept_nominal = True
            warnings.append(guard_result.note)
    unfit = did_not_fit(cal)
    if unfit is None:  # a fit that is no fit is reported as such, not judged as a robot
        check_fit(cal.rms_after, touches, hint, blame)
        check_calibrated(problem.model, cal.model, touches.theta, real_robot=real_robot,
                         hint=hint)
    if fitted.problem.count == problem.count:
        problem = replace(problem, plane_sigma=fitted.problem.plane_sigma,
                          prior_std=fitted.problem.prior_std)
    # --- the trust checks (identification.trust, identification.conflict) ---------------
    weighting = fitted.weighting if cal is fitted.calibration else None
    if cal is not fitted.calibration:  # the guard's ILM fallback: its own misfit
        noise = noise_check(cal, given_sigma=options.plane_sigma, estimated_sigma=None,
                            probe_repeatability=options.probe_repeatability)
    conflict = prior_conflict(cal)
    trust_reasons: list[str] = []
    verdict = "ok"
    if noise.gross:
        verdict = "fragile"
        trust_reasons.append(noise.text())
    conv = prepared.assembled.conversion
    if weighting is not None and weighting.factor > 1:
        notes.append(_weighting_note(weighting, touches.count, conv, cal))
        if not weighting.resolved:
            trust_reasons.append(
                f"the prior-data conflict remains with the touches weighted as "
                f"{touches.count / weighting.factor**2:.3g} independent touches (k = "
                f"{weighting.factor:g}, the limit): the touches cannot be reconciled with the "
                "manufacturing tolerances")
    elif conflict is not None and conflict.fires:
        said = _conflict_sentence(conflict, conv, cal)
        if real_robot:
            verdict = "fragile"
            trust_reasons.append(said + "; with the prior and plane noise given, the touches "
                                 "count for more than they hold: use the default method "
                                 "(map, which weighs them by this test) or a larger "
                                 "--plane-noise-mm")
        else:
            warnings.append(said)
    chi2_note = chi2_by_construction(cal, estimated, weighting)
    if chi2_note is not None:
        cal = replace(cal, chi2_verdict=f"not a test: {chi2_note}",
                      warnings=tuple(w for w in cal.warnings if w != cal.chi2_verdict))
    tip_std: dict[str, Any] = dict(predicted_tip_std(problem, cal))
    scale = _scale(problem, cal, prepared.assembled, prepared.held_entries, options)
    notes += limits_text(problem, cal, tip_std, scale["statement"])
    if scale["warning"]:
        warnings.append(scale["warning"])
    outliers = fitted.outliers
    kept = np.ones(touches.count, dtype=bool)
    if outliers is not None and outliers.removed:
        kept[outliers.index] = False
    fitted_pb = problem.subset(kept) if not kept.all() else problem
    if cal.residuals_after.size != fitted_pb.count:  # a fit on another set of touches
        fitted_pb = problem
    split = unmodelled_split(noise.unmodelled_mm, cal.residuals_after[:fitted_pb.count],
                             fitted_pb.theta[:cal.residuals_after.size],
                             fitted_pb.plane_index()[:cal.residuals_after.size])
    noise = replace(noise, split=split)
    ff = frame_free_tip_std(problem, cal, unmodelled_mm=split.robot_mm,
                            noise_mm=noise.reference_mm)
    tip_std["frame_free"] = {"mean": ff["mean"], "max": ff["max"],
                             "configurations": ff["configurations"]}
    tip_std["parts"] = ff["parts"]
    notes.append(noise.text())
    held = held_sensitivity(problem, cal, kept, options.tolerances)
    line = held_text(held, options.tolerances)
    if line:
        notes.append(line)
    phi = problem.solution_phi(cal.values)
    if kept.all() and cal.residuals_after.size == touches.count:  # the fit's own distances
        after_all = cal.residuals_after
    else:
        after_all = outputs(loop, phi, touches.theta)[:, 0]
    warnings += far_off_plane(touches, after_all, "calibrated")
    if (cal.method not in ("map",) and not prepared.tolerance_prior
            and badly_conditioned(cal.noise_amplification_index)):
        # with the tolerance prior the prior determines weak directions
        K = problem.subset(kept).jacobian(phi)[0]
        warnings += conditioning(K, cal.free, cal.noise_amplification_index)
    if outliers is not None and outliers.count:
        lines = ", ".join(str(touches.lines[i]) if touches.lines else f"#{i}"
                          for i in outliers.index[:10])
        warnings.append(
            f"{touches.source}: {outliers.count} outlying touch(es) "
            f"(|z| > {outliers.threshold:g}) at line(s) {lines}"
            f"{' ...' if outliers.count > 10 else ''}: "
            + ("removed from the fit" if outliers.removed else
               "kept in the fit (remove them: option outliers=remove)"))
    elif outliers is not None:
        notes.append(f"outliers: no outliers found (no touch with |z| > {outliers.threshold:g}, "
                     f"{outliers.loss} loss)")
    if weighting is not None and not weighting.resolved and not kept_nominal:
        kept_nominal = True
        warnings.append(trust_reasons[-1] + "; the nominal model is kept")
    decision, reason = _decide(unfit, kept_nominal, verdict, trust_reasons, guard_result,
                               weighting, touches.count, baseline)
    if verdict == "fragile":
        warnings += [f"fragile: {r}" for r in trust_reasons]
    n = touches.theta.shape[1]
    labels = ((joint_names(conv.description) if conv is not None else None)
              or tuple(f"{'joint' if conv is not None else 'q'}{j + 1}" for j in range(n)))
    return CalibrationRun(
        calibration=cal, options=options, touches=touches, test=test, problem=problem,
        assembled=prepared.assembled, auto_fixed=prepared.auto_fixed,
        auto_fix_reasons=prepared.reasons, guard=guard_result, outliers=outliers,
        kept=kept, residuals_all_after=after_all,
        model=problem.model if kept_nominal else cal.model, kept_nominal=kept_nominal,
        notes=tuple(notes), warnings=tuple(cal.warnings) + tuple(warnings),
        predicted_tip_std=tip_std, scale=scale["statement"],
        prior_bound=tuple(prior_bound(cal)),
        description=None if isinstance(robot, Model) else robot,
        held_entries=prepared.held_entries, scale_detail=scale, did_not_fit=unfit,
        held_sensitivity=held, decision=decision, decision_reason=reason, verdict=verdict,
        trust_reasons=tuple(trust_reasons), noise=noise, weighting=weighting,
        conflict=conflict, chi2_note=chi2_note,
        touched_span=touched_span(touches.theta[kept], labels),
        parameter_entries=_entry_map(conflict if weighting is None else weighting.before,
                                     conv, cal))


def _entry_names(names: tuple[str, ...] | list[str], conv, cal: Calibration) -> list[str]:
    """Identification names in the user's terms (DH-table entries) where there are such."""
    if conv is None or conv.description.table is None:
        return list(names)
    try:
        entries = entry_of_parameters(conv, cal.nominal, tuple(names))
    except PlanecalError:
        return list(names)
    return [entries[nm].label if nm in entries else nm for nm in names]


def _entry_map(cf: PriorConflict | None, conv, cal: Calibration) -> dict[str, str]:
    """Identification name -> the user's entry, for the parameters of a conflict record."""
    if cf is None:
        return {}
    names = [p.name for p in cf.parameters]
    return dict(zip(names, _entry_names(names, conv, cal), strict=True))


def _conflict_sentence(cf: PriorConflict, conv, cal: Calibration) -> str:
    who = _entry_names(cf.at_fault, conv, cal) if cf.at_fault else []
    return (f"prior-data conflict: the touches moved weakly-seen parameters "
            f"{', '.join(who) if who else ''} further than their information allows "
            f"(M = {cf.statistic:.3g} over {cf.dof} weakly-informed directions, expected "
            f"{cf.dof}, p = {cf.p_value:.2g})").replace("parameters  further",
                                                         "parameters further")


def _weighting_note(w: Weighting, m: int, conv, cal: Calibration) -> str:
    assert w.before is not None
    line = _conflict_sentence(w.before, conv, cal)
    return (f"{line}: the touches' misfit is unmodelled error shared by nearby poses, so they "
            f"are weighted as {m / w.factor**2:.3g} independent touches (k = {w.factor:.3g}: "
            "their information is that of a plane noise k times their misfit)"
            + ("" if w.resolved else ", the limit; the conflict remains"))


def _decide(unfit: str | None, kept_nominal: bool, verdict: str, reasons: list[str],
            guard_result: Guard | None, weighting: Weighting | None,
            m: int, baseline: str = "nominal") -> tuple[str, str]:
    """The decision of a run and its one-sentence reason."""
    if unfit is not None:
        return "did_not_fit", f"the fit did not fit: {unfit}"
    if verdict == "fragile":
        return "refused", "the calibration is fragile: " + reasons[0]
    if kept_nominal:
        if guard_result is not None and guard_result.action == "nominal":
            return "nominal", guard_result.note
        return "nominal", reasons[-1] if reasons else "the nominal model is kept"
    why = "the calibration passes its checks"
    if guard_result is not None and np.isfinite(guard_result.calibrated_rms):
        why = (f"the calibration predicts held-out touches better than {baseline} "
               f"({guard_result.calibrated_rms:.3g} against {guard_result.nominal_rms:.3g} mm "
               f"RMS, {guard_result.folds}-fold)")
    if weighting is not None and weighting.factor > 1:
        why += (f", with the touches weighted as {m / weighting.factor**2:.3g} independent "
                "touches (prior-data conflict)")
    return "calibrated", why


def _explain_gross(robot: Model | RobotDescription, touches: Touches,
                   options: CalibrationOptions, noise: NoiseCheck) -> str | None:
    """A gross misfit that one given constraint explains: the sentence that refuses it.

    Each known separation is freed in turn (the plane stays parallel) and the touches are
    fitted again; if that brings the misfit back below the gross limit, the separation
    contradicts the touches.
    """
    for lab, given in options.separations.items():
        rest = {k: v for k, v in options.separations.items() if k != lab}
        opts = replace(options, separations=rest, guard=False, outliers=None)
        try:
            fitted = fit_touches(robot, touches, opts)
        except PlanecalError:
            continue
        c = fitted.calibration
        est = (c.settings or {}).get("plane_sigma_fit_mm")
        check = noise_check(c, given_sigma=options.plane_sigma, estimated_sigma=est
                            if options.plane_sigma is None else None,
                            probe_repeatability=options.probe_repeatability)
        if check.gross:
            continue
        sep = separation_of(fitted, lab)
        at = "" if sep is None else f" (they put it at {sep[0]:.4g} +- {sep[1]:.2g} mm)"
        return (f"the separation {lab}={given:g} mm contradicts the touches{at}: with it the "
                f"touches miss their planes by {noise.misfit_mm:.3g} mm RMS, "
                f"{noise.unmodelled_mm:.3g} mm beyond the repeatability, and without it by "
                f"{check.misfit_mm:.3g} mm; measure the separation again (along the reference "
                "plane's normal, positive towards the robot) or leave it out")
    return None


def _scale(problem: PlaneProblem, cal: Calibration, asm: Assembled,
           held: tuple[HeldEntry, ...], options: CalibrationOptions) -> dict:
    """``scale_info`` in the user's terms: held lengths named by their DH-table entry."""
    terms: dict[str, tuple[str, float, bool]] = {}
    for h in held:
        if h.entry.is_length and len(h.parameters) == 1:
            terms[h.parameters[0][0]] = (h.label, h.value, h.given)
    conv = asm.conversion
    if conv is not None and conv.description.table is not None:
        rest = tuple(nm for nm in cal.fixed if nm in cal.nominal.names and nm not in terms
                     and nm[0] in "ad" and not nm.startswith("alpha"))
        if rest:
            for nm, e in entry_of_parameters(conv, cal.nominal, rest).items():
                if e.is_length:
                    terms[nm] = (e.label, entry_value(conv.description, e),
                                 nm in options.fixed_values)
    info = scale_info(problem, cal, given=tuple(options.fixed_values), terms=terms)
    if info["warning"] and conv is not None and has_table(conv.description):
        info = scale_info(problem, cal, given=tuple(options.fixed_values), terms=terms,
                          hint=_longest_entry(conv, cal))
    return info


def _longest_entry(conv: Conversion, cal: Calibration) -> tuple[str, float] | None:
    """The user's determined link-length entry of largest magnitude (not the last row,
    which the probe shares): (label, nominal mm), the example of the scale warning."""
    desc = conv.description
    skip = undetermined_entries(conv, cal.nominal, cal.free)
    best = None
    for j in range(desc.n_joints - 1):
        for c in LENGTH_COLUMNS:
            e = Entry(j, c)
            v = entry_value(desc, e)
            if e not in skip and (best is None or abs(v) > abs(best[1])):
                best = (e.label, v)
    return best


def _calibrate_points(robot: Model | RobotDescription, touches: Touches,
                      options: CalibrationOptions, test: Touches | None) -> CalibrationRun:
    """Open-loop calibration from measured 3-D points (touches with x, y, z)."""
    if not isinstance(robot, Model):
        raise InputError(f"{touches.source}: point data (x,y,z) need an identification model")
    if options.plane_sigma is not None or options.outliers:
        raise InputError(f"{touches.source} has x,y,z columns (point model): plane noise and "
                         "outlier removal are for plane touches; give the point noise instead")
    if test is not None and test.points is None:
        raise InputError(f"{test.source}: point calibration needs x,y,z test columns")
    assert touches.points is not None  # calibrate() routes only point data here
    model = robot.with_values(options.fixed_values) if options.fixed_values else robot
    check_touches(touches, model)
    free = tuple(nm for nm in point_free_names(model, options.fixed) if nm not in BASE_NAMES)
    prior = resolve_prior(options, free) if options.method == "ilm" else None
    problem = PointProblem(
        model=model, theta=touches.theta, points=touches.points, fixed=options.fixed,
        point_sigma=options.point_sigma, joint_sigma=options.joint_sigma,
        prior_std=prior,  # none on the instrument frame (BASE_NAMES)
        test_theta=None if test is None else test.theta,
        test_points=None if test is None else test.points)
    cal = identify_points(problem, method=options.method, max_iter=options.max_iter)
    return CalibrationRun(
        calibration=cal, options=options, touches=touches, test=test, problem=problem,
        assembled=None, auto_fixed=(), auto_fix_reasons=(), guard=None, outliers=None,
        kept=np.ones(touches.count, dtype=bool), residuals_all_after=None, model=cal.model,
        kept_nominal=False, notes=(), warnings=tuple(cal.warnings), predicted_tip_std=None,
        scale="3-D points determine the scale", prior_bound=(), did_not_fit=did_not_fit(cal))

