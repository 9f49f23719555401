"""Reports: pure functions from a result to JSON data, text or a figure.

Boundary units: lengths mm, angles deg for values and corrections; std and the Table-4 style
tables in mm and mrad, as in seed Tables 3 and 4.
"""

from __future__ import annotations

import datetime
import platform
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.planes import multi_plane_loop
from planecal.core.pointmodel import BASE_NAMES
from planecal.core.problem import PlaneProblem, Touches, is_length, std_display, to_display
from planecal.data.io import model_to_dict
from planecal.identification.identify import Calibration
from planecal.identification.pipeline import CalibrationRun
from planecal.identification.points import PointCalibration
from planecal.identification.robust import outlier_dict
from planecal.identification.uncertainty import FRAME_STATEMENT, MIRROR_STATEMENT
from planecal.output.defaults import PER_TOUCH_LIST_MAX
from planecal.output.measured import accuracy_dict
from planecal.output.view3d import view_data
from planecal.robot.convert import Conversion
from planecal.robot.describe import RobotDescription
from planecal.robot.terms import (
    COLUMNS,
    Entry,
    calibrated_description,
    has_table,
    in_user_terms,
    joint_names,
    table_jacobian,
    table_std,
    tool_std,
    undetermined_entries,
)

FloatArray = npt.NDArray[np.float64]

IDENTIFICATION_NOTE = (
    "parameters, corrections, std, std_mrad, nominal, free, fixed and fixed_values are the "
    "identification model's parameters (frame -1 on the reference plane, rows gamma d a "
    "alpha beta; Ikits & Hollerbach section 3.1), not the robot description's DH table: "
    "that is description_table (the user's own rows, as written)")


def fmt(v: float, prec: int = 4, width: int = 0) -> str:
    """``v`` with ``prec`` decimals; a value that rounds to zero prints as 0 (never -0.0000
    or 1e-31)."""
    r = round(float(v), prec)
    if r == 0:
        r = 0.0
    return f"{r:{width}.{prec}f}"


def _clean(v: float, digits: int = 9) -> float:
    r = round(float(v), digits)
    return 0.0 if r == 0 else r


def _deg(name: str, v: float) -> float:
    return to_display(name, v)


def environment() -> dict:
    """Versions that decide the numbers: Python, numpy, scipy, platform (for RESULT.json)."""
    import scipy  # deferred: only its version is needed, when a result is written



    return {"python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "platform": platform.platform()}


def _fixed_values(cal) -> dict:
    """Held parameters and their values (mm, rad): robot ones from the model, plane ones
    from the calibration's record."""
    out = {}
    for nm in cal.fixed:
        if nm in getattr(cal, "fixed_values", {}):
            out[nm] = cal.fixed_values[nm]
        elif nm in cal.nominal.names:
            out[nm] = cal.nominal.value(nm)
    return out


HISTOGRAM_BINS = 50


def residual_summary(values: npt.ArrayLike | None) -> dict | None:
    """Summary of a per-touch list (mm, or unitless for normalised residuals): count, mean,
    std, rms, min, max, the 50/90/95/99 % quantiles of |value| and a ``HISTOGRAM_BINS``-bin
    histogram (``edges``, ``counts``). None for None."""
    if values is None:
        return None
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"count": 0}
    counts, edges = np.histogram(v, bins=HISTOGRAM_BINS)
    q = np.quantile(np.abs(v), [0.5, 0.9, 0.95, 0.99])
    return {"count": int(v.size), "mean": float(v.mean()), "std": float(v.std()),
            "rms": float(np.sqrt(np.mean(v * v))), "min": float(v.min()),
            "max": float(v.max()),
            "abs_quantiles": {"50": float(q[0]), "90": float(q[1]), "95": float(q[2]),
                              "99": float(q[3])},
            "histogram": {"edges": edges.tolist(), "counts": counts.tolist()}}


def _listed(count: int, lists: bool | None) -> bool:
    return count <= PER_TOUCH_LIST_MAX if lists is None else lists


