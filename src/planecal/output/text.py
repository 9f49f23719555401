"""Text reports of the analyses the commands print: pure functions from a result to lines.

Units as printed: lengths mm, std of angles mrad (``core.problem.std_display``).
"""

from __future__ import annotations

import numpy as np

from planecal.core.problem import std_display
from planecal.design.select import RANDOM_REFERENCE, TouchSelection
from planecal.identification.observability import ObservabilityReport


def observability_lines(report: ObservabilityReport) -> list[str]:
    """The printed report of ``identification.observability.observability_report``."""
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
    out.append(f"{'param':>8}{m // 2:>12}{m:>12}{2 * m:>12}")
    for k, nm in enumerate(report.free):
        out.append(f"{nm:>8}{std_display(nm, report.half_std[k]):>12.4g}"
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
