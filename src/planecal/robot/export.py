"""From a (calibrated) identification model back to a robot description (base frame).

The inverse direction of ``planecal.robot.convert.to_identification``: ``to_description`` writes a
model as a standard or modified DH table, or as a general description (the model's own
frames, exact for every row; write it with ``planecal.robot.urdf.description_to_urdf``).

**Where the calibrated robot is placed in its base frame** (``placement``). Plane touches see
the robot relative to the planes, never relative to its base: the pose of the reference
plane in the base frame is only the fit of the *nominal* tip points (``Conversion``). In the
identification model the set-up part of the chain is row 0 (the plane to axis 1), ``gamma1``
(the turn about axis 1) and ``d1`` (the slide along it): ``shoulder_frame`` = A_0 Rz(gamma1)
Tz(d1) at zero readings, the frame on axis 1 where joint 1's link starts (x along the common
normal to axis 2). Their calibrated values are where the plane is, not where the robot is,
so by default (``placement='robot'``) the calibrated shoulder frame is put where the nominal
one is in the base frame (``placed_base_from_plane``): the base transform, joint 1's offset
and d (and, for modified DH, joint 1's alpha and a) are written at their nominal values, and
everything from the shoulder frame on is calibrated. ``placement='plane'`` keeps the nominal
plane fit (the earlier behaviour: the plane's misfit then lands in the first row).

It imports ``planecal.robot.convert`` (never the other way round).
"""

from __future__ import annotations

import math

import numpy as np

from planecal.core.kinematics import chain
from planecal.core.model import Model
from planecal.errors import InputError, PlanecalError
from planecal.robot.convert import Conversion, FloatArray, _chain_rows, invert
from planecal.robot.describe import (
    RobotDescription,
    description_frames,
    from_modified_dh,
    from_standard_dh,
    modified_link,
    rot_x,
    rot_y,
    rot_z,
    std_dh_row,
    trans,
)

PLACEMENTS = ("robot", "plane")
SNAP = 1e-9
"""A written value within this (mm, rad) of the nominal one is written as the nominal one
(the float noise of placing the shoulder frame)."""


