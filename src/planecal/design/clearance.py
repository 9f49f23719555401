"""Keep-out checks of planned touches: the robot's own body and the planes around it.

A touch plan is taught on a real robot, so a planned touch must not ask the probe to touch
the robot itself or to pass through another surface. ``KeepOut`` states what the touches
keep away from, in one frame (a description's base frame, or an identification model's
frame -1):

- **the robot's base and first axis**: no probe tip point within ``body_mm`` (default
  ``BODY_CLEARANCE_MM`` = 150 mm) of the first joint axis, a cylinder of that radius about
  it, of any length: it holds the base (an industrial base is 150-250 mm across) and the
  column the first axis turns; the approach point above each touch keeps out of it too;
- **the planes**: the probe tip, the approach point above it (``approach_mm`` along the
  plane normal, where the guarded move starts and the retract ends; the straight segment
  between them is linear, so its ends decide), the arm's joint origins (frames 2..n, on
  the axes of joints 3..n: what the first joint alone moves is the robot's mounting) and
  the flange stay on the robot's side of every plane by at least
  ``plane_mm`` (default ``PLANE_CLEARANCE_MM`` = 20 mm; for the tip: beyond the ball
  radius), except the tip and its guarded move on the touched plane itself.

Planes are infinite here (a plane's region is where touches are drawn, not its edge), so
the check is conservative near a plane's edge. The links between the joint origins, the
probe shaft and fixtures are not modelled: the programme header says so.

``violations`` returns one reason per touch ('' when it keeps clear); ``design.plan``
draws candidates until enough keep clear, and ``output.program`` checks its approach
targets the same way. Lengths mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain
from planecal.core.limits import float_option
from planecal.core.model import Model
from planecal.data.describesim import TouchSide
from planecal.design.defaults import BODY_CLEARANCE_MM, PLANE_CLEARANCE_MM
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription, description_frames

FloatArray = npt.NDArray[np.float64]

APPROACH_MM = 50.0
"""Default approach distance above a touch along the plane normal (mm), as
``output.program.ProgramSettings``."""
MAX_CLEARANCE_MM = 5000.0
"""Largest clearance accepted (mm)."""
_SEGMENT_SAMPLES = 11
"""Points along the approach segment checked against the first-axis cylinder."""


@dataclass(frozen=True)
class KeepOut:
    """What planned touches keep clear of, in the robot's frame (mm).

    Attributes
    ----------
    axis_point : (3,) a point of the first joint axis
    axis_dir : (3,) unit direction of the first joint axis
    labels : (k,) plane labels (an identification model: its one plane, label '')
    points : (k, 3) a point of each plane
    inward : (k, 3) unit normals pointing from the robot into each plane
    body_mm : radius kept clear about the first axis (0: no check)
    plane_mm : clearance on the robot's side of every plane
    approach_mm : the approach point's distance above the touch along the normal
    ball_radius : the probe ball's radius (the tip point is its centre)
    """

    axis_point: FloatArray
    axis_dir: FloatArray
    labels: tuple[str, ...]
    points: FloatArray
    inward: FloatArray
    body_mm: float = BODY_CLEARANCE_MM
    plane_mm: float = PLANE_CLEARANCE_MM
    approach_mm: float = APPROACH_MM
    ball_radius: float = 0.0

    def __post_init__(self) -> None:
        for nm in ("body_mm", "plane_mm", "approach_mm"):
            v = getattr(self, nm)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"keep-out {nm} = {v}: must be a number >= 0 (mm)")

    def describe(self) -> str:
        """One line: what is kept clear, and by how much."""
        return (f"keep-out: tips and approach points >= {self.body_mm:g} mm from the first "
                f"joint axis; tip, approach point, joint origins and flange >= "
                f"{self.plane_mm:g} mm on the robot's side of every plane")


def _check_clearances(body_mm: float, plane_mm: float) -> None:
    float_option(body_mm, "--clearance-mm", 0.0, MAX_CLEARANCE_MM)
    float_option(plane_mm, "--plane-clearance-mm", 0.0, MAX_CLEARANCE_MM)


def description_keep_out(desc: RobotDescription, sides: tuple[TouchSide, ...], *,
                         body_mm: float = BODY_CLEARANCE_MM,
                         plane_mm: float = PLANE_CLEARANCE_MM,
                         approach_mm: float = APPROACH_MM) -> KeepOut:
    """The keep-out of a description touching ``sides`` (base frame): the first axis at
    zero readings (it does not move with the joints) and each plane's robot side."""
    _check_clearances(body_mm, plane_mm)
    f0 = description_frames(desc, np.zeros((1, desc.n_joints)))[0, 0]
    return KeepOut(axis_point=f0[:3, 3].copy(), axis_dir=f0[:3, 2].copy(),
                   labels=tuple(s.plane.label for s in sides),
                   points=np.array([s.plane.point for s in sides]).reshape(-1, 3),
                   inward=np.array([s.inward for s in sides]).reshape(-1, 3),
                   body_mm=body_mm, plane_mm=plane_mm, approach_mm=approach_mm,
                   ball_radius=float(desc.ball_radius or 0.0))