def result_dict(cal: Calibration, extra: dict | None = None,
                test_theta: npt.NDArray[np.float64] | None = None, *,
                lists: bool | None = None) -> dict:
    """RESULT.json content. Keys named in the issues are public contracts; only add keys.

    ``parameters``, ``corrections`` and ``std`` are keyed by parameter name, in mm and deg.
    ``std_mrad`` repeats ``std`` with angles in mrad (seed Table 4). ``nominal`` holds the
    nominal value of each free parameter (mm, deg). ``test_theta`` (mt, n) rad, the test
    touches, adds ``residuals_test_before_mm`` (the nominal model's plane distances).
    ``lists``: write the per-touch lists (default: up to ``PER_TOUCH_LIST_MAX`` touches;
    above it they are null and ``per_touch`` summarises them).
    """
    listed = _listed(cal.poses, lists)
    test_count = 0 if cal.residuals_test is None else len(cal.residuals_test)
    test_listed = _listed(test_count, lists)

    def listing(a: npt.NDArray[np.float64] | None, ok: bool) -> list | None:
        return None if a is None or not ok else a.tolist()

    test_before = None
    if test_theta is not None and len(test_theta):
        test_before = tip_position(cal.nominal.params, np.asarray(test_theta))[:, 2]
    out = {
        "method": cal.method,
        "robot": cal.nominal.name,
        "parameters": {nm: _deg(nm, v) for nm, v in cal.values.items()},
        "corrections": {nm: _deg(nm, v) for nm, v in cal.corrections.items()},
        "std": {nm: _deg(nm, v) for nm, v in cal.std.items()},
        "std_mrad": {nm: std_display(nm, v) for nm, v in cal.std.items()},
        "free": list(cal.free),
        "fixed": list(cal.fixed),
        "fixed_values": {nm: _deg(nm, v) for nm, v in _fixed_values(cal).items()},
        "defined": list(cal.nominal.defined_names()),
        "rms_before_mm": cal.rms_before,
        "rms_after_mm": cal.rms_after,
        "rms_test_mm": cal.rms_test,
        "rms_test_before_mm": cal.rms_test_before,
        "chi2": cal.chi2,
        "chi2_expected": cal.chi2_expected,
        "chi2_std": cal.chi2_std,
        "chi2_region_99": list(cal.chi2_region) if cal.chi2_region else None,
        "chi2_verdict": cal.chi2_verdict,
        "dof": cal.dof,
        "condition_number": cal.condition_number,
        "noise_amplification_index": cal.noise_amplification_index,
        "observability": cal.observability,
        "singular_values": cal.singular_values.tolist(),
        "iterations": cal.iterations,
        "converged": cal.converged,
        "message": cal.message,
        "poses": cal.poses,
        "correlation": {"names": list(cal.free), "matrix": cal.correlation.tolist()},
        "high_correlations": [{"a": a, "b": b, "rho": r} for a, b, r in cal.high_correlations],
        "residuals_after_mm": listing(cal.residuals_after, listed),
        "residuals_before_mm": listing(cal.residuals_before, listed),
        "normalised_residuals": listing(cal.normalised_residuals, listed),
        "settings": cal.settings,
        "warnings": list(cal.warnings),
        "nominal": {nm: _deg(nm, cal.values[nm] - cal.corrections[nm]) for nm in cal.free},
        "residuals_test_mm": listing(cal.residuals_test, test_listed),
    }
    if test_before is not None:
        out["residuals_test_before_mm"] = listing(test_before, test_listed)
    if cal.theta_corrected is not None:
        out["theta_corrected_deg"] = listing(np.degrees(cal.theta_corrected), listed)
    if cal.error_directions:
        out["error_directions"] = [
            {"singular_value": d.singular_value, "remaining": d.remaining,
             "parameters": list(d.parameters), "weights": list(d.weights)}
            for d in cal.error_directions
        ]
    summaries = {"residuals_after_mm": residual_summary(cal.residuals_after),
                 "residuals_before_mm": residual_summary(cal.residuals_before),
                 "normalised_residuals": residual_summary(cal.normalised_residuals),
                 "residuals_test_mm": residual_summary(cal.residuals_test)}
    if test_before is not None:
        summaries["residuals_test_before_mm"] = residual_summary(test_before)
    per_touch = {"count": cal.poses, "listed": listed, "list_limit": PER_TOUCH_LIST_MAX,
                 "test_count": test_count, "test_listed": test_listed, "summaries": summaries}
    out["per_touch"] = per_touch
    if extra:
        out.update(extra)
    return out


def parameter_table(cal: Calibration) -> str:
    """Text table: nominal, calibrated, correction (mm/deg) and std (mm/mrad) per free parameter."""
    lines = [f"{'param':>8} {'nominal':>12} {'calibrated':>12} {'correction':>11} {'std':>9}  unit"]
    for nm in cal.free:
        nom = _deg(nm, cal.values[nm] - cal.corrections[nm])
        val = _deg(nm, cal.values[nm])
        cor = _deg(nm, cal.corrections[nm])
        sd = std_display(nm, cal.std[nm])
        unit = "mm" if is_length(nm) else "deg (std mrad)"
        lines.append(f"{nm:>8} {fmt(nom, 4, 12)} {fmt(val, 4, 12)} {fmt(cor, 4, 11)} "
                     f"{fmt(sd, 4, 9)}  {unit}")
    return "\n".join(lines)


