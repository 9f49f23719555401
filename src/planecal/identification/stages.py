"""The stages of a plane calibration, and the options that steer them.

``calibrate`` (``identification.pipeline``) runs them in order; cross-validation, the guard,
pose selection and the studies call the same stages, so that every number planecal reports
comes from one pipeline:

1. ``prepare``: assemble the problem (descriptions, several planes, frozen joints,
   ``data.assemble``), apply the options (noise, prior, held values), and optionally fix
   what the touches cannot determine (``auto_fix_problem``: two passes, at the start and at
   the solution with the noise level the fit shows).
2. ``fit``: identify (NLS or ILM, ``identification.identify``), optionally after a robust
   first pass that reports or removes outliers (``identification.robust``).

Units: mm and rad.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.core.problem import PlaneProblem, Touches, is_length
from planecal.errors import IdentifiabilityError, InputError, PlanecalError
from planecal.identification.assemble import Assembled, assemble
from planecal.identification.conflict import Weighting, prior_conflict, weigh_touches
from planecal.identification.defaults import PIPELINE_METHODS, PROBE_REPEATABILITY_MM
from planecal.identification.identify import (
    DEFAULT_PRIOR_STD,
    Calibration,
    did_not_fit,
    identify,
)
from planecal.identification.observability import auto_fix
from planecal.identification.priors import Tolerances, calibrate_with_tolerances, tolerance_prior
from planecal.identification.robust import (
    DEFAULT_THRESHOLD,
    LOSSES,
    MODES,
    Outliers,
    detect_outliers,
    identify_robust,
)
from planecal.robot.describe import RobotDescription
from planecal.robot.terms import (
    HeldEntry,
    hold_entries,
    in_user_terms,
    parameter_terms,
    set_entries,
)

FloatArray = npt.NDArray[np.float64]

AUTO_FIX_SIGMA = 0.1
"""Plane noise (mm) assumed by auto-fix when none is given: a direction whose one-std
displacement under this noise exceeds 1 m or 1 rad is fixed (observability's noise test)."""
GUARD_PLANE_SIGMA = 0.25
"""Plane noise (mm) the guard's ILM fallback assumes when none is given (the order of the
touch scatter of an industrial probe; the paper's sigma_plane)."""
SAMPLE_TOUCHES = 20_000
"""Above this many touches, the statistics that need many fits run on a plane-stratified
sample of this many (seeded by ``guard_seed``): the plane-noise estimate and the prior-data
conflict weighting of a tolerance-prior fit, and the guard's folds. The fit itself always
uses every touch (warm-started at the sample's solution). 20,000 touches estimate the plane
noise to 0.5% and a held-out RMS to about 1%."""


@dataclass(frozen=True)
class CalibrationOptions:
    """How ``calibrate`` calibrates. Every default is visible here. Units: mm and rad.

    Attributes
    ----------
    method : {'auto', 'nls', 'ilm', 'map'}
        'nls': least squares on the plane distances. 'ilm': the Implicit Loop Method
        (joint noise, prior). 'map': ILM with the manufacturing-tolerance prior
        (``identification.priors``: joint zeros loose, machined lengths and twists tight,
        set-up free) and the plane noise estimated from the touches unless given. 'auto'
        (default): 'map' for a robot description (a real robot), 'nls' for an
        identification model (the paper's simulated robot).
    tolerances : the tolerances of the 'map' prior (mm, rad).
    fixed : names held at their nominal value (identification-model names, or plane
        parameters ``<label>.u/.v/.e``).
    fixed_values : name -> value (mm, rad) for held parameters of an identification model
        given at another value than the model's.
    fixed_entries : DH-table entries of a robot description to hold, in the user's terms:
        ``'joint4.d'`` (joint k 1-based as in the table, columns theta_offset, d, a, alpha)
        or ``'<joint name>.d'`` -> value (mm, rad) or None (its nominal value). The value is
        set in the description before conversion, and the identification parameter the
        entry is (``robot.terms.hold_entries``) is held.
    auto_fix : also hold the minimal set of parameters the touches cannot determine.
    reference : the plane label that carries frame -1 (None: the first in the data).
    parallel : plane labels known to be parallel to the reference plane.
    separations : label -> known offset (mm) of a parallel plane from the reference plane.
    plane_sigma : plane/probe noise std, mm (chi-square for NLS; required by ILM).
    point_sigma : instrument noise std per axis, mm (point data with x, y, z).
    joint_sigma : (n,) joint reading noise std, rad (ILM); None = 0.
    prior_std : name -> ILM prior std (mm, rad; inf = none), for free parameters.
    prior_default : (mm, rad) ILM prior std of every free parameter not in ``prior_std``,
        by kind; None: ``identify.DEFAULT_PRIOR_STD``.
    start : ILM prior mean (an identification model with the rows of the robot's), or None
        for the robot itself.
    max_iter : iteration limit of the Gauss-Helmert engine.
    outliers : None, 'report' or 'remove' (a robust first pass, ``identification.robust``).
    outlier_threshold, outlier_loss : |normalised residual| limit and robust loss.
    guard : run the k-fold cross-validation against the nominal model
        (``identification.crossval.guard``).
    guard_folds, guard_seed : its folds and the seed of their (plane-stratified) assignment.
    guard_plane_sigma : plane noise (mm) of the guard's ILM fallback when ``plane_sigma`` is
        None.
    temper : weigh the touches by the prior-data conflict test (``identification.conflict``)
        in a fit with the tolerance prior ('map', and 'ilm' of a robot description without a
        given prior): when the touches move weakly-seen parameters further than their
        information allows, their weight is lowered until they do not.
    probe_repeatability : repeatability of one touch, mm (``PROBE_REPEATABILITY_MM``): what
        the misfit is compared with (``identification.trust``).
    sample : above this many touches the noise estimate, the conflict weighting and the
        guard run on a plane-stratified sample of this many (``SAMPLE_TOUCHES``); None: on
        every touch.
    """

    method: str = "auto"
    tolerances: Tolerances = field(default_factory=Tolerances)
    fixed: tuple[str, ...] = ()
    fixed_values: dict[str, float] = field(default_factory=dict)
    fixed_entries: dict[str, float | None] = field(default_factory=dict)
    auto_fix: bool = False
    reference: str | None = None
    parallel: tuple[str, ...] = ()
    separations: dict[str, float] = field(default_factory=dict)
    plane_sigma: float | None = None
    point_sigma: tuple[float, float, float] | None = None
    joint_sigma: FloatArray | None = None
    prior_std: dict[str, float] | None = None
    prior_default: tuple[float, float] | None = None
    start: Model | None = None
    max_iter: int = 50
    outliers: str | None = None
    outlier_threshold: float = DEFAULT_THRESHOLD
    outlier_loss: str = "cauchy"
    guard: bool = True
    guard_folds: int = 5
    guard_seed: int = 0
    guard_plane_sigma: float = GUARD_PLANE_SIGMA
    temper: bool = True
    probe_repeatability: float = PROBE_REPEATABILITY_MM
    sample: int | None = SAMPLE_TOUCHES

    def __post_init__(self) -> None:
        if self.method not in PIPELINE_METHODS:
            raise InputError(f"method '{self.method}' is not one of "
                             f"{', '.join(PIPELINE_METHODS)}")
        if self.outliers is not None and self.outliers not in MODES:
            raise InputError(f"outliers '{self.outliers}' is not one of {', '.join(MODES)}")
        if self.outlier_loss not in LOSSES:
            raise InputError(f"outlier loss '{self.outlier_loss}' is not one of "
                             f"{', '.join(LOSSES)}")
        if not (np.isfinite(self.outlier_threshold) and self.outlier_threshold > 0):
            raise InputError("the outlier threshold must be a finite number > 0")
        if self.max_iter < 1:
            raise InputError("the iteration limit must be at least 1")
        if self.guard_folds < 2:
            raise InputError("the guard needs at least 2 folds")
        for what, v in (("plane noise sigma", self.plane_sigma),
                        ("guard plane noise sigma", self.guard_plane_sigma),
                        ("probe repeatability", self.probe_repeatability)):
            if v is not None and not (np.isfinite(v) and v > 0):
                raise InputError(f"the {what} must be a finite number > 0, got {v!r}")
        for nm, v in self.fixed_values.items():
            if not np.isfinite(v):
                raise InputError(f"the value held for {nm} must be finite, got {v!r}")
        for lab, v in self.separations.items():
            if not np.isfinite(v):
                raise InputError(f"the separation of plane {lab} must be finite, got {v!r}")
        object.__setattr__(self, "fixed", tuple(dict.fromkeys(
            tuple(self.fixed) + tuple(self.fixed_values))))
        object.__setattr__(self, "parallel", tuple(self.parallel))


@dataclass(frozen=True)
class Prepared:
    """The problem as it will be solved, and how it was built.

    ``problem`` has the options applied and the auto-fixed names held; ``auto_fixed`` and
    ``reasons`` say which and why (one line each); ``held_entries`` the DH-table entries
    held in the user's terms (``CalibrationOptions.fixed_entries``).
    """

    assembled: Assembled
    problem: PlaneProblem
    auto_fixed: tuple[str, ...]
    reasons: tuple[str, ...]
    held_entries: tuple[HeldEntry, ...] = ()
    tolerance_prior: bool = False  # the fit's prior is the manufacturing-tolerance prior


@dataclass(frozen=True)
class Fitted:
    """A prepared problem and its calibration (and the outliers of a robust first pass)."""

    calibration: Calibration
    assembled: Assembled
    problem: PlaneProblem  # as solved (with the auto-fixed names held)
    auto_fixed: tuple[str, ...]
    reasons: tuple[str, ...]
    outliers: Outliers | None = None
    weighting: Weighting | None = None  # the prior-data conflict test and its weighting


def _auto_fix_at(problem: PlaneProblem, phi: FloatArray, sigma: float | None
                 ) -> tuple[tuple[str, ...], list[str]]:
    J, _ = problem.projected_jacobian(phi)
    return auto_fix(J, problem.free, values=phi[problem.free_index()], sigma=sigma)


def auto_fix_problem(problem: PlaneProblem, method: str, max_iter: int,
                     sigma: float | None) -> tuple[PlaneProblem, tuple[str, ...], list[str]]:
    """Fix what the touches cannot determine, in two passes (``observability.auto_fix``).

    Pass 1 at the start, with the noise test at ``sigma`` (default ``AUTO_FIX_SIGMA``);
    pass 2 at the solution of a fit of the rest, with the noise level that fit shows (at
    least ``AUTO_FIX_SIGMA``): some directions are exactly null only at the solution.
    Returns the problem with the names held, the names, and one reason line per name.
    """
    def hold(pb: PlaneProblem, more: tuple[str, ...]) -> PlaneProblem:
        pb = replace(pb, fixed=pb.fixed + tuple(more),
                     prior_std=None if pb.prior_std is None else
                     {k: v for k, v in pb.prior_std.items() if k not in more})
        return pb

    more, reasons = _auto_fix_at(problem, problem.phi_bar, sigma or AUTO_FIX_SIGMA)
    names = list(more)
    problem = hold(problem, more)
    first = identify(problem, method=method, max_iter=max_iter, check_rank=False)
    P, N = first.poses, len(first.free)
    s2 = sigma or max(first.rms_after * np.sqrt(P / max(P - N, 1)), AUTO_FIX_SIGMA)
    phi = problem.solution_phi(first.values)
    more, why = _auto_fix_at(problem, phi, s2)
    if more:
        names += more
        reasons += [w + f" (found at the solution, noise level {s2:.3g} mm)" for w in why]
        problem = hold(problem, more)
    return problem, tuple(names), reasons


def default_prior(free: tuple[str, ...], length_mm: float = DEFAULT_PRIOR_STD[0],
                  angle_rad: float = DEFAULT_PRIOR_STD[1]) -> dict[str, float]:
    """The same prior std on every free parameter by its kind (mm for lengths, rad)."""
    return {nm: (length_mm if is_length(nm) else angle_rad) for nm in free}


def resolve_prior(options: CalibrationOptions, free: tuple[str, ...],
                  dropped: tuple[str, ...] = ()) -> dict[str, float] | None:
    """The ILM prior std of each free parameter from ``prior_std`` and ``prior_default``.

    Names in ``prior_std`` must be free (or among ``dropped``, the auto-fixed ones).
    """
    given = dict(options.prior_std or {})
    unknown = sorted(set(given) - set(free) - set(dropped))
    if unknown:
        raise InputError(f"prior std given for {', '.join(unknown)}, which "
                         f"{'is' if len(unknown) == 1 else 'are'} not free "
                         f"(free parameters: {', '.join(free)})")
    out = default_prior(free, *options.prior_default) if options.prior_default else {}
    out.update({k: v for k, v in given.items() if k in free})
    return out or None


def test_plane_index(assembled: Assembled, test: Touches) -> npt.NDArray[np.intp] | None:
    """(mt,) plane index of test touches on the assembled problem's planes."""
    if test.plane is None or not assembled.problem.planes:
        return None
    unknown = sorted(set(test.plane) - set(assembled.labels))
    if unknown:
        raise InputError(f"{test.source}: plane(s) {unknown} are not in the data "
                         f"(planes: {', '.join(assembled.labels)})")
    return np.array([assembled.labels.index(p) for p in test.plane], dtype=np.intp)


def resolve_method(robot: Model | RobotDescription,
                   options: CalibrationOptions) -> CalibrationOptions:
    """``options`` with 'auto' resolved: 'map' for a robot description, 'nls' for a model."""
    if options.method != "auto":
        return options
    return replace(options, method="nls" if isinstance(robot, Model) else "map")


def assemble_in_terms(robot: Model | RobotDescription, touches: Touches, *,
                      fixed: tuple[str, ...] = (),
                      fixed_entries: dict[str, float | None] | None = None,
                      **kwargs) -> tuple[Assembled, tuple[HeldEntry, ...]]:
    """``assemble`` with DH-table entries of a description held in the user's terms.

    ``fixed_entries``: entry -> value (mm, rad) or None (nominal), as
    ``CalibrationOptions.fixed_entries``: the values are set in the description before
    conversion, and the identification parameters each entry is are held
    (``robot.terms.hold_entries``, which refuses an entry plane touches do not determine).
    ``kwargs`` go to ``assemble``. Returns the assembly and the held entries.
    """
    parsed: list = []
    if fixed_entries:
        if isinstance(robot, Model):
            raise InputError(f"option fixed={next(iter(fixed_entries))}: DH-table entries "
                             "are for a robot description; an identification model's "
                             "parameters are fixed by name (e.g. a2=432.3)")
        robot, parsed = set_entries(robot, fixed_entries)
    asm = assemble(robot, touches, fixed=fixed, **kwargs)
    held: tuple[HeldEntry, ...] = ()
    if parsed:
        assert asm.conversion is not None  # a description
        model = asm.problem.model
        # what the touches could determine: not what a frozen joint makes unobservable
        candidates = tuple(nm for nm in model.free_names() if nm not in asm.held)
        held = hold_entries(asm.conversion, model, parsed, candidates, asm.held_reasons)
        more = tuple(nm for h in held for nm, _ in h.parameters)
        asm = replace(asm, problem=replace(asm.problem, fixed=tuple(dict.fromkeys(
            asm.problem.fixed + more))), notes=asm.notes + tuple(h.note for h in held))
    return asm, held


def message_in_terms(robot: Model | RobotDescription, touches: Touches,
                     reference: str | None, text: str) -> str:
    """A refusal's message for a description with its identification names in the user's
    terms (``robot.terms.parameter_terms`` of its own assembly); unchanged for a model, or
    when the assembly itself fails."""
    if isinstance(robot, Model) or not any(c.isdigit() for c in text):
        return text
    try:
        asm = assemble(robot, touches, reference=reference)
    except PlanecalError:
        return text
    assert asm.conversion is not None  # a description
    return in_user_terms(text, parameter_terms(asm.conversion, asm.problem.model))


def prepare(robot: Model | RobotDescription, touches: Touches, options: CalibrationOptions,
            test: Touches | None = None) -> Prepared:
    """Stage 1: the identification problem as it will be solved (see the module docstring)."""
    options = resolve_method(robot, options)
    if isinstance(robot, Model) and options.fixed_values:
        robot = robot.with_values(options.fixed_values)
    asm, held = assemble_in_terms(robot, touches, fixed=options.fixed,
                                  fixed_entries=options.fixed_entries,
                                  reference=options.reference, parallel=options.parallel,
                                  separations=options.separations,
                                  plane_sigma=options.plane_sigma)
    pb = asm.problem
    if not isinstance(robot, Model) and options.fixed_values:
        pb = replace(pb, model=pb.model.with_values(options.fixed_values))
    if options.start is not None:
        start = options.start
        if start.params.shape != pb.model.params.shape or start.conventions != \
                pb.model.conventions:
            raise InputError("the start model's rows do not match the robot's "
                             "identification model")
        pb = replace(pb, model=start.with_values(options.fixed_values)
                     if options.fixed_values else start)
    if options.method == "ilm":
        pb = replace(pb, joint_sigma=options.joint_sigma)
    if test is not None:
        pb = pb.with_test(test.theta, test_plane_index(asm, test))
    fixed_more: tuple[str, ...] = ()
    reasons: list[str] = []
    # a robot description's ILM without a given prior uses the manufacturing tolerances, as
    # 'map' does (the paper's 2 mm / 2 mrad is for its simulated robot: on a real one it lets
    # machined lengths absorb unmodelled error by millimetres)
    tolerance = options.method == "map" or (
        options.method == "ilm" and not isinstance(robot, Model)
        and options.prior_std is None and options.prior_default is None)
    if options.auto_fix and tolerance:
        reasons.append("nothing: the tolerance prior determines every robot direction "
                       "(a direction the touches cannot see stays at its nominal value), and "
                       "the set-up parameters have a wide prior")
    elif options.auto_fix:
        pb, fixed_more, reasons = auto_fix_problem(pb, options.method, options.max_iter,
                                                   options.plane_sigma)
    if options.method == "ilm":
        pb = replace(pb, prior_std=tolerance_prior(pb.model, pb.free, options.tolerances)
                     if tolerance else resolve_prior(options, pb.free, fixed_more))
    return Prepared(assembled=asm, problem=pb, auto_fixed=fixed_more, reasons=tuple(reasons),
                    held_entries=held, tolerance_prior=tolerance)


def sample_index(plane_index: npt.NDArray[np.intp], count: int,
                 rng: np.random.Generator) -> npt.NDArray[np.intp]:
    """(count,) sorted rows of a plane-stratified random sample (each plane in proportion,
    at least 4 touches per plane where it has them)."""
    m = plane_index.size
    if count >= m:
        return np.arange(m, dtype=np.intp)
    out = []
    labels, sizes = np.unique(plane_index, return_counts=True)
    for lab, size in zip(labels, sizes, strict=True):
        rows = np.flatnonzero(plane_index == lab)
        take = min(size, max(4, int(round(count * size / m))))
        out.append(rng.choice(rows, size=take, replace=False))
    return np.sort(np.concatenate(out)).astype(np.intp)


def _tolerance_fit(pb: PlaneProblem, options: CalibrationOptions,
                   start: FloatArray | None) -> tuple[Calibration, PlaneProblem, float,
                                                      Weighting | None]:
    """The tolerance-prior fit, its problem as solved, the plane noise estimate (mm) and the
    prior-data conflict weighting (``fit``). Above ``options.sample`` touches the noise
    estimate and the weighting run on a sample (``SAMPLE_TOUCHES``) and the fit of every
    touch starts at the sample's solution: the touches' effective number found on the
    sample, m_s / k_s^2, is kept for all of them (more touches of the same poses' shared
    error add no information), k = sqrt(m / m_eff); if the full fit still shows a
    conflict, it is weighed again from there."""
    def weigh(mp_pb: PlaneProblem, sigma: float, cal0: Calibration,
              warm0: FloatArray | None) -> tuple[Calibration, Weighting]:
        def refit(k: float) -> Calibration:
            return identify(replace(mp_pb, plane_sigma=sigma * k), method="ilm",
                            max_iter=options.max_iter, check_rank=False, warm=warm0)
        return weigh_touches(cal0, refit)

    if options.sample is None or pb.count <= options.sample:
        mp = calibrate_with_tolerances(pb, options.tolerances, sigma=options.plane_sigma,
                                       max_iter=options.max_iter,
                                       warm=None if options.outliers else start)
        if not options.temper:
            return mp.calibration, mp.problem, mp.sigma_mm, None
        cal, w = weigh(mp.problem, mp.sigma_mm, mp.calibration, None)
        return cal, replace(mp.problem, plane_sigma=mp.sigma_mm * w.factor), mp.sigma_mm, w
    rows = sample_index(pb.plane_index(), options.sample,
                        np.random.default_rng(options.guard_seed))
    sub = pb.subset(rows)
    ms = calibrate_with_tolerances(sub, options.tolerances, sigma=options.plane_sigma,
                                   max_iter=options.max_iter, warm=start)
    cal_s, w_s = ms.calibration, None
    if options.temper:
        cal_s, w_s = weigh(ms.problem, ms.sigma_mm, ms.calibration, None)
    k = 1.0 if w_s is None or w_s.factor <= 1 else float(
        np.sqrt(pb.count / (sub.count / w_s.factor**2)))
    full = replace(pb, prior_std=ms.prior_std, plane_sigma=ms.sigma_mm * k)
    phi_s = sub.solution_phi(cal_s.values)
    cal = identify(full, method="ilm", max_iter=options.max_iter, check_rank=False,
                   warm=phi_s)
    if not options.temper:
        return cal, full, ms.sigma_mm, None
    after = prior_conflict(cal)
    w = Weighting(k, w_s.before if w_s is not None else after, after, True,
                  0 if w_s is None else w_s.fits)
    if after is not None and after.fires:  # the full data's conflict: weigh again from k
        cal, w2 = weigh(full, ms.sigma_mm * k, cal, full.solution_phi(cal.values))
        w = Weighting(k * w2.factor, w.before, w2.after, w2.resolved, w.fits + w2.fits)
        full = replace(full, plane_sigma=ms.sigma_mm * k * w2.factor)
    return cal, full, ms.sigma_mm, w


def fit(prepared: Prepared, options: CalibrationOptions,
        warm: tuple[tuple[str, ...], FloatArray] | None = None) -> Fitted:
    """Stage 2: identify the prepared problem (after a robust first pass if asked).

    A fit with the tolerance prior ('map', or a description's ILM without a given prior)
    weighs the touches by the prior-data conflict test (``identification.conflict``) unless
    ``options.temper`` is False. ``warm``: (names, phi) of a similar problem's solution, a
    warm start when the names are this problem's (``identify``'s ``warm``: the same fit,
    fewer steps).
    """
    pb = prepared.problem
    outliers = None
    start = None
    if warm is not None and warm[0] == pb.names:  # the free values only; held ones stay
        start = pb.phi_bar.copy()
        start[pb.free_index()] = np.asarray(warm[1], dtype=float)[pb.free_index()]
    if prepared.tolerance_prior:
        if options.outliers:
            # the robust pass is a plain fit: hold what the touches alone cannot determine
            more, _ = _auto_fix_at(pb, pb.phi_bar, options.plane_sigma or AUTO_FIX_SIGMA)
            outliers = detect_outliers(replace(pb, fixed=pb.fixed + tuple(more),
                                               prior_std=None),
                                       loss=options.outlier_loss,
                                       threshold=options.outlier_threshold)
            if options.outliers == "remove" and outliers.count:
                keep = np.setdiff1d(np.arange(pb.count), outliers.index)
                pb = pb.subset(keep)
                outliers = replace(outliers, removed=True)
        cal, problem, sigma_fit, weighting = _tolerance_fit(pb, options, start)
        settings = {
            **cal.settings, "tolerances": {
                "joint_offset_mrad": options.tolerances.offset_rad * 1e3,
                "length_mm": options.tolerances.length_mm,
                "twist_mrad": options.tolerances.twist_rad * 1e3,
                "tool_mm": options.tolerances.tool_mm},
            "plane_sigma_estimated": options.plane_sigma is None,
            "plane_sigma_fit_mm": sigma_fit}
        warnings = cal.warnings
        if weighting is not None:
            settings["touch_weight"] = weighting.as_dict(problem.count)
            if weighting.factor > 1:
                # the chi-square of a fit whose noise was raised on purpose is no test
                warnings = tuple(w for w in warnings if w != cal.chi2_verdict)
        cal = replace(cal, method=options.method, settings=settings, warnings=warnings)
        return Fitted(calibration=cal, assembled=prepared.assembled, problem=problem,
                      auto_fixed=prepared.auto_fixed, reasons=prepared.reasons,
                      outliers=outliers, weighting=weighting)
    if options.outliers:
        cal, outliers = identify_robust(pb, mode=options.outliers, method=options.method,
                                        max_iter=options.max_iter, loss=options.outlier_loss,
                                        threshold=options.outlier_threshold)
    elif options.method == "nls" or _no_prior(pb):
        try:
            cal = identify(pb, method=options.method, max_iter=options.max_iter, warm=start)
        except IdentifiabilityError as err:  # perhaps only at a start far from the truth
            cal = _continuation(pb, options, None, err)
        if did_not_fit(cal):
            cal = _continuation(pb, options, cal)
    else:
        cal = identify(pb, method=options.method, max_iter=options.max_iter, warm=start)
    return Fitted(calibration=cal, assembled=prepared.assembled, problem=pb,
                  auto_fixed=prepared.auto_fixed, reasons=prepared.reasons, outliers=outliers)


def _no_prior(pb: PlaneProblem) -> bool:
    """True when every free parameter's ILM prior std is infinite (no prior)."""
    return pb.prior_std is not None and set(pb.free) <= set(pb.prior_std) and all(
        not np.isfinite(pb.prior_std[nm]) for nm in pb.free)


def _continuation(pb: PlaneProblem, options: CalibrationOptions, first: Calibration | None,
                  error: IdentifiabilityError | None = None) -> Calibration:
    """A second start for a fit without a prior (NLS, or ILM with infinite prior std) that did
    not fit, or that the rank check refused at a start far from the truth: ILM with the
    default prior from the nominal model (which cannot run away), then the same fit from its
    solution (checked for identifiability there). The better fit (by RSS) is kept; if it
    still did not fit, its warnings say so. Without a first fit, the rank check's error is
    raised again when the second start does not pass it either."""
    sigma = options.plane_sigma if options.plane_sigma is not None else \
        options.guard_plane_sigma
    tries = [] if first is None else [first]
    try:
        ilm = identify(replace(pb, plane_sigma=sigma, prior_std=None), method="ilm",
                       max_iter=options.max_iter, check_rank=False)
        tries.append(identify(pb, method=options.method, max_iter=options.max_iter,
                              start=pb.solution_phi(ilm.values)))
    except PlanecalError:
        if first is None and error is not None:
            raise error from None
    if not tries:
        assert error is not None
        raise error
    best = min(tries, key=lambda c: c.rms_after if c.converged else np.inf)
    note = ("second start (continuation from an ILM fit with the default prior"
            + (", the rank check having refused the nominal start" if first is None else "")
            + "): " + ("it fitted" if not did_not_fit(best) else "it did not help"))
    why = did_not_fit(best)
    extra = (note,) + ((f"did not fit: {why}",) if why else ())
    return replace(best, warnings=best.warnings + extra)


def separation_of(fitted: Fitted, label: str) -> tuple[float, float] | None:
    """(offset e, its std) in mm of the parallel plane ``label`` in a fit where it is free
    (the separation from the reference plane, along its normal), or None."""
    nm = f"{label}.e"
    cal = fitted.calibration
    if nm not in cal.values:
        return None
    return float(cal.values[nm]), float(cal.std.get(nm, np.nan))


def fit_touches(robot: Model | RobotDescription, touches: Touches, options: CalibrationOptions,
                test: Touches | None = None,
                warm: tuple[tuple[str, ...], FloatArray] | None = None) -> Fitted:
    """Both stages: prepare, then fit (no guard; ``pipeline.calibrate`` adds it).
    ``warm``: as ``fit``'s."""
    options = resolve_method(robot, options)
    return fit(prepare(robot, touches, options, test), options, warm)
