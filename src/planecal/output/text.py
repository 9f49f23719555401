"""Text reports of the analyses the commands print: pure functions from a result to lines.

Units as printed: lengths mm, std of angles mrad (``core.problem.std_display``).
"""

from __future__ import annotations

import csv
import io

import numpy as np

from planecal.core.problem import std_display
from planecal.design.poses import PoseStudy, study_table
from planecal.design.select import RANDOM_REFERENCE, TouchSelection
from planecal.identification.crossval import Split
from planecal.identification.identify import chi2_region
from planecal.identification.observability import ObservabilityReport
from planecal.robot.terms import in_user_terms
from planecal.studies.descmc import DescriptionMonteCarlo
from planecal.studies.experiment import MonteCarlo


def observability_lines(report: ObservabilityReport, terms: dict[str, str] | None = None
                        ) -> list[str]:
    """The printed report of ``identification.observability.observability_report``;
    ``terms``: identification name -> the user's term (``robot.terms.parameter_terms``), for
    a robot description."""
    terms = terms or {}
    lines = _observability_lines(report, terms)
    return [in_user_terms(line, terms) for line in lines]


def _observability_lines(report: ObservabilityReport, names: dict[str, str]) -> list[str]:
    ind, idn = report.indices, report.identifiability
    o = ind.as_dict()
    out = [f"planecal observability: {report.robot}, {report.poses} touches, "
           f"{len(report.free)} free parameters"
           + (f", fixed {', '.join(report.fixed)}" if report.fixed else ""), "",
           "observability indices (unit-norm columns, nominal model):",
           f"  O1 (D-opt, Borm & Menq)     {o['O1']:.4g}",
           f"  O2 (1/condition number)     {o['O2']:.4g}   condition number "
           f"{ind.condition_number:.2f}",
           f"  O3 (s_min, E-opt)           {o['O3']:.4g}",
           f"  O4 (noise amplification)    {o['O4']:.4g}",
           f"  O5 (1/sum 1/s)              {o['O5']:.4g}",
           f"  A-optimality (1/sum s^-2)   {o['A_optimality']:.4g}", "",
           "singular values: " + " ".join(f"{s:.3g}" for s in ind.singular_values), ""]
    out.append("weakest directions (parameter: weight in column-scaled units):")
    for d in idn.null_directions + idn.weak_directions:
        terms = ", ".join(f"{p} {w:+.2f}" for p, w in zip(d.parameters, d.weights, strict=True))
        out.append(f"  s = {d.singular_value:.3g} ({d.kind}): {terms}")
    out += ["", "identifiability: " + idn.message(), ""]
    sig = report.sigma
    m = report.poses
    out.append(f"predicted std for sigma_plane = {sig} mm (mm / mrad); the same kind of "
               f"poses, {m // 2} (random halves, median), {m} (this set), {2 * m} (x 1/sqrt 2):")
    w = max([8] + [len(names.get(nm, nm)) for nm in report.free])
    out.append(f"{'param':>{w}}{m // 2:>12}{m:>12}{2 * m:>12}")
    for k, nm in enumerate(report.free):
        out.append(f"{names.get(nm, nm):>{w}}{std_display(nm, report.half_std[k]):>12.4g}"
                   f"{std_display(nm, report.std[k]):>12.4g}"
                   f"{std_display(nm, report.double_std[k]):>12.4g}")
    return out


def selection_lines(selection: TouchSelection) -> list[str]:
    """The printed report of ``design.select.select_touches``."""
    sel, res, ind = selection, selection.exchange, selection.selected
    lines: list[str] = []
    if sel.auto_fixed:
        lines.append("no --fix given; auto-fix holds: " + " ".join(sel.reasons))
    ref = sel.reference
    lines += [
        f"selected {sel.count} of {sel.candidates} candidates maximising {sel.index} "
        f"({len(sel.free)} free parameters) in {sel.seconds:.2f} s: greedy start "
        f"{res.start_value:.4g}, after {res.swaps} exchanges {res.value:.4g}",
        f"random choice of {sel.count} ({RANDOM_REFERENCE} draws): median "
        f"{np.median(ref):.4g}, best {ref.max():.4g}; selected / median = "
        f"{res.value / np.median(ref):.2f}",
        "selected set: " + ", ".join(f"{k}={v:.4g}" for k, v in ind.as_dict().items())
        + f", condition number {ind.condition_number:.2f}",
    ]
    return lines