def summary_text(cal: Calibration, table: bool = True) -> str:
    """A short human summary of a calibration (``table``: with the parameter table)."""
    L = [
        f"planecal {cal.method.upper()} calibration of {cal.nominal.name}: {cal.poses} touches, "
        f"{len(cal.free)} free parameters",
        f"  fixed: {', '.join(cal.fixed) if cal.fixed else 'none'}; "
        f"defined (structurally zero): {len(cal.nominal.defined_names())}",
        f"  RMS plane distance: before {cal.rms_before:.4f} mm, after {cal.rms_after:.4f} mm"
        + (f"; test {cal.rms_test_before:.4f} -> {cal.rms_test:.4f} mm" if cal.rms_test is not None
           else ""),
        f"  condition number {cal.condition_number:.2f}, noise amplification index "
        f"{cal.noise_amplification_index:.3e}",
        "  observability: " + ", ".join(f"{k}={v:.3g}" for k, v in cal.observability.items()),
        f"  iterations {cal.iterations}, {'converged' if cal.converged else 'NOT converged'}",
    ]
    if cal.chi2 is not None:
        L.append(f"  chi-square {cal.chi2:.1f}, expected {cal.chi2_expected:.0f} "
                 f"+- {cal.chi2_std:.1f}: {cal.chi2_verdict}")
    else:
        L.append("  chi-square: not computed (give the plane noise, option plane_sigma, to "
                 "judge the fit)")
    if cal.error_directions:
        best, worst = cal.error_directions[0], cal.error_directions[-1]
        L.append(f"  error directions: best reduced to {100 * best.remaining:.2f}% of its prior "
                 f"std ({', '.join(best.parameters)}), worst to {100 * worst.remaining:.2f}% "
                 f"({', '.join(worst.parameters)})")
    if cal.high_correlations:
        pairs = ", ".join(f"{a}/{b} ({r:+.3f})" for a, b, r in cal.high_correlations[:8])
        more = len(cal.high_correlations) - 8
        L.append(f"  highly correlated pairs (|rho| > 0.95): {pairs}"
                 + (f" and {more} more" if more > 0 else ""))
    for w in cal.warnings:
        L.append(f"  WARNING: {w}")
    if table:
        L.append(parameter_table(cal))
    return "\n".join(L)


def run_summary_text(run: CalibrationRun, internal: bool = False) -> str:
    """Summary of a ``pipeline.calibrate`` run in the user's terms.

    For a robot description with a DH table: the table as the user wrote it (nominal,
    calibrated, correction, std). The identification model's own parameters are printed
    only with ``internal`` (or when the robot is an identification model: then they are
    the user's terms).
    """
    cal = run.calibration
    terms = _terms(run)
    rows = description_table(run, terms)
    head = summary_text(cal, table=False)
    L = [f"decision: {DECISION_TEXT.get(run.decision, run.decision)}: {run.decision_reason}",
         head if internal else in_user_terms(head, run.parameter_terms)]
    if internal and run.assembled is not None and run.assembled.conversion is not None:
        L += [f"  identification model: {nt}" for nt in run.assembled.conversion.notes]
    if run.verdict != "ok":
        L += [f"  TRUST: {run.verdict}: {r}" for r in run.trust_reasons]
    ff = (run.predicted_tip_std or {}).get("frame_free")
    if ff:
        parts: dict = (run.predicted_tip_std or {}).get("parts") or {}
        L.append(f"  predicted 3-D error an external instrument sees (its frame and marker "
                 f"fitted): {ff['mean']:.3f} mm RMS over {ff['configurations']} touch poses, "
                 f"worst {ff['max']:.3f} mm (noise {parts.get('noise', 0):.3f}, unmodelled "
                 f"{parts.get('unmodelled', 0):.3f}, prior {parts.get('prior', 0):.3f} mm)")
    if rows is not None:
        L.append(description_table_text(rows, tool=description_tool(run, terms)))
    if rows is None or internal:
        if rows is not None:
            L.append("identification-model parameters (frame -1 on the reference plane; "
                     "not your DH table):")
        L.append(parameter_table(cal))
    return "\n".join(L)


def _cell(value_si: float, is_len: bool, digits: int = 9) -> float:
    return _clean(value_si if is_len else np.degrees(value_si), digits)


@dataclass(frozen=True)
class _DescriptionTerms:
    """What the user's-terms tables of one run share: the conversion, the user's
    description, the calibrated one in its convention, the table Jacobian and the entries
    plane touches do not determine (entry -> reason)."""

    conv: Conversion
    user: RobotDescription
    calibrated: RobotDescription
    convention: str
    J: FloatArray
    undetermined: dict[Entry | str, str]


AUTO_FIX_REASON = "auto-fix holds it at its nominal value: the touches cannot determine it"


def held_reasons(run: CalibrationRun) -> dict[str, str]:
    """Identification parameter -> why it is held, for what the run held without a value
    the user gave: frozen joints, auto-fix, ``fixed`` names."""
    out: dict[str, str] = {}
    for nm in run.options.fixed:
        out[nm] = f"held at its nominal value (option fixed={nm})"
    for nm in run.auto_fixed:
        out[nm] = AUTO_FIX_REASON
    if run.assembled is not None:
        out.update(run.assembled.held_reasons)
    return out


