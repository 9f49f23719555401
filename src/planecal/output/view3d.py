"""The data of the report's 3-D view: the robot at a few poses, the planes, the touches.

``view_data(run)`` is the RESULT.json ``view3d`` entry: with the calibrated model, the
kinematic chain (the origins of every frame, joined by line segments) at a few touch poses,
the probe tip of every touch with its plane distance after calibration and its plane, and
each plane as a rectangle around its touches. Frame -1 (the reference plane frame), mm.
``base_from_frame`` (4, 4) maps frame -1 into the robot's base frame (z up for a robot
standing on the floor), in which the report draws the scene: for a robot description the
description's base frame (frame 0 placed in it as the conversion places it), for an
identification model its frame 0 (the first joint's frame). ``output.htmlreport`` draws it
in an embedded canvas.
"""

from __future__ import annotations

import numpy as np

from planecal.core.kinematics import chain, tip_position
from planecal.core.planes import tangents
from planecal.core.problem import PlaneProblem, every_kth
from planecal.identification.pipeline import CalibrationRun
from planecal.robot.convert import invert

CHAIN_POSES = 4
"""Robot poses drawn (spread over the touches)."""
VIEW_TOUCHES_MAX = 5000
"""Touches drawn at most: above it, this many evenly spread over the file (``touch_index``
lists which; a canvas of 1e5 dots shows no more than 5000 do)."""


def _r(a: np.ndarray, nd: int = 2) -> list:
    return np.round(np.asarray(a, float), nd).tolist()


def _frame0_in_plane(params: np.ndarray, n: int) -> np.ndarray:
    """(4, 4) pose of frame 0 in frame -1 (row 0 has no joint angle)."""
    fk = chain(params, np.zeros((1, n)))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = fk.rotations[1][0], fk.origins[1][0]
    return T


def base_from_frame(run: CalibrationRun) -> np.ndarray:
    """(4, 4) frame -1 of the calibrated model -> the robot's base frame (mm)."""
    model = run.calibration.model
    n = model.n_joints
    frame0_from_plane = invert(_frame0_in_plane(model.params, n))
    asm = run.assembled
    if asm is None or asm.conversion is None:
        return frame0_from_plane
    conv = asm.conversion
    base_from_frame0 = conv.base_from_plane @ _frame0_in_plane(conv.model.params, n)
    return base_from_frame0 @ frame0_from_plane


def view_data(run: CalibrationRun, poses: int = CHAIN_POSES) -> dict | None:
    """The ``view3d`` entry of RESULT.json, or None for point data or no touches."""
    problem = run.problem
    if not isinstance(problem, PlaneProblem) or problem.theta.shape[0] == 0:
        return None
    cal = run.calibration
    model = cal.model
    theta = problem.theta
    m = theta.shape[0]
    shown = (np.arange(m) if m <= VIEW_TOUCHES_MAX
             else np.unique(np.linspace(0, m - 1, VIEW_TOUCHES_MAX).round().astype(int)))
    pick = np.unique(np.linspace(0, m - 1, min(poses, m)).round().astype(int))
    fk = chain(model.params, theta[pick])
    tips = tip_position(model.params, theta[shown])  # the drawn touches (each plane's extent)
    plane_of = (np.zeros(m, dtype=int) if problem.plane_of is None
                else np.asarray(problem.plane_of, dtype=int))
    labels = (list(run.assembled.labels) if run.assembled is not None and run.assembled.labels
              else ["plane"])
    labels += [sp.label for sp in problem.planes if sp.label not in labels]
    chains = [_r(fk.origins[:, i, :]) for i in range(len(pick))]
    planes = []
    for k, lab in enumerate(labels[:len(problem.planes) + 1]):
        if k == 0:
            n, e = np.array([0.0, 0.0, 1.0]), 0.0
        else:
            info = cal.planes.get(lab) or {}
            n = np.asarray(info.get("normal", problem.planes[k - 1].normal), float)
            e = float(info.get("offset_mm", problem.planes[k - 1].offset))
        pts = tips[plane_of[shown] == k]
        if pts.size == 0:  # a plane none of whose touches is drawn: its own touches
            own = np.flatnonzero(plane_of == k)
            if own.size == 0:
                continue
            pts = tip_position(model.params, theta[every_kth(own, VIEW_TOUCHES_MAX)])
        t1, t2 = tangents(n / np.linalg.norm(n))
        a, b = pts @ t1, pts @ t2
        pad = 0.1 * max(np.ptp(a), np.ptp(b), 50.0)
        a0, a1, b0, b1 = a.min() - pad, a.max() + pad, b.min() - pad, b.max() + pad
        corners = [e * n + u * t1 + v * t2 for u, v in ((a0, b0), (a1, b0), (a1, b1), (a0, b1))]
        planes.append({"label": str(lab), "index": k, "normal": _r(n, 6), "offset_mm": e,
                       "corners": _r(np.array(corners))})
    return {
        "frame": "frame -1 (the reference plane frame), mm; calibrated model",
        "base_from_frame": _r(base_from_frame(run), 6),
        "base_frame": ("the robot description's base frame" if run.assembled is not None
                       and run.assembled.conversion is not None
                       else "frame 0 of the identification model (the first joint's frame)"),
        "chains": chains,
        "chain_touches": [int(i) for i in pick],
        "tips": _r(tips),
        "residuals_mm": _r(cal.residuals_after if m <= VIEW_TOUCHES_MAX else
                           _every_touch(run, cal.residuals_after, m)[shown], 5),
        "plane_of": plane_of[shown].tolist(),
        "touch_count": int(m),
        "touch_index": None if m <= VIEW_TOUCHES_MAX else shown.tolist(),
        "plane_labels": [str(x) for x in labels[:len(problem.planes) + 1]],
        "planes": planes,
    }


def _every_touch(run: CalibrationRun, kept_values: np.ndarray, m: int) -> np.ndarray:
    """(m,) plane distances after calibration of every touch of the problem."""
    every = run.residuals_all_after
    if every is not None and len(every) == m:
        return np.asarray(every)
    out = np.full(m, np.nan)
    out[: len(kept_values)] = kept_values
    return out
