"""From a (calibrated) identification model back to a robot description (base frame).

The inverse direction of ``planecal.robot.convert.to_identification``: ``to_description`` writes a
model as a standard or modified DH table, or as a general description (the model's own
frames, exact for every row; write it with ``planecal.robot.urdf.description_to_urdf``).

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
    rot_x,
    rot_z,
    std_dh_row,
    trans,
)


class ExportError(PlanecalError):
    """A calibrated model cannot be written exactly in the requested convention."""


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def to_description(
    conv: Conversion,
    model: Model,
    convention: str = "standard_dh",
    *,
    hayati: str = "raise",
    beta_tol: float = 1e-12,
    name: str | None = None,
) -> RobotDescription:
    """A (calibrated) model written back as a DH description in the robot's base frame.

    The base frame is the one of ``conv`` (``conv.base_from_plane`` applied to the model's
    frame -1), so ``description_fk(out, r) == base_from_plane @ tip_position(model, r)``
    exactly. The joint signs and the last (flange) row of the input description are kept
    when it was DH; the tool point absorbs the rest. A base transform (``base`` key) holds
    frame 0 (on axis 1).

    Parameters
    ----------
    convention : 'standard_dh' | 'modified_dh' | 'general'
        'general' keeps the model's frames as constant transforms (exact for every row;
        write it with ``urdf.description_to_urdf``).
    hayati : 'raise' | 'beta' | 'common_normal'
        What to do with a Hayati row whose |beta| > ``beta_tol`` rad, which plain DH cannot
        express with the same frames. 'raise' (default): ``ExportError`` naming the row.
        'beta': write a standard DH row with an extra ``beta`` (Rz Tz Tx Rx Ry; standard_dh
        only). 'common_normal': rebuild every row from the calibrated axes with plain DH
        common normals (exact, but nearly parallel axes give huge d values, reported in
        ``meta['max_abs_d']``).
    """
    if convention not in ("standard_dh", "modified_dh", "general"):
        raise InputError(f"convention {convention!r}: use standard_dh, modified_dh or general")
    if hayati not in ("raise", "beta", "common_normal"):
        raise InputError(f"hayati {hayati!r}: use raise, beta or common_normal")
    if hayati == "beta" and convention == "modified_dh":
        raise InputError("hayati='beta' is only defined for standard_dh")
    desc = conv.description
    n = model.n_joints
    if n != desc.n_joints:
        raise InputError(f"model has {n} joints, the description {desc.n_joints}")
    bfp = conv.base_from_plane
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
    if hayati == "common_normal" and bad:
        points = np.array([frames[k][:3, 3] for k in range(n)])
        dirs = np.array([frames[k][:3, 2] for k in range(n)])
        rows, frames2 = _chain_rows(frames[0], points, dirs, tip, ["dh"] * (n + 1))
        table[:, :4] = rows[:, :4]
        frames = frames2
        meta["max_abs_d"] = float(np.max(np.abs(rows[:, 1])))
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
    if desc.convention == "standard_dh" and desc.table is not None:
        base = _align_to_input(desc, base, table)
    # keep the input's flange row when it was standard DH, and put the tool point after it
    if desc.convention == "standard_dh" and desc.table is not None:
        dgamma = model.params[n, 0] - conv.model.params[n, 0]
        table[n - 1] = desc.table[n - 1]
        table[n - 1, 0] = _wrap(desc.table[n - 1, 0] + signs[n - 1] * dgamma)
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
        mod = np.zeros((n, 5))
        mod[:, 0], mod[:, 1] = table[:, 0], table[:, 1]
        mod[1:, 2], mod[1:, 3] = table[:-1, 2], table[:-1, 3]
        tail = rot_x(table[n - 1, 3]).copy()
        tail[0, 3] = table[n - 1, 2]
        tool = (tail @ np.append(tool, 1.0))[:3]
        out = from_modified_dh(out.name, mod, tool, signs=signs, base=base,
                               joint_limits=model.joint_limits, ball_radius=desc.ball_radius,
                               source=desc.source)
    if desc.meta.get("joint_names"):
        meta["joint_names"] = tuple(desc.meta["joint_names"])
    object.__setattr__(out, "meta", meta)
    return out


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
    assert inp is not None  # the caller checks
    for j in range(n - 1):
        if abs(table[j, 3]) < 1e-12 and abs(table[j, 4]) < 1e-12 and abs(table[j, 1]) < 1e-12:
            table[j, 1] = inp[j, 1]
            table[j + 1, 1] -= inp[j, 1]
    for k in (0, 3):  # the representative of each angle nearest the input's
        table[:, k] = inp[:, k] + np.array([_wrap(v) for v in table[:, k] - inp[:, k]])
    return base


def _last_frame_zero(desc: RobotDescription) -> FloatArray:
    return description_frames(desc, np.zeros((1, desc.n_joints)))[-1, 0]