def _terms(run: CalibrationRun) -> _DescriptionTerms | None:
    """The shared part of ``description_table`` and ``description_tool`` (the table
    Jacobian costs 2 write-backs per free parameter: computed once per run)."""
    asm = run.assembled
    if asm is None or asm.conversion is None or not has_table(asm.conversion.description):
        return None
    conv = asm.conversion
    calibrated, convention = calibrated_description(conv, run.model)
    user = run.description if run.description is not None else conv.description
    free = run.calibration.free
    _, J = table_jacobian(conv, run.model, free)
    undetermined = undetermined_entries(conv, run.model, free, held_reasons(run))
    return _DescriptionTerms(conv, user, calibrated, convention, J, undetermined)


STATUS_TEXT = {"given": "held (given)", "nominal": "held (nominal)",
               "not_determined": "not determined"}
"""The std column of a held or not-determined entry in the printed table."""


def description_table(run: CalibrationRun, terms: _DescriptionTerms | None = None
                      ) -> list[dict] | None:
    """RESULT.json ``description_table``: the user's DH table, nominal and calibrated.

    One row per joint: ``joint`` (1-based), ``name`` (the description's joint name or None),
    ``entry`` ('joint4': the prefix of ``--fix joint4.d=...``), ``convention`` (the user's:
    standard_dh or modified_dh), and per column (theta_offset, d, a, alpha; ``beta`` only on
    a row that needs it; for modified DH a, alpha and beta are a_{j-1}, alpha_{j-1},
    beta_{j-1} as the user writes them) ``nominal``, ``calibrated``, ``correction`` (mm or
    deg), ``std`` (mm or mrad), ``unit``, ``std_unit``, ``held`` (None, 'given' or
    'nominal'), ``status`` ('calibrated', 'given', 'nominal' or 'not_determined') and
    ``reason`` (why an entry is not determined, else None). A not-determined entry (the
    base frame and the planes own it, a joint that never moves, ...:
    ``robot.terms.undetermined_entries``) is kept at its nominal value, ``held`` 'nominal',
    ``std`` None (no std: the touches say nothing about it). The calibrated table is
    ``export.to_description`` of the calibrated model in the description's convention; the
    std propagates the calibration covariance through the central-difference Jacobian of
    that table w.r.t. the identification parameters. None when the robot has no DH table.
    ``terms``: the run's shared part when the caller already has it.
    """
    terms = _terms(run) if terms is None else terms
    if terms is None:
        return None
    user, calibrated, convention = terms.user, terms.calibrated, terms.convention
    cal = run.calibration
    assert user.table is not None and calibrated.table is not None
    nominal_table = np.asarray(user.table, dtype=float)
    n = user.n_joints
    std = table_std(terms.J, cal.covariance, n)
    names = joint_names(user)
    held = {(h.entry.joint, h.entry.column): ("given" if h.given else "nominal")
            for h in run.held_entries}
    out = []
    for j in range(n):
        row: dict = {"joint": j + 1, "name": names[j] if names else None,
                     "entry": f"joint{j + 1}", "convention": convention}
        cols = list(COLUMNS) + (["beta"] if abs(calibrated.table[j, 4]) > 1e-12 or
                                abs(nominal_table[j, 4]) > 1e-12 else [])
        for k, c in enumerate(cols):
            is_len = c in ("d", "a")
            nom = _cell(nominal_table[j, k], is_len)
            val = _cell(calibrated.table[j, k], is_len)
            h = held.get((j, c))
            why = None if h or c == "beta" else terms.undetermined.get(Entry(j, c))
            if why == AUTO_FIX_REASON:  # held at nominal by auto-fix, like --fix ENTRY
                h = "nominal"
            status = h or ("not_determined" if why else "calibrated")
            sd = 0.0 if h else None if why else _clean(std[j, k] * (1.0 if is_len else 1e3), 9)
            row[c] = {"nominal": nom, "calibrated": val, "correction": _clean(val - nom, 9),
                      "std": sd, "unit": "mm" if is_len else "deg",
                      "std_unit": "mm" if is_len else "mrad",
                      "held": h or ("nominal" if why else None), "status": status,
                      "reason": why}
        out.append(row)
    return out


def description_tool(run: CalibrationRun, terms: _DescriptionTerms | None = None
                     ) -> dict | None:
    """RESULT.json ``description_tool``: the probe point in the last frame (x, y, z mm),
    nominal, calibrated, correction and std, like ``description_table`` (also ``status``
    'calibrated' or 'not_determined', and ``reason``; a not-determined axis has std None)."""
    terms = _terms(run) if terms is None else terms
    if terms is None:
        return None
    user, calibrated = terms.user, terms.calibrated
    sd = tool_std(terms.J, run.calibration.covariance, user.n_joints)
    out = {}
    for i, ax in enumerate("xyz"):
        why = terms.undetermined.get(ax)
        out[ax] = {"nominal": _clean(user.tool[i]), "calibrated": _clean(calibrated.tool[i]),
                   "correction": _clean(calibrated.tool[i] - user.tool[i]),
                   "std": None if why else _clean(sd[i]), "unit": "mm", "std_unit": "mm",
                   "status": "not_determined" if why else "calibrated", "reason": why}
    return out