def montecarlo_lines(mc: MonteCarlo | DescriptionMonteCarlo) -> list[str]:
    """The printed table of a Monte Carlo (``studies.experiment.montecarlo`` or, for a robot
    description, ``studies.descmc.description_montecarlo``), per method (mm / mrad)."""
    out = []
    reasons = getattr(mc, "failed_reasons", {})
    for meth, failed in getattr(mc, "failed", {}).items():
        if failed:
            why = "; ".join(f"{k} x {w}" for w, k in reasons.get(meth, {}).items())
            out.append(f"{meth.upper()}: {failed} trial{'s' if failed > 1 else ''} left out"
                       + (f": {why}" if why else ""))
    for meth, s in mc.summaries.items():
        lo, hi = chi2_region(s.chi2_expected)
        inside = float(np.mean((s.chi2 >= lo) & (s.chi2 <= hi)))
        out += [
            f"{meth.upper()}: {s.trials} trials, {s.converged} converged; chi-square mean "
            f"{s.chi2_mean:.1f} against expected {s.chi2_expected:.0f} "
            f"({100 * (s.chi2_mean / s.chi2_expected - 1):+.1f}%), sd {np.std(s.chi2):.1f} "
            f"against {np.sqrt(2 * s.chi2_expected):.1f}; {100 * inside:.1f}% inside the 99% "
            f"region; KS p = {s.chi2_ks_pvalue():.3f}",
            f"{'param':>8}{'bias':>10}{'emp std':>10}{'rep std':>10}{'rep/emp':>9}"
            f"{'bias/std':>9}{'cover95':>9}   (mm / mrad)",
        ]
        for r in s.rows:
            ratio = r.mean_reported_std / r.empirical_std if r.empirical_std > 0 else np.nan
            out.append(
                f"{r.name:>8}{std_display(r.name, r.bias):>10.4f}"
                f"{std_display(r.name, r.empirical_std):>10.4f}"
                f"{std_display(r.name, r.mean_reported_std):>10.4f}{ratio:>9.3f}"
                f"{r.bias / r.empirical_std:>9.2f}{100 * r.coverage95:>8.1f}%")
        if meth == "map":
            out.append("  (map estimates the plane noise from the touches, so its chi-square "
                       "equals the expectation by construction: judge the coverage)")
        cov = np.array([r.coverage95 for r in s.rows])
        rat = np.array([r.mean_reported_std / r.empirical_std for r in s.rows])
        out.append(f"  coverage range {100 * cov.min():.1f}-{100 * cov.max():.1f}%, reported/"
                   f"empirical std range {rat.min():.3f}-{rat.max():.3f}")
        out.append("")
    return out


POSE_STUDY_COLUMNS = ("kind", "size", "draws", "mean", "min", "p10", "p25", "median", "p75",
                      "p90", "max", "trend")


def pose_study_csv(study: PoseStudy) -> str:
    """posestudy.csv of ``design.poses.pose_study``: a comment line, then ``study_table``."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=POSE_STUDY_COLUMNS, lineterminator="\n")
    w.writeheader()
    for row in study_table(study):
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return (f"# planecal posestudy: NAI (O4) of random subsets; trend {study.trend.model}, "
            f"a={study.trend.a:.6g}, b={study.trend.b:.6g}\n" + buf.getvalue())


def validation_lines(splits: list[Split]) -> list[str]:
    """The printed table of ``identification.crossval.validate`` and its verdict."""
    lines = [f"{'split':40}{'nominal':>10}{'calibrated':>12}{'fit':>8}  (held-out RMS, mm; "
             "held-out planes refitted)"]
    for s in splits:
        if s.error:
            lines.append(f"{s.name:40}  not calibrated: {s.error}")
        else:
            lines.append(f"{s.name:40}{s.nominal_rms:>10.4f}{s.calibrated_rms:>12.4f}"
                         f"{s.fit_rms:>8.4f}  {'better' if s.better else 'WORSE than nominal'}")
    lines.append(validation_verdict(splits))
    return lines


def validation_verdict(splits: list[Split]) -> str:
    """One sentence: how many splits predict held-out touches at least as well as the
    nominal model, how many worse, how many could not be calibrated."""
    worse = [s for s in splits if s.error is None and not s.better]
    failed = [s for s in splits if s.error is not None]
    good = len(splits) - len(worse) - len(failed)
    text = (f"{good} of {len(splits)} splits predict held-out touches at least as well as "
            "the nominal model")
    if worse:
        text += (f"; {len(worse)} predict worse than the nominal model: the calibration "
                 "overfits; fix more parameters or add touches")
    if failed:
        text += f"; {len(failed)} not calibrated (the reason is on their line)"
    return text