class ExportError(PlanecalError):
    """A calibrated model cannot be written exactly in the requested convention."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def shoulder_frame(model: Model) -> FloatArray:
    """(4, 4) the end of the chain's set-up part in frame -1: A_0 Rz(gamma1) Tz(d1).

    Row 0 places axis 1 relative to the reference plane; ``gamma1`` and ``d1`` turn about and
    slide along axis 1 to where joint 1's own link starts (for a DH row 1, the foot of the
    common normal of axes 1 and 2, x along it), at zero reading of joint 1.
    """
    g0, d0, a0, al0, b0 = model.params[0]
    a_0 = rot_z(g0) @ trans(0, 0, d0) @ trans(a0, 0, 0) @ rot_x(al0) @ rot_y(b0)
    return a_0 @ rot_z(model.params[1, 0]) @ trans(0, 0, model.params[1, 1])


def placed_base_from_plane(conv: Conversion, model: Model) -> FloatArray:
    """(4, 4) the base-from-plane transform that puts ``model``'s shoulder frame where the
    nominal model's is in the robot base frame (``placement='robot'``, module docstring).

    For ``model = conv.model`` this is ``conv.base_from_plane``.
    """
    return conv.base_from_plane @ shoulder_frame(conv.model) @ invert(shoulder_frame(model))


def standard_view(desc: RobotDescription) -> RobotDescription | None:
    """A DH description as a standard DH table with the same frames (None without a table).

    Standard DH is returned as it is. Modified DH row j, Rx(alpha_{j-1}) Tx(a_{j-1})
    Ry(beta_{j-1}) Rz(q_j) Tz(d_j), regroups exactly as standard row j = (theta_offset_j,
    d_j, a_j, alpha_j, beta_j) taken from modified row j+1, the last row with a = alpha =
    beta = 0, and the base times modified row 1's Rx Tx Ry.
    """
    if desc.table is None or desc.convention not in ("standard_dh", "modified_dh"):
        return None
    if desc.convention == "standard_dh":
        return desc
    t = np.asarray(desc.table, dtype=float)
    std = np.zeros_like(t)
    std[:, :2] = t[:, :2]
    std[:-1, 2:] = t[1:, 2:]
    return from_standard_dh(desc.name, std, desc.tool, signs=desc.signs,
                            base=desc.base @ modified_link(t[0]),
                            joint_limits=desc.joint_limits, ball_radius=desc.ball_radius,
                            source=desc.source)


def to_description(
    conv: Conversion,
    model: Model,
    convention: str = "standard_dh",
    *,
    hayati: str = "raise",
    beta_tol: float = 1e-12,
    name: str | None = None,
    placement: str = "robot",
) -> RobotDescription:
    """A (calibrated) model written back as a DH description in the robot's base frame.

    ``description_fk(out, r) == B @ tip_position(model, r)`` exactly, with B =
    ``placed_base_from_plane(conv, model)`` (``placement='robot'``, the default) or
    ``conv.base_from_plane`` (``'plane'``). The joint signs and the last (flange) row of the
    input description are kept when it was DH (for modified DH its last row's
    theta_offset and d); the tool point absorbs the rest. With the robot placement the
    base transform and joint 1's set-up entries are the input's (module docstring).

    Parameters
    ----------
    convention : 'standard_dh' | 'modified_dh' | 'general'
        'general' keeps the model's frames as constant transforms (exact for every row;
        write it with ``urdf.description_to_urdf``).
    hayati : 'raise' | 'beta' | 'common_normal'
        What to do with a Hayati row whose |beta| > ``beta_tol`` rad, which plain DH cannot
        express with the same frames. 'raise' (default): ``ExportError`` naming the row.
        'beta': write Hayati's extra rotation as a ``beta`` column on that row only
        (standard DH: Rz Tz Tx Rx Ry; modified DH, on the next row: Rx Tx Ry Rz Tz).
        'common_normal': rebuild every row from the calibrated axes with plain DH common
        normals (exact, but nearly parallel axes give huge d values, reported in
        ``meta['max_abs_d']``).
    placement : 'robot' | 'plane'
        Where the calibrated robot sits in its base frame (module docstring).
    """
    if convention not in ("standard_dh", "modified_dh", "general"):
        raise InputError(f"convention {convention!r}: use standard_dh, modified_dh or general")
    if hayati not in ("raise", "beta", "common_normal"):
        raise InputError(f"hayati {hayati!r}: use raise, beta or common_normal")
    if placement not in PLACEMENTS:
        raise InputError(f"placement {placement!r}: use {' or '.join(PLACEMENTS)}")
    desc = conv.description
    n = model.n_joints
    if n != desc.n_joints:
        raise InputError(f"model has {n} joints, the description {desc.n_joints}")
    bfp = placed_base_from_plane(conv, model) if placement == "robot" else \
        conv.base_from_plane
    ch = chain(model.params, np.zeros((1, n)))
    frames = []
    for k in range(n + 1):  # model frames 0..n in the base frame
        f = np.eye(4)
        f[:3, :3] = ch.rotations[k + 1][0]
        f[:3, 3] = ch.origins[k + 1][0]
        frames.append(bfp @ f)
    tip = frames[n][:3, 3]
    if convention == "general":
        return _general(desc, model, frames[0], name)
    table = np.zeros((n, 5))
    bad = [j for j in range(1, n) if model.conventions[j] == "hayati"
           and abs(model.params[j, 4]) > beta_tol]
    meta: dict = {}
    if bad and hayati == "raise":
        j = bad[0]
        raise ExportError(
            f"row {j} is a Hayati row with beta{j} = {math.degrees(model.params[j, 4]):.6g} deg: "
            "plain DH cannot express it with the same frames (axes "
            f"{j} and {j + 1} are no longer exactly parallel; their common normal lies far "
            "away). Use hayati='beta' (DH + beta column) or hayati='common_normal', or "
            "write a URDF"
        )
    view = standard_view(desc)
    if hayati == "common_normal" and bad:
        points = np.array([frames[k][:3, 3] for k in range(n)])
        dirs = np.array([frames[k][:3, 2] for k in range(n)])
        rows, frames2 = _chain_rows(frames[0], points, dirs, tip, ["dh"] * (n + 1))
        table[:, :4] = rows[:, :4]
        frames = frames2
        meta["max_abs_d"] = float(np.max(np.abs(rows[:, 1])))
        view = None  # every row rebuilt: nothing of the input's is kept
    else:
        for j in range(1, n + 1):
            g, d, a, al, be = model.params[j]
            table[j - 1] = (g, d, a, al, be if j in bad else 0.0)
    base = frames[0].copy()
    # restore the input's joint signs: flipping z of frame j-1 is Rx(pi) on its right
    signs = desc.signs
    for j in range(n):
        if signs[j] < 0:
            if j == 0:
                base = base @ rot_x(math.pi)
            else:  # Rx(al) Ry(be) Rx(pi) = Rx(al + pi) Ry(-be)
                table[j - 1, 3] = _wrap(table[j - 1, 3] + math.pi)
                table[j - 1, 4] = -table[j - 1, 4]
            table[j, 0] = -table[j, 0]
            table[j, 1] = -table[j, 1]
            table[j, 3] = _wrap(table[j, 3] + math.pi)
    table[:, 0] = [_wrap(v) for v in table[:, 0]]
    if view is not None:
        base = _align_to_input(view, base, table)
        # keep the input's flange row, and put the tool point after it
        dgamma = model.params[n, 0] - conv.model.params[n, 0]
        assert view.table is not None
        table[n - 1] = view.table[n - 1]
        table[n - 1, 0] = _wrap(view.table[n - 1, 0] + signs[n - 1] * dgamma)
        base = _snap(base, table, view)
    tool = np.zeros(3)
    out = from_standard_dh(name or model.name, table, tool, signs=signs, base=base,
                           joint_limits=model.joint_limits, ball_radius=desc.ball_radius,
                           source=desc.source)
    last = _last_frame_zero(out)
    tool = (invert(last) @ np.append(tip, 1.0))[:3]
    if convention == "standard_dh":
        out = from_standard_dh(out.name, table, tool, signs=signs, base=base,
                               joint_limits=model.joint_limits, ball_radius=desc.ball_radius,
                               source=desc.source)
    else:
        out = _as_modified(out.name, table, tool, base, desc, model)
    if desc.meta.get("joint_names"):
        meta["joint_names"] = tuple(desc.meta["joint_names"])
    object.__setattr__(out, "meta", meta)
    return out


def _snap(base: FloatArray, table: FloatArray, view: RobotDescription) -> FloatArray:
    """The base and joint 1's theta_offset and d written as the input's where they agree
    to ``SNAP`` (in place for the table; returns the base)."""
    assert view.table is not None
    if np.allclose(base, view.base, rtol=0.0, atol=SNAP):
        base = np.array(view.base, dtype=float)
    for k in (0, 1):
        if abs(table[0, k] - view.table[0, k]) < SNAP:
            table[0, k] = view.table[0, k]
    return base


def _as_modified(name: str, table: FloatArray, tool: FloatArray, base: FloatArray,
                 desc: RobotDescription, model: Model) -> RobotDescription:
    """The standard DH table (n, 5) with its base and tool as a modified DH description.

    Row 1's alpha, a and beta are the input's when it was modified DH (else 0), the base
    takes the rest; standard row j's a, alpha, beta move to modified row j+1, the last
    row's to the tool point.
    """
    n = table.shape[0]
    mod = np.zeros((n, 5))
    mod[:, :2] = table[:, :2]
    mod[1:, 2:] = table[:-1, 2:]
    if desc.convention == "modified_dh" and desc.table is not None:
        mod[0, 2:] = desc.table[0, 2:]
    base = base @ invert(modified_link(mod[0]))
    if desc.convention == "modified_dh" and np.allclose(base, desc.base, rtol=0.0, atol=SNAP):
        base = np.array(desc.base, dtype=float)
    tail = trans(table[n - 1, 2], 0, 0) @ rot_x(table[n - 1, 3]) @ rot_y(table[n - 1, 4])
    tool = (tail @ np.append(tool, 1.0))[:3]
    return from_modified_dh(name, mod, tool, signs=desc.signs, base=base,
                            joint_limits=model.joint_limits, ball_radius=desc.ball_radius,
                            source=desc.source)


def _general(desc: RobotDescription, model: Model, frame0: FloatArray,
             name: str | None) -> RobotDescription:
    """The model's own frames as a general description (exact, any row convention)."""
    n = model.n_joints
    fixed = [frame0] + [std_dh_row(*model.params[j, 1:]) for j in range(1, n + 1)]
    offsets = model.params[1:, 0].copy()
    for j in range(n):  # keep the input's reading signs: Rz(r + g) = Rx(pi) Rz(-r - g) Rx(pi)
        if desc.signs[j] < 0:
            fixed[j] = fixed[j] @ rot_x(math.pi)
            fixed[j + 1] = rot_x(math.pi) @ fixed[j + 1]
            offsets[j] = -offsets[j]
    return RobotDescription(
        name=name or model.name, fixed=np.array(fixed), signs=desc.signs, offsets=offsets,
        tool=np.zeros(3), joint_limits=model.joint_limits, ball_radius=desc.ball_radius,
        convention="general", source=desc.source, meta=dict(desc.meta),
    )