_TEXT_ORDER = {"standard_dh": (*COLUMNS, "beta"),
               "modified_dh": ("alpha", "a", "beta", "theta_offset", "d")}
"""Column order of the printed table: as the user writes the rows."""


def description_table_text(rows: list[dict], run: CalibrationRun | None = None,
                           tool: dict | None = None) -> str:
    """Text of ``description_table``: one line per entry (mm and deg; std mm and mrad),
    the not-determined entries and why, then the tool point (``tool``:
    ``description_tool``'s, or computed from ``run``)."""
    conv = rows[0].get("convention", "") if rows else ""
    L = [f"your DH table ({conv}; lengths mm, angles deg, std mm / mrad):",
         f"{'entry':>22} {'nominal':>11} {'calibrated':>11} {'correction':>11} {'std':>14}"]
    reasons: dict[str, list[str]] = {}
    for row in rows:
        who = row["entry"] + (f" ({row['name']})" if row.get("name") else "")
        for c in _TEXT_ORDER.get(conv, (*COLUMNS, "beta")):
            if c not in row:
                continue
            e = row[c]
            status = e.get("status") or e["held"] or ""
            std = STATUS_TEXT[status] if status in STATUS_TEXT else fmt(e["std"], 4, 9)
            unit = e["unit"] if e["unit"] == "mm" else "deg (std mrad)"
            L.append(f"{who + '.' + c:>22} {fmt(e['nominal'], 4, 11)} "
                     f"{fmt(e['calibrated'], 4, 11)} {fmt(e['correction'], 4, 11)} "
                     f"{std:>14}  {unit}")
            if status == "not_determined":
                reasons.setdefault(str(e.get("reason")), []).append(f"{row['entry']}.{c}")
    for why, entries in reasons.items():
        L.append(f"  not determined by plane touches, kept at nominal in the table and every "
                 f"export: {', '.join(entries)}: {why}")
    if any("beta" in row for row in rows):
        where = ("after the row" if conv != "modified_dh" else
                 "before the joint rotation, with the row's alpha and a")
        L.append(f"  beta: Hayati's extra rotation Ry(beta) {where} (nearly parallel axes), "
                 "rows " + ", ".join(r["entry"] for r in rows if "beta" in r))
    if tool is None and run is not None:
        tool = description_tool(run)
    if tool:
        L.append("  tool point (mm): " + ", ".join(
            f"{ax} {fmt(tool[ax]['calibrated'], 4)} (correction "
            f"{fmt(tool[ax]['correction'], 4)}, "
            + ("not determined" if tool[ax].get("std") is None else
               f"std {fmt(tool[ax]['std'], 4)}") + ")" for ax in "xyz"))
        for ax in "xyz":
            if tool[ax].get("std") is None:
                L.append(f"  tool {ax} not determined by plane touches, kept at nominal: "
                         f"{tool[ax].get('reason')}")
    return "\n".join(L)


DECISION_TEXT = {"calibrated": "use the calibrated model", "nominal": "keep the nominal model",
                 "refused": "refused (nothing exported)", "did_not_fit": "did not fit"}
"""How each ``CalibrationRun.decision`` reads."""


def trust_dict(run: CalibrationRun) -> dict:
    """RESULT.json ``trust``: the checks that need no ground truth (``identification.trust``,
    ``identification.conflict``)."""
    before = run.weighting.before if run.weighting is not None else run.conflict
    fault = set(before.at_fault) if before is not None else set()
    rows = []
    if before is not None:
        for pc in before.parameters:
            rows.append({"name": pc.name, "entry": run.parameter_entries.get(pc.name, pc.name),
                         "z": pc.z, "r": pc.r, "shift_z": pc.shift_z,
                         "flagged": pc.name in fault})
    return {
        "verdict": run.verdict, "reasons": list(run.trust_reasons),
        "noise": None if run.noise is None else run.noise.as_dict(),
        "chi2_by_construction": run.chi2_note is not None, "chi2_note": run.chi2_note,
        "prior_conflict": rows,
        "conflict": None if run.conflict is None else run.conflict.as_dict(),
        "weighting": None if run.weighting is None else run.weighting.as_dict(
            int(run.kept.sum())),
    }


POSTERIOR_CONFIGURATIONS = 200
"""Most touch configurations a RESULT.json posterior keeps (evenly spaced)."""


