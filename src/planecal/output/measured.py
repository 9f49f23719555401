"""Measured accuracy of a calibration: RESULT.json ``accuracy`` from external points.

``accuracy_dict(run, points, paths)`` scores the nominal and the calibrated robot of a
``pipeline.calibrate`` run against external 3-D points (a laser tracker: joint readings and
x, y, z in the instrument's own frame, as ``planecal accuracy`` reads them). Each model gets
its own instrument frame and marker fit (``identification.accuracy.accuracy``), then its 3-D
RMS, max, per-axis RMS, the frame-free inter-distance RMS and the 3-D error of every point.
The points never enter the calibration. Points whose joint readings lie outside the range
the calibration touches covered are counted: a calibration is only claimed inside it.
Lengths mm, angles deg.
"""

from __future__ import annotations

import numpy as np

from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.identification.accuracy import AccuracyReport, accuracy
from planecal.identification.pipeline import CalibrationRun
from planecal.identification.trust import outside_span_mask, touched_span
from planecal.robot.describe import RobotDescription
from planecal.robot.export import to_description

SPAN_MARGIN_DEG = 0.5
"""A point is inside the touched span when every joint reading lies within the touches'
range widened by this margin (repeated runs of one programme differ by ~0.01 deg)."""

METHOD = ("instrument frame (6) and marker on the last link (3) fitted per model by least "
          "squares, as planecal accuracy does; 3-D error = |measured - fitted| per point")


def _scores(r: AccuracyReport) -> dict:
    return {"rms_mm": r.rms_mm, "max_mm": r.max_mm,
            "per_axis_rms_mm": [float(v) for v in r.per_axis_rms_mm],
            "interdistance_rms_mm": r.interdistance_rms_mm,
            "interdistance_max_mm": r.interdistance_max_mm,
            "marker_mm": [float(v) for v in r.fit.marker],
            "errors_mm": np.round(np.linalg.norm(r.residuals, axis=1), 6).tolist()}


def models_to_score(run: CalibrationRun) -> tuple[Model | RobotDescription,
                                                   Model | RobotDescription]:
    """(nominal, calibrated) robots of ``run`` as external points see them.

    A robot description: the user's description and the calibrated fit written back in
    its base frame; an identification model: the nominal and the calibrated model. The
    calibrated one is the fit, also when the guard kept the nominal model (the report says
    which one is used)."""
    asm = run.assembled
    if asm is None or asm.conversion is None:
        assert isinstance(run.problem.model, Model)
        return run.problem.model, run.calibration.model
    conv = asm.conversion
    nominal = run.description if run.description is not None else conv.description
    return nominal, to_description(conv, run.calibration.model, "general")


def accuracy_dict(run: CalibrationRun, points: Touches, paths: list[str] | None = None
                  ) -> dict:
    """RESULT.json ``accuracy``: the nominal and calibrated robot against ``points``.

    ``points``: joint readings (m, n) rad with ``points.points`` (m, 3) mm in the
    instrument frame. Keys: ``points`` (the files), ``count``, ``method``, ``nominal`` and
    ``calibrated`` (``rms_mm``, ``max_mm``, ``per_axis_rms_mm``, ``interdistance_rms_mm``,
    ``interdistance_max_mm``, ``marker_mm``, ``errors_mm``: the 3-D error of every point),
    ``model_used`` ('calibrated' or 'nominal', what the run hands over) and
    ``touched_span`` (the calibration touches' joint range, deg, and the points outside
    it by more than ``SPAN_MARGIN_DEG``).
    """
    if points.points is None:
        raise ValueError("points need x, y, z columns")
    nominal, calibrated = models_to_score(run)
    reports = {"nominal": accuracy(nominal, points.theta, points.points),
               "calibrated": accuracy(calibrated, points.theta, points.points)}
    span = run.touched_span or touched_span(
        run.touches.theta, tuple(f"q{k + 1}" for k in range(run.touches.theta.shape[1])))
    out = outside_span_mask(points.theta, span, SPAN_MARGIN_DEG)
    rows = np.flatnonzero(out.any(axis=1))
    names = list(span["joints"])
    return {
        "points": list(paths) if paths else [points.source],
        "count": points.count,
        "method": METHOD,
        "used_by_calibration": False,
        "model_used": "nominal" if run.kept_nominal else "calibrated",
        **{name: _scores(r) for name, r in reports.items()},
        "touched_span": {
            "joints": names, "min_deg": list(span["min_deg"]),
            "max_deg": list(span["max_deg"]), "margin_deg": SPAN_MARGIN_DEG,
            "points_outside": int(rows.size),
            "joints_outside": [names[k] for k in np.flatnonzero(out.any(axis=0))],
            "outside_index": rows[:50].tolist()},
    }
