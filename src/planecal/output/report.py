"""Reports: pure functions from a result to JSON data, text or a figure.

Boundary units: lengths mm, angles deg for values and corrections; std and the Table-4 style
tables in mm and mrad, as in seed Tables 3 and 4.
"""

from __future__ import annotations

import platform

import numpy as np
import numpy.typing as npt
import scipy

from planecal.core.kinematics import tip_position
from planecal.core.pointmodel import BASE_NAMES
from planecal.core.problem import is_length, std_display, to_display
from planecal.identification.identify import Calibration
from planecal.identification.pipeline import CalibrationRun
from planecal.identification.points import PointCalibration
from planecal.identification.robust import outlier_dict
from planecal.output.view3d import view_data


def _deg(name: str, v: float) -> float:
    return to_display(name, v)


def environment() -> dict:
    """Versions that decide the numbers: Python, numpy, scipy, platform (for RESULT.json)."""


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


def result_dict(cal: Calibration, extra: dict | None = None,
                test_theta: npt.NDArray[np.float64] | None = None) -> dict:
    """RESULT.json content. Keys named in the issues are public contracts; only add keys.

    ``parameters``, ``corrections`` and ``std`` are keyed by parameter name, in mm and deg.
    ``std_mrad`` repeats ``std`` with angles in mrad (seed Table 4). ``nominal`` holds the
    nominal value of each free parameter (mm, deg). ``test_theta`` (mt, n) rad, the test
    touches, adds ``residuals_test_before_mm`` (the nominal model's plane distances).
    """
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
        "residuals_after_mm": cal.residuals_after.tolist(),
        "residuals_before_mm": cal.residuals_before.tolist(),
        "normalised_residuals": cal.normalised_residuals.tolist(),
        "settings": cal.settings,
        "warnings": list(cal.warnings),
        "nominal": {nm: _deg(nm, cal.values[nm] - cal.corrections[nm]) for nm in cal.free},
        "residuals_test_mm": None if cal.residuals_test is None else cal.residuals_test.tolist(),
    }
    if test_theta is not None and len(test_theta):
        out["residuals_test_before_mm"] = tip_position(cal.nominal.params,
                                                       np.asarray(test_theta))[:, 2].tolist()
    if cal.theta_corrected is not None:
        out["theta_corrected_deg"] = np.degrees(cal.theta_corrected).tolist()
    if cal.error_directions:
        out["error_directions"] = [
            {"singular_value": d.singular_value, "remaining": d.remaining,
             "parameters": list(d.parameters), "weights": list(d.weights)}
            for d in cal.error_directions
        ]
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
        lines.append(f"{nm:>8} {nom:12.4f} {val:12.4f} {cor:11.4f} {sd:9.4f}  {unit}")
    return "\n".join(lines)


def summary_text(cal: Calibration) -> str:
    """A short human summary of a calibration."""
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
        L.append("  chi-square: not computed (give --plane-noise-mm to judge the fit)")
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
    L.append(parameter_table(cal))
    return "\n".join(L)


def run_result_dict(run: CalibrationRun, provenance: dict | None = None) -> dict:
    """RESULT.json of a ``pipeline.calibrate`` run: ``result_dict`` plus how it was run.

    ``provenance`` (version, command, environment, data and input file hashes, ...) is
    added as given: what ``planecal calibrate`` writes is this with its own provenance, so
    the Python call and the command give the same numbers.
    """
    cal = run.calibration
    extra = dict(provenance or {})
    if run.assembled is None:  # point model
        assert isinstance(cal, PointCalibration)
        return point_result_dict(cal, extra)
    asm = run.assembled
    extra.update({
        "warnings": list(run.warnings),
        "assembly": {"planes": list(asm.labels), "frozen_joints": list(asm.frozen_joints),
                     "held_for_frozen_joints": list(asm.held), "notes": list(run.notes),
                     "case": None if asm.conversion is None else asm.conversion.case},
        "planes": cal.planes,
        "rms_per_plane_mm": cal.rms_per_plane,
        "guard": None if run.guard is None else {
            "folds": run.guard.folds, "nominal_rms_mm": run.guard.nominal_rms,
            "calibrated_rms_mm": run.guard.calibrated_rms, "action": run.guard.action,
            "note": run.guard.note},
    })
    extra["did_not_fit"] = run.did_not_fit
    extra["view3d"] = view_data(run)  # the report's 3-D view (output.view3d, issue 16.4)
    if run.predicted_tip_std is not None:
        extra["predicted_tip_std_mm"] = dict(run.predicted_tip_std)
        extra["scale"] = run.scale
        extra["prior_bound"] = list(run.prior_bound)
        extra["not_checked_by_planes"] = [
            "the base frame (a plane fixes 3 of its 6 degrees of freedom)",
            "the geometry between planes (each plane's pose is fitted)"]
    if run.options.auto_fix:
        extra["auto_fix"] = [f"auto-fix: fixed {why}" for why in run.auto_fix_reasons]
    if run.outliers is not None:
        extra["outliers"] = outlier_dict(run.outliers, cal, run.touches.theta,
                                         run.touches.lines, after=run.residuals_all_after)
    test = run.test
    problem = run.problem
    planes = getattr(problem, "planes", ())
    return result_dict(cal, extra, test_theta=None if test is None or planes else test.theta)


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
        L.append("  chi-square: not computed (give --point-noise-mm to judge the fit)")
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