def posterior_record(run: CalibrationRun) -> dict | None:
    """RESULT.json ``posterior``: what sequential design needs (``design.sequential``): the
    calibrated identification model, every parameter value (SI), the free parameters'
    covariance (mm, rad), the planes' specs, the reference label, the description's
    base-from-plane transform, the noise behind the touches' information, a sample of the
    touch configurations (rad) and the parameters at fault."""
    problem = run.problem
    if not isinstance(problem, PlaneProblem) or run.assembled is None:
        return None
    cal = run.calibration
    phi = problem.solution_phi(cal.values)
    theta = problem.theta
    if theta.shape[0] > POSTERIOR_CONFIGURATIONS:
        theta = theta[np.linspace(0, theta.shape[0] - 1,
                                  POSTERIOR_CONFIGURATIONS).round().astype(int)]
    conv = run.assembled.conversion
    conflict = run.weighting.before if run.weighting is not None else run.conflict
    sigma = problem.plane_sigma or (run.noise.misfit_mm if run.noise is not None else None)
    prior = (cal.settings or {}).get("prior_std") or {}
    return {
        "model": model_to_dict(cal.model), "names": list(problem.names),
        "phi": [float(v) for v in phi], "free": list(cal.free),
        "covariance": np.asarray(cal.covariance, dtype=float).tolist(),
        "planes": [{"label": sp.label, "normal": [float(v) for v in sp.normal],
                    "offset_mm": float(sp.offset), "parallel": bool(sp.parallel),
                    "offset_known": sp.offset_known} for sp in problem.planes],
        "reference": run.assembled.labels[0],
        "base_from_plane": None if conv is None else np.asarray(
            conv.base_from_plane, dtype=float).tolist(),
        "plane_sigma_mm": sigma, "configurations_rad": theta.tolist(),
        "at_fault": [] if conflict is None else list(conflict.at_fault),
        "prior_std": {nm: float(v) for nm, v in prior.items() if np.isfinite(v)},
    }


def created_now() -> str:
    """RESULT.json ``created``: the current time, ISO 8601 UTC to the second
    (``2026-03-01T14:05:09Z``)."""
    now = datetime.datetime.now(datetime.UTC)
    return now.isoformat(timespec="seconds").replace("+00:00", "Z")


def run_result_dict(run: CalibrationRun, provenance: dict | None = None, *,
                    points: Touches | None = None,
                    points_paths: list[str] | None = None,
                    lists: bool | None = None) -> dict:
    """RESULT.json of a ``pipeline.calibrate`` run: ``result_dict`` plus how it was run.

    ``provenance`` (version, command, environment, data and input file hashes, ...) is
    added as given: what ``planecal calibrate`` writes is this with its own provenance, so
    the Python call and the command give the same numbers. ``created`` (``created_now``)
    is added unless the provenance has it. ``points``: external 3-D points (joint readings
    and x, y, z in an instrument's frame, never used by the calibration) add ``accuracy``
    (``measured.accuracy_dict``: nominal against calibrated); ``points_paths`` their files.
    ``lists``: as ``result_dict`` (default: per-touch lists up to ``PER_TOUCH_LIST_MAX``
    touches, summaries above); ``per_touch_table`` has the full lists.
    """
    cal = run.calibration
    extra = dict(provenance or {})
    extra.setdefault("created", created_now())
    if run.assembled is None:  # point model
        assert isinstance(cal, PointCalibration)
        return point_result_dict(cal, extra)
    asm = run.assembled
    extra.update({
        "warnings": list(run.warnings),
        "assembly": {"planes": list(asm.labels), "frozen_joints": list(asm.frozen_joints),
                     "held_for_frozen_joints": list(asm.held), "notes": list(run.notes),
                     "identification_notes": [] if asm.conversion is None else
                     list(asm.conversion.notes),
                     "case": None if asm.conversion is None else asm.conversion.case},
        "planes": cal.planes,
        "rms_per_plane_mm": cal.rms_per_plane,
        "guard": None if run.guard is None else {
            "folds": run.guard.folds, "nominal_rms_mm": run.guard.nominal_rms,
            "calibrated_rms_mm": run.guard.calibrated_rms, "action": run.guard.action,
            "note": run.guard.note,
            **_heldout_lists(run.guard, _listed(run.touches.count, lists))},
    })
    if points is not None:
        extra["accuracy"] = accuracy_dict(run, points, points_paths)
    extra["did_not_fit"] = run.did_not_fit
    extra["decision"] = {"decision": run.decision, "reason": run.decision_reason}
    extra["trust"] = trust_dict(run)
    extra["touched_span"] = run.touched_span
    extra["posterior"] = posterior_record(run)
    if run.held_sensitivity is not None:
        hs = run.held_sensitivity
        extra["std_conditional_on"] = list(hs["held"])
        extra["std_with_held"] = {nm: _deg(nm, v) for nm, v in hs["std"].items()}
        extra["std_with_held_mrad"] = {nm: std_display(nm, v) for nm, v in hs["std"].items()}
        extra["held_tolerance"] = {nm: std_display(nm, v) for nm, v in hs["tolerance"].items()}
    extra["view3d"] = view_data(run)  # the report's 3-D view (output.view3d, issue 16.4)
    terms = _terms(run)
    rows = description_table(run, terms)
    extra["identification_parameters_note"] = IDENTIFICATION_NOTE
    if run.parameter_terms:
        extra["parameter_terms"] = dict(run.parameter_terms)
    if rows is not None:
        extra["description_table"] = rows
        extra["description_tool"] = description_tool(run, terms)
    if run.held_entries:
        extra["held_entries"] = [
            {"entry": h.label, "spec": h.spec, "value": _cell(h.value, h.entry.is_length),
             "nominal": _cell(h.nominal, h.entry.is_length),
             "unit": "mm" if h.entry.is_length else "deg", "given": h.given,
             "identification_parameters": [p for p, _ in h.parameters], "note": h.note}
            for h in run.held_entries]
    if run.predicted_tip_std is not None:
        extra["predicted_tip_std_mm"] = dict(run.predicted_tip_std)
        extra["scale"] = run.scale
        if run.scale_detail is not None:
            extra["scale_detail"] = dict(run.scale_detail)
        extra["frame"] = FRAME_STATEMENT
        extra["prior_bound"] = list(run.prior_bound)
        extra["not_checked_by_planes"] = [
            "the base frame (a plane fixes 3 of its 6 degrees of freedom)",
            "the geometry between planes (each plane's pose is fitted)", MIRROR_STATEMENT]
    if run.options.auto_fix:
        extra["auto_fix"] = [f"auto-fix: fixed {why}" for why in run.auto_fix_reasons]
    if run.outliers is not None:
        extra["outliers"] = outlier_dict(run.outliers, cal, run.touches.theta,
                                         run.touches.lines, after=run.residuals_all_after)
        if not _listed(run.touches.count, lists):
            for k in ("normalised_all", "residuals_robust_mm", "residuals_all_after_mm"):
                extra["outliers"][k] = None
    test = run.test
    problem = run.problem
    planes = getattr(problem, "planes", ())
    return result_dict(cal, extra, test_theta=None if test is None or planes else test.theta,
                       lists=lists)


