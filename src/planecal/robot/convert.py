"""Conversion between a robot description (base frame) and the identification model.

``to_identification`` builds the paper's model (section 3.1) from the joint axes as lines (the
way back, ``to_description``, is in ``planecal.robot.export`` and re-exported here):

- **Row choice.** For each neighbouring pair of axes j, j+1 the angle between the lines
  decides: above ``parallel_axes_deg`` (default 10 deg) a DH row (origin where the common
  normal meets axis j+1, x along the common normal, beta = 0); below it a Hayati row
  (origin where axis j+1 crosses the plane through O_{j-1} perpendicular to axis j, so
  d_j = 0 and any offset along the parallel axes moves to the next row, as the paper's d3
  holds the PUMA shoulder offset). Threshold: DH's common-normal foot moves by about
  L delta / sin(phi) for an axis-direction error delta at distance L, an amplification of at
  most 1/sin(10 deg) = 5.8 above the threshold; Hayati's is 1/cos(phi) ~ 1 below it. Real arms
  have nominal angles of 0 deg (parallel) or >= 15 deg (the Motoman's tilted S axis), so
  every threshold from ~1 to ~14 deg gives the same rows, far from the few mrad a
  calibration changes; between them the rule keeps DH wherever it is well conditioned, so
  the parameters stay comparable to the datasheet's.
- **Base frame** (frame -1 on the plane, z_-1 the plane normal pointing towards the robot).
  Axis 1 within ``parallel_deg`` of the plane: the paper's parallel case, DH base row
  (O_0 where the common normal x_1 meets axis 1, so d_1 = 0; O_-1 its projection onto the
  plane; x_-1 = x_0 = z_-1 x z_0 normalised, so gamma_0 = a_0 = 0, alpha_0 in (0, 180) deg).
  Axis 1 within ``perpendicular_deg`` of the normal: Hayati base row (O_0 = O_-1 where
  axis 1 meets the plane; x_0 = x'_1 so gamma_1 = 0; x_-1 perpendicular to y_0 and the normal,
  so gamma_0 = a_0 = d_0 = 0 with alpha_0, beta_0 free). The defaults (45, 45) leave no gap:
  the case whose angle is smaller wins. Narrower thresholds make the angles in between an
  ``InputError``.
- **End frame**: origin at the tool point, z_n parallel to z_{n-1} (alpha_n = beta_n = 0);
  gamma_n, d_n, a_n hold the tool point.
- **Readings.** Each axis direction is the description's joint sign times its z, and its
  reading offset is folded into gamma_j, so the model's joint angle *is* the reading:
  ``tip_position(model.params, readings) == plane_from_base @ description_fk(desc, readings)``.

Sign conventions (documented choices, FK is exact either way): the x axis of every DH and
Hayati row and of the end row is the one with gamma_j in (-90, 90] deg (a_j may be negative,
as in the paper's a3 = -20.32 and a6 = -12); in the Hayati base case x'_1 points from axis 1
to axis 2 (a_1 >= 0), or along z_0 x z_1 when they intersect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.errors import InputError
from planecal.robot.describe import (
    DescriptionError,
    RobotDescription,
    axis_lines,
    rot_x,
    tool_at_zero,
)

FloatArray = npt.NDArray[np.float64]

PARALLEL_DEG = 45.0
PERPENDICULAR_DEG = 45.0
PARALLEL_AXES_DEG = 10.0
_DEFINED_TOL = 1e-9  # a 'defined' parameter computed above this (mm or rad) is a bug


@dataclass(frozen=True)
class Conversion:
    """A description converted to the identification model for one reference plane.

    Attributes
    ----------
    model : Model
        Identification form, frame -1 on the plane. Its joint angles are the readings.
    plane_from_base : (4, 4)
        Transform from the robot base frame to frame -1 (mm).
    case : 'parallel' | 'perpendicular'
        Which base-frame definition was used.
    notes : tuple of str
        Which rule chose what, one sentence each.
    description : RobotDescription
        The input.
    axis_angles_deg : (n-1,)
        Angle between neighbouring axes (lines, 0..90 deg).
    axis1_to_plane_deg : float
        Angle between axis 1 and the plane (0 = parallel).
    """

    model: Model
    plane_from_base: FloatArray
    case: str
    notes: tuple[str, ...]
    description: RobotDescription
    axis_angles_deg: FloatArray
    axis1_to_plane_deg: float

    @property
    def base_from_plane(self) -> FloatArray:
        return invert(self.plane_from_base)


def invert(t: FloatArray) -> FloatArray:
    """Inverse of a rigid 4x4 transform."""
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v)


def _frame(x: FloatArray, z: FloatArray, o: FloatArray) -> FloatArray:
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, np.cross(z, x), z, o
    return t


def _closest_points(o1, u1, o2, u2) -> tuple[float, float]:
    """Parameters s, t of the closest points o1 + s u1, o2 + t u2 of two skew lines."""
    w = o1 - o2
    b = u1 @ u2
    den = 1.0 - b * b
    s = (b * (u2 @ w) - (u1 @ w)) / den
    t = ((u2 @ w) - b * (u1 @ w)) / den
    return float(s), float(t)


def _gamma_rule(x: FloatArray, prev: FloatArray) -> tuple[FloatArray, float]:
    """Flip ``x`` if needed so that the angle from prev's x about prev's z is in (-90, 90]."""
    gamma = math.atan2(x @ prev[:3, 1], x @ prev[:3, 0])
    if gamma > math.pi / 2 + 1e-12 or gamma <= -math.pi / 2 + 1e-12:
        x = -x
        gamma = math.atan2(x @ prev[:3, 1], x @ prev[:3, 0])
    return x, gamma


def _dh_row(prev: FloatArray, p: FloatArray, u: FloatArray):
    """DH row from frame ``prev`` (z on axis j) to axis j+1 (point p, direction u)."""
    z, o = prev[:3, 2], prev[:3, 3]
    c = np.cross(z, u)
    if np.linalg.norm(c) < 1e-12:  # exactly parallel: foot at O_{j-1}, d = 0
        s = 0.0
        foot = p + ((o - p) @ u) * u
        r = foot - o
        x0 = _unit(r) if np.linalg.norm(r) > 1e-12 else prev[:3, 0]
    else:
        s, t = _closest_points(o, z, p, u)
        foot = p + t * u
        x0 = _unit(c)
    x, gamma = _gamma_rule(x0, prev)
    a = float((foot - (o + s * z)) @ x)
    alpha = math.atan2(np.cross(z, u) @ x, z @ u)
    return np.array([gamma, s, a, alpha, 0.0]), _frame(x, u, foot)


def _hayati_row(prev: FloatArray, p: FloatArray, u: FloatArray):
    """Hayati row: O_j where axis j+1 crosses the plane through O_{j-1} normal to z_{j-1}."""
    z, o = prev[:3, 2], prev[:3, 3]
    t = ((o - p) @ z) / (u @ z)
    oj = p + t * u
    r = oj - o
    x0 = _unit(r) if np.linalg.norm(r) > 1e-12 else prev[:3, 0]
    x, gamma = _gamma_rule(x0, prev)
    y = np.cross(z, x)
    a = float(r @ x)
    beta = math.atan2(u @ x, math.hypot(u @ y, u @ z))
    alpha = math.atan2(-(u @ y), u @ z)
    rot = np.column_stack([x, y, z]) @ rot_x(alpha)[:3, :3] @ _ry3(beta)
    f = np.eye(4)
    f[:3, :3], f[:3, 3] = rot, oj
    return np.array([gamma, 0.0, a, alpha, beta]), f


def _ry3(b: float) -> FloatArray:
    c, s = math.cos(b), math.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _end_row(prev: FloatArray, tip: FloatArray):
    z, o = prev[:3, 2], prev[:3, 3]
    r = tip - o
    d = float(r @ z)
    rr = r - d * z
    x0 = _unit(rr) if np.linalg.norm(rr) > 1e-9 else prev[:3, 0]
    x, gamma = _gamma_rule(x0, prev)
    return np.array([gamma, d, float(rr @ x), 0.0, 0.0]), _frame(x, z, tip)


def _chain_rows(frame0, points, dirs, tip, conventions):
    """Rows 1..n and frames 0..n from frame 0 and the axis lines (all in one frame)."""
    n = points.shape[0]
    rows, frames = [], [frame0]
    for j in range(1, n):
        build = _dh_row if conventions[j] == "dh" else _hayati_row
        row, f = build(frames[-1], points[j], dirs[j])
        rows.append(row)
        frames.append(f)
    row, f = _end_row(frames[-1], tip)
    rows.append(row)
    frames.append(f)
    return np.array(rows), frames


def _side(towards, p0: FloatArray, nrm: FloatArray, default: float) -> float:
    """Signed distance of the robot's side from the plane (positive: nrm points to it)."""
    if towards is None:
        return default
    t = np.asarray(towards, dtype=float)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InputError(f"towards must be a finite point (3,), got {towards!r}")
    side = float((t - p0) @ nrm)
    if abs(side) < 1e-9:
        raise InputError("towards lies on the plane: it must be a point on the robot's side")
    return side