def model_keep_out(model: Model, *, body_mm: float = BODY_CLEARANCE_MM,
                   plane_mm: float = PLANE_CLEARANCE_MM,
                   approach_mm: float = APPROACH_MM) -> KeepOut:
    """The keep-out of an identification model (frame -1): its plane p_z = 0, the robot on
    the +z side (inward normal -z), and the first axis (frame 0's z axis)."""
    _check_clearances(body_mm, plane_mm)
    fk = chain(model.params, np.zeros((1, model.n_joints)))
    return KeepOut(axis_point=fk.origins[1, 0].copy(), axis_dir=fk.rotations[1, 0, :, 2].copy(),
                   labels=("",), points=np.zeros((1, 3)), inward=np.array([[0.0, 0.0, -1.0]]),
                   body_mm=body_mm, plane_mm=plane_mm, approach_mm=approach_mm)


def axis_distance(k: KeepOut, points: FloatArray) -> FloatArray:
    """(...) distances (mm) of (..., 3) points from the first joint axis (a line)."""
    r = np.asarray(points, dtype=float) - k.axis_point
    along = r @ k.axis_dir
    return np.sqrt(np.maximum(np.sum(r * r, axis=-1) - along**2, 0.0))


def plane_clearance(k: KeepOut, points: FloatArray) -> FloatArray:
    """(..., k) distances (mm) of (..., 3) points before each plane on the robot's side
    (negative: behind the plane)."""
    return np.einsum("kj,...kj->...k", k.inward,
                     k.points - np.asarray(points, dtype=float)[..., None, :])


def _plane_index(k: KeepOut, labels: tuple[str, ...] | None, m: int) -> npt.NDArray[np.intp]:
    if labels is None:
        if len(k.labels) != 1:
            raise InputError("touches without plane labels, but several planes")
        return np.zeros(m, dtype=np.intp)
    where = {lab: i for i, lab in enumerate(k.labels)}
    missing = sorted(set(labels) - set(where))
    if missing:
        raise InputError(f"plane '{missing[0]}' of the touches is not among the planes given "
                         f"({', '.join(k.labels)})")
    return np.array([where[lab] for lab in labels], dtype=np.intp)


def violations(k: KeepOut, tips: FloatArray, labels: tuple[str, ...] | None,
               arm: FloatArray | None = None, approach: FloatArray | None = None
               ) -> tuple[str, ...]:
    """Why each touch does not keep clear ('' when it does).

    Parameters
    ----------
    tips : (m, 3) probe tip points (ball centres), mm
    labels : (m,) the plane each touch is on (None: the one plane)
    arm : (m, f, 3) or None, the arm's joint origins and flange at the touch, mm
    approach : (m, 3) or None, the approach points; default ``approach_mm`` above each tip
        along its plane's normal (towards the robot)
    """
    tips = np.atleast_2d(np.asarray(tips, dtype=float))
    m = tips.shape[0]
    own = _plane_index(k, labels, m)
    if approach is None:
        approach = tips - k.approach_mm * k.inward[own]
    reasons: list[list[str]] = [[] for _ in range(m)]
    if k.body_mm > 0:
        s = np.linspace(0.0, 1.0, _SEGMENT_SAMPLES)[:, None, None]
        seg = tips[None] + s * (approach - tips)[None]  # (S, m, 3) the guarded-move segment
        near = axis_distance(k, seg).min(axis=0)
        for i in np.flatnonzero(near < k.body_mm):
            reasons[i].append(f"{near[i]:.0f} mm from the first joint axis (keep "
                              f"{k.body_mm:g} mm clear of the base)")
    need = k.ball_radius + k.plane_mm
    rows = np.arange(m)
    for what, pts in (("tip", tips), ("approach point", approach)):
        c = plane_clearance(k, pts)  # (m, k)
        c[rows, own] = np.inf  # the touched plane: the tip is on it, the approach above
        bad = c < need
        for i, p in zip(*np.nonzero(bad), strict=True):
            reasons[i].append(f"{what} {c[i, p]:.0f} mm before plane '{k.labels[p]}' (keep "
                              f"{need:g} mm)")
    if arm is not None:
        c = plane_clearance(k, np.asarray(arm, dtype=float)).min(axis=1)  # (m, k)
        for i, p in zip(*np.nonzero(c < k.plane_mm), strict=True):
            reasons[i].append(f"arm {c[i, p]:.0f} mm before plane '{k.labels[p]}' (keep "
                              f"{k.plane_mm:g} mm)")
    return tuple("; ".join(r) for r in reasons)


def description_arm(desc: RobotDescription, readings: FloatArray) -> FloatArray:
    """(m, n - 1, 3) the origins of frames 2..n (joints 3..n and the flange), base frame.

    Frames 0 and 1 are left out: only the first joint moves them (they are the base and
    the shoulder, placed by the robot's mounting, the same for every touch), and a DH
    origin there can lie far from the metal (nearly parallel first axes put their common
    normal far away: the Motoman's frame 1 is 263 mm below its base)."""
    fr = description_frames(desc, np.atleast_2d(readings))
    return np.moveaxis(fr[2:, :, :3, 3], 0, 1)


def model_arm(model: Model, theta: FloatArray) -> FloatArray:
    """(m, n - 2, 3) the origins of frames 2..n-1 of an identification model, frame -1 (the
    joint origins of joints 3..n; its last frame is the probe tip, checked as the tip; frames
    0 and 1 as in ``description_arm``)."""
    fk = chain(model.params, np.atleast_2d(theta))
    return np.moveaxis(fk.origins[3:-1], 0, 1)