PER_TOUCH_COLUMNS = ("touch", "line", "plane", "set", "kept", "residual_before_mm",
                     "residual_after_mm", "normalised_residual")
"""Columns of ``per_touch_table`` (and of ``--residuals-out``), then q1..qn_corrected_deg
for ILM fits."""


def per_touch_table(run: CalibrationRun) -> dict[str, npt.NDArray]:
    """Every touch's numbers, the full lists behind RESULT.json's ``per_touch`` summaries.

    Column -> (m + mt,) array, calibration touches first, then the test touches: ``touch``
    (1-based in its file set), ``line`` (file line, 0 when unknown), ``plane`` (label),
    ``set`` ('calibration' or 'test'), ``kept`` (1 when the final fit used the touch; 0 for
    a removed outlier and for test touches), ``residual_before_mm`` (nominal model) and
    ``residual_after_mm`` (calibrated model: every touch, kept or removed),
    ``normalised_residual`` (NaN where not fitted) and, for ILM fits, ``q<k>_corrected_deg``
    (the corrected joint readings, NaN where not fitted). Plane touches only.
    """
    cal, t = run.calibration, run.touches
    m = t.count
    kept = np.asarray(run.kept, dtype=bool)
    after = (run.residuals_all_after if run.residuals_all_after is not None
             else np.full(m, np.nan))

    def on_kept(values: npt.ArrayLike | None, shape: tuple[int, ...] = ()) -> FloatArray:
        out = np.full((m, *shape), np.nan)
        if values is not None:
            out[kept] = np.asarray(values, dtype=float)
        return out

    before = on_kept(cal.residuals_before)
    normalised = on_kept(cal.normalised_residuals)
    labels = np.array(t.plane if t.plane is not None else ["reference"] * m, dtype=object)
    cols: dict[str, list[npt.NDArray]] = {
        "touch": [np.arange(1, m + 1)], "line": [np.asarray(t.lines or (0,) * m, dtype=int)],
        "plane": [labels], "set": [np.full(m, "calibration", dtype=object)],
        "kept": [kept.astype(int)], "residual_before_mm": [before],
        "residual_after_mm": [after], "normalised_residual": [normalised]}
    corrected = None
    if cal.theta_corrected is not None:
        corrected = on_kept(np.degrees(cal.theta_corrected), (t.theta.shape[1],))
    test = run.test
    if test is not None and cal.residuals_test is not None:
        mt = test.count
        test_labels = (test.plane if test.plane is not None else ["reference"] * mt)
        nominal = run_result_test_before(run)
        for k, v in (("touch", np.arange(1, mt + 1)),
                     ("line", np.asarray(test.lines or (0,) * mt, dtype=int)),
                     ("plane", np.array(test_labels, dtype=object)),
                     ("set", np.full(mt, "test", dtype=object)), ("kept", np.zeros(mt, int)),
                     ("residual_before_mm", nominal),
                     ("residual_after_mm", np.asarray(cal.residuals_test, dtype=float)),
                     ("normalised_residual", np.full(mt, np.nan))):
            cols[k].append(v)
        if corrected is not None:
            corrected = np.vstack([corrected, np.full((mt, corrected.shape[1]), np.nan)])
    table = {k: np.concatenate(v) for k, v in cols.items()}
    if corrected is not None:
        for j in range(corrected.shape[1]):
            table[f"q{j + 1}_corrected_deg"] = corrected[:, j]
    return table