def _align_to_input(desc: RobotDescription, base: FloatArray, table: FloatArray) -> FloatArray:
    """Choose the free parts of the exported DH frames like the input table (in place).

    Frame 0 may turn about and slide along axis 1 (row 1 absorbs it: theta_offset1 -= phi,
    d1 -= h), and the x axis of every frame j may flip (row j: gamma + pi, -a, -alpha,
    -beta; row j+1: theta_offset - pi). Both leave the FK unchanged; for the nominal model
    they give back the input table. Returns the new base.
    """
    ref = description_frames(desc, np.zeros((1, desc.n_joints)))[:, 0]
    assert desc.table is not None  # a standard_view
    z = base[:3, 2]
    xr = ref[0][:3, 0] - (ref[0][:3, 0] @ z) * z
    if np.linalg.norm(xr) > 1e-9:
        phi = math.atan2(xr @ base[:3, 1], xr @ base[:3, 0])
        h = float((ref[0][:3, 3] - base[:3, 3]) @ z)
        base = base @ rot_z(phi) @ trans(0, 0, h)
        table[0, 0] -= phi
        table[0, 1] -= h
    n = table.shape[0]
    f = base
    for j in range(n - 1):  # frames 1..n-1; the last row is replaced by the flange row
        f = f @ rot_z(table[j, 0]) @ std_dh_row(*table[j, 1:])
        if f[:3, 0] @ ref[j + 1][:3, 0] < 0:
            table[j] = (table[j, 0] + math.pi, table[j, 1], -table[j, 2], -table[j, 3],
                        -table[j, 4])
            table[j + 1, 0] -= math.pi
            f = f @ rot_z(math.pi)
    # exactly parallel axes (Hayati row with alpha = beta = 0): the offset along them may sit
    # in either row; put it where the input had it
    inp = desc.table
    for j in range(n - 1):
        if abs(table[j, 3]) < 1e-12 and abs(table[j, 4]) < 1e-12 and abs(table[j, 1]) < 1e-12:
            table[j, 1] = inp[j, 1]
            table[j + 1, 1] -= inp[j, 1]
    for k in (0, 3):  # the representative of each angle nearest the input's
        table[:, k] = inp[:, k] + np.array([_wrap(v) for v in table[:, k] - inp[:, k]])
    return base


def _last_frame_zero(desc: RobotDescription) -> FloatArray:
    return description_frames(desc, np.zeros((1, desc.n_joints)))[-1, 0]