def axis_angles(dirs: FloatArray) -> FloatArray:
    """(n-1,) angles between neighbouring axis lines, rad in [0, pi/2]."""
    dots = np.abs(np.sum(dirs[:-1] * dirs[1:], axis=1))
    return np.arccos(np.clip(dots, 0.0, 1.0))


def to_identification(
    desc: RobotDescription,
    plane_normal: FloatArray,
    plane_point: FloatArray,
    *,
    parallel_deg: float = PARALLEL_DEG,
    perpendicular_deg: float = PERPENDICULAR_DEG,
    parallel_axes_deg: float = PARALLEL_AXES_DEG,
    towards: FloatArray | None = None,
    name: str | None = None,
) -> Conversion:
    """Convert a description to the identification model for a plane given in the base frame.

    Parameters
    ----------
    desc : RobotDescription
    plane_normal : (3,)
        Normal of the reference plane in the base frame (either sign; it is turned to
        point towards the robot).
    plane_point : (3,) mm
        A point of the plane in the base frame.
    parallel_deg, perpendicular_deg : float, deg
        Axis 1 within ``parallel_deg`` of the plane -> parallel case; within
        ``perpendicular_deg`` of the normal -> perpendicular case. Their sum must not
        exceed 90. In between: ``InputError``.
    parallel_axes_deg : float, deg
        Neighbouring axes closer than this to parallel get a Hayati row.
    towards : (3,) mm or None
        A point on the robot's side of the plane (base frame); z_-1 points to it. A good
        choice is the mean flange (wrist) position over the touches of this plane. Default:
        O_0 in the parallel case; in the perpendicular case the mean of the axis points of
        joints 2..n and the tool point at zero readings.

    Returns
    -------
    Conversion
    """
    for nm, v in (("parallel_deg", parallel_deg), ("perpendicular_deg", perpendicular_deg),
                  ("parallel_axes_deg", parallel_axes_deg)):
        if not (0 < v < 90):
            raise InputError(f"{nm} = {v}: must be between 0 and 90 deg")
    if parallel_deg + perpendicular_deg > 90 + 1e-12:
        raise InputError(f"parallel_deg + perpendicular_deg = {parallel_deg + perpendicular_deg}"
                         " > 90: the two cases would overlap")
    nrm = np.asarray(plane_normal, dtype=float)
    p0 = np.asarray(plane_point, dtype=float)
    if nrm.shape != (3,) or p0.shape != (3,) or not np.all(np.isfinite(nrm)) \
            or not np.all(np.isfinite(p0)) or np.linalg.norm(nrm) < 1e-12:
        raise InputError("the plane needs a finite nonzero normal (3,) and a point (3,)")
    nrm = _unit(nrm)
    points, dirs = axis_lines(desc)
    tip = tool_at_zero(desc)
    n = desc.n_joints
    notes: list[str] = []

    ang = axis_angles(dirs)
    conv = ["dh"] * (n + 1)
    for j in range(1, n):
        if ang[j - 1] < math.radians(parallel_axes_deg):
            conv[j] = "hayati"
            notes.append(f"row {j}: axes {j} and {j + 1} are {math.degrees(ang[j - 1]):.3g} deg "
                         f"from parallel (< {parallel_axes_deg:g}): Hayati row, d{j} = 0")
        elif ang[j - 1] < math.radians(2 * parallel_axes_deg):
            notes.append(f"row {j}: axes {j} and {j + 1} are {math.degrees(ang[j - 1]):.3g} deg "
                         f"apart (>= {parallel_axes_deg:g}): DH row")

    u1, o_axis1 = dirs[0], points[0]
    to_plane = math.asin(min(1.0, abs(float(u1 @ nrm))))
    to_plane_deg = math.degrees(to_plane)
    if to_plane_deg < parallel_deg:
        case = "parallel"
    elif 90.0 - to_plane_deg < perpendicular_deg:
        case = "perpendicular"
    else:
        raise InputError(
            f"axis 1 is {to_plane_deg:.1f} deg from the plane: neither nearly parallel "
            f"(< {parallel_deg:g}) nor nearly perpendicular (> {90 - perpendicular_deg:g}); "
            "widen parallel_deg or perpendicular_deg (their sum may be up to 90)"
        )

    if case == "parallel":
        if conv[1] == "dh":
            s, _ = _closest_points(o_axis1, u1, points[1], dirs[1])
            o0 = o_axis1 + s * u1
            notes.append("parallel case: O_0 where the common normal x_1 meets axis 1 (d1 = 0)")
        else:
            o0 = o_axis1 - (o_axis1 @ u1) * u1
            notes.append("parallel case: axes 1 and 2 parallel, O_0 = point of axis 1 nearest "
                         "the base origin (an in-plane translation, unobservable)")
        side = float((o0 - p0) @ nrm)
        if abs(side) < 1e-9:
            raise InputError("axis 1 lies in the plane: frame -1 would be undefined")
        if _side(towards, p0, nrm, side) < 0:
            nrm = -nrm
        x0 = _unit(np.cross(nrm, u1))
        frame0 = _frame(x0, u1, o0)
        # O_-1 is the projection of O_0 onto the plane, whichever way z_-1 points; d0 is
        # negative when ``towards`` puts z_-1 away from O_0's side
        d0 = float((o0 - p0) @ nrm)
        frame_m1 = _frame(x0, nrm, o0 - d0 * nrm)
        alpha0 = math.atan2(np.cross(nrm, u1) @ x0, nrm @ u1)
        row0 = np.array([0.0, d0, 0.0, alpha0, 0.0])
        conv[0] = "dh"
        notes.append(f"axis 1 is {to_plane_deg:.3g} deg from the plane (< {parallel_deg:g}): "
                     "parallel case, DH base row, x_-1 = x_0, d0 and alpha0 free")
    else:
        t = float(((p0 - o_axis1) @ nrm) / (u1 @ nrm))
        o0 = o_axis1 + t * u1
        # direction of x'_1 (gamma1 = 0 makes x_0 = x'_1)
        if conv[1] == "dh":
            c = np.cross(u1, dirs[1])
            s, tt = _closest_points(o0, u1, points[1], dirs[1])
            r = (points[1] + tt * dirs[1]) - (o0 + s * u1)
            x0 = _unit(r) if np.linalg.norm(r) > 1e-9 else _unit(c)
        else:
            tt = ((o0 - points[1]) @ u1) / (dirs[1] @ u1)
            r = points[1] + tt * dirs[1] - o0
            if np.linalg.norm(r) > 1e-9:
                x0 = _unit(r)
            else:
                seed = np.eye(3)[int(np.argmin(np.abs(u1)))]
                x0 = _unit(seed - (seed @ u1) * u1)
        ref = np.vstack([points[1:], tip[None]]).mean(axis=0)
        if _side(towards, p0, nrm, float((ref - p0) @ nrm)) < 0:
            nrm = -nrm
        frame0 = _frame(x0, u1, o0)
        y0 = frame0[:3, 1]
        xm1 = np.cross(y0, nrm)
        if np.linalg.norm(xm1) < 1e-9:
            raise InputError("axis 1 lies in the plane: the perpendicular case is undefined")
        xm1 = _unit(xm1)
        if xm1 @ x0 < 0:
            xm1 = -xm1
        frame_m1 = _frame(xm1, nrm, o0)
        rel = frame_m1[:3, :3].T @ frame0[:3, :3]
        alpha0 = math.atan2(rel[2, 1], rel[1, 1])
        rb = rot_x(-alpha0)[:3, :3] @ rel
        beta0 = math.atan2(rb[0, 2], rb[0, 0])
        row0 = np.array([0.0, 0.0, 0.0, alpha0, beta0])
        conv[0] = "hayati"
        notes.append(f"axis 1 is {90 - to_plane_deg:.3g} deg from the plane normal "
                     f"(< {perpendicular_deg:g}): perpendicular case, Hayati base row, O_0 on "
                     "the plane, gamma0 = a0 = d0 = gamma1 = 0, alpha0 and beta0 free")

    rows, _ = _chain_rows(frame0, points, dirs, tip, conv)
    params = np.vstack([row0, rows])
    plane_from_base = invert(frame_m1)
    model = Model(
        name=name or desc.name, params=params, conventions=tuple(conv),
        joint_limits=desc.joint_limits,
        meta={"source": desc.source, "ball_radius": desc.ball_radius, "case": case},
    )
    vec = model.vector.copy()
    for nm in model.defined_names():
        k = model.index(nm)
        if abs(vec[k]) > _DEFINED_TOL:
            raise DescriptionError(f"internal: defined parameter {nm} = {vec[k]!r} is not 0")
        vec[k] = 0.0
    model = model.with_vector(vec)
    notes.append(f"end frame: origin at the tool point, alpha{n} = 0; gamma{n}, d{n}, a{n} "
                 "hold the tool point")
    notes.append("joint readings are the model's joint angles: signs folded into the axis "
                 "directions, reading offsets into gamma_j")
    return Conversion(model=model, plane_from_base=plane_from_base, case=case,
                      notes=tuple(notes), description=desc,
                      axis_angles_deg=np.degrees(ang), axis1_to_plane_deg=to_plane_deg)


# ---------------------------------------------------------------------------------------
# plane fit
# ---------------------------------------------------------------------------------------
def fit_plane(points: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Least-squares plane through (m, 3) points (SVD).

    Returns
    -------
    normal : (3,) unit; its sign makes the largest-magnitude component positive
    point : (3,) the centroid, mm
    rms : float, mm, RMS distance of the points from the plane
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 3:
        raise InputError(f"fit_plane needs at least 3 points of shape (m, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError("fit_plane: the points contain NaN or inf")
    c = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - c, full_matrices=False)
    if sv[1] < 1e-9 * max(sv[0], 1.0):
        raise InputError("fit_plane: the points are collinear; a plane needs a 2-D spread")
    normal = vt[2]
    if normal[np.argmax(np.abs(normal))] < 0:
        normal = -normal
    rms = float(np.sqrt(np.mean(((pts - c) @ normal) ** 2)))
    return normal, c, rms