def run_result_test_before(run: CalibrationRun) -> FloatArray:
    """(mt,) plane distances of the test touches with the nominal model (mm)."""
    pb = run.problem
    assert isinstance(pb, PlaneProblem) and pb.test_theta is not None
    tp = (np.zeros(len(pb.test_theta), dtype=np.intp) if pb.test_plane_of is None
          else np.asarray(pb.test_plane_of, dtype=np.intp))
    loop = multi_plane_loop(pb.model.params.shape, tp, pb.planes)
    return loop(pb.phi_bar, pb.test_theta)[0][:, 0]


def _heldout_lists(g, listed: bool = True) -> dict:
    """The guard's per-touch held-out residuals (mm, touch order), when it computed them;
    above ``PER_TOUCH_LIST_MAX`` touches (``listed`` False) null, with their summaries."""
    if g.nominal_residuals is None or g.calibrated_residuals is None:
        return {}
    if not listed:
        return {"heldout_nominal_mm": None, "heldout_calibrated_mm": None,
                "heldout_summaries": {
                    "heldout_nominal_mm": residual_summary(g.nominal_residuals),
                    "heldout_calibrated_mm": residual_summary(g.calibrated_residuals)}}
    return {"heldout_nominal_mm": np.round(g.nominal_residuals, 6).tolist(),
            "heldout_calibrated_mm": np.round(g.calibrated_residuals, 6).tolist()}


def point_result_dict(cal: PointCalibration, extra: dict | None = None) -> dict:
    """RESULT.json content for a point calibration: ``report.result_dict`` plus the
    point-specific keys (``measurement``, ``rms_per_axis_mm``, ``instrument_from_base``)."""
    from scipy.spatial.transform import Rotation  # heavy: keeps planecal --help fast



    out = result_dict(cal, extra)
    T = cal.instrument_from_base
    out.update({
        "measurement": "points",
        "defined": list(cal.defined),
        "fixed_values": {nm: out["fixed_values"][nm] for nm in cal.fixed},
        "rms_per_axis_mm": cal.rms_per_axis.tolist(),
        "rms_after_mm": cal.rms_after,
        "instrument_from_base": {
            "matrix": T.tolist(),
            "translation_mm": T[:3, 3].tolist(),
            "rotation_vector_deg": np.degrees(Rotation.from_matrix(T[:3, :3]).as_rotvec())
            .tolist()},
        "instrument_from_working": cal.instrument_from_working.tolist(),
        "base_parameters_note": ("gamma0, d0, a0, alpha0, beta0, gamma1 are coordinates of "
                                 "frame 0 in the working frame (instrument_from_working)"),
    })
    return out


def point_summary_text(cal: PointCalibration) -> str:
    """Short human summary of a point calibration."""

    L = [f"planecal {cal.method.upper()} open-loop calibration of {cal.nominal.name} from "
         f"3-D points (x,y,z columns: point model): {cal.poses} poses, {len(cal.free)} free "
         f"parameters ({len(BASE_NAMES)} instrument frame, {len(cal.free) - len(BASE_NAMES)} "
         "robot)",
         f"  fixed: {', '.join(cal.fixed) or 'none'}; defined (structurally zero): "
         f"{', '.join(cal.defined)}",
         f"  RMS 3-D distance: before {cal.rms_before:.4f} mm, after {cal.rms_after:.4f} mm "
         f"(per axis {', '.join(f'{v:.4f}' for v in cal.rms_per_axis)} mm)"
         + (f"; test {cal.rms_test_before:.4f} -> {cal.rms_test:.4f} mm"
            if cal.rms_test is not None else ""),
         f"  condition number {cal.condition_number:.2f}, noise amplification index "
         f"{cal.noise_amplification_index:.3e}; iterations {cal.iterations}, "
         f"{'converged' if cal.converged else 'NOT converged'}"]
    if cal.chi2 is not None:
        L.append(f"  chi-square {cal.chi2:.1f}, expected {cal.chi2_expected:.0f} +- "
                 f"{cal.chi2_std:.1f}: {cal.chi2_verdict}")
    else:
        L.append("  chi-square: not computed (give the point noise, option point_sigma, to "
                 "judge the fit)")
    for w in cal.warnings:
        L.append(f"  WARNING: {w}")
    L.append(f"{'param':>8} {'calibrated':>12} {'std':>9}  unit")
    for nm in cal.free:
        if nm in BASE_NAMES:
            continue
        unit = "mm" if is_length(nm) else "deg (std mrad)"
        L.append(f"{nm:>8} {to_display(nm, cal.values[nm]):12.4f} "
                 f"{std_display(nm, cal.std[nm]):9.4f}  {unit}")
    t = cal.instrument_from_base[:3, 3]
    L.append(f"  instrument frame: robot frame 0 at ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) mm")
    return "\n".join(L)
