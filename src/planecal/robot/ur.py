"""The Universal Robots kinematics YAML of ``ur_description`` / ``ur_calibration``.

``ur_description`` builds its URDF from a kinematics file (the xacro argument
``kinematics_parameters_file``, the driver's ``kinematics_params_file`` / ``kinematics_config``)::

    kinematics:
      shoulder:  {x, y, z, roll, pitch, yaw}
      upper_arm: {...}
      forearm:   {...}
      wrist_1:   {...}
      wrist_2:   {...}
      wrist_3:   {...}
      hash: calib_...

Segment j is the origin of joint j (m and rad): translate (x, y, z), rotate by the fixed-axis
roll-pitch-yaw ``Rz(yaw) Ry(pitch) Rx(roll)``, then rotate about z by the joint angle (the
controller's reading). The chain starts at ur_description's ``base`` frame (the controller's
base, = ``base_link_inertia``) and ends at the ``wrist_3_link`` frame (``tool0`` of a UR
has no further offset). ``ur_calibration`` writes the robot's factory calibration in this
form; the ``hash`` identifies that calibration: the driver compares it with the robot's own
and warns on a mismatch, so a file written here must carry the robot's own hash.

This module writes a calibrated description in this form, laid out like the UR defaults
(segment j = ``Tx(a_{j-1}) Rx(alpha_{j-1}) Ry(beta_{j-1}) Tz(d_j) Rz(theta_offset_j)`` of
the standard DH table, the base transform in the shoulder segment), so that the meshes of
``ur_description`` stay on their links.
"""

from __future__ import annotations

import math
import re

import numpy as np
import yaml

from planecal.errors import InputError
from planecal.robot.describe import (
    FloatArray,
    RobotDescription,
    description_frames,
    rot_x,
    rot_y,
    rot_z,
    trans,
    xyz_rpy_from_transform,
)

UR_SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
UR_JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                  "wrist_2_joint", "wrist_3_joint")
"""The joint names of ``ur_description`` (a URDF with these is a UR arm)."""
_HASH = re.compile(r"^[A-Za-z0-9_\-]+$")
_UR_NAME = re.compile(r"(?i)(?<![a-z0-9])(ur ?-?[0-9]{1,2}e?|universal[ _-]?robots?)(?![a-z0-9])")
_AXIS_TOL = math.radians(1.0)
"""Axes within this of parallel (or perpendicular) count as parallel (perpendicular)."""


def check_ur_hash(ur_hash: object) -> str:
    """The robot's own kinematics hash, checked (letters, digits, _ and -); InputError else."""
    if not isinstance(ur_hash, str) or not _HASH.match(ur_hash):
        raise InputError(f"option ur_hash={ur_hash!r}: give the robot's own kinematics hash, e.g. "
                         "calib_12788084448423163542 (letters, digits, _ and - only)")
    return ur_hash


def not_universal_robot(name: str, axes: FloatArray,
                        joint_names: tuple[str, ...] | None = None) -> str | None:
    """Why a robot is not a Universal Robots arm, or None when it is one.

    ``axes`` (n, 3): its joint axis directions at zero readings (any frame). A UR arm has
    six joints with axis 1 perpendicular to 2, axes 2, 3 and 4 parallel, 4 perpendicular to
    5 and 5 to 6 (within 1 deg), and says that it is one: its name holds a UR model (UR3,
    UR5e, UR10, ... or 'Universal Robots') or its joints carry ``ur_description``'s names
    (``UR_JOINT_NAMES``). Both are needed: other vendors build arms of the same structure
    (their controllers do not run URScript), and a name alone is no structure.
    """
    a = np.asarray(axes, dtype=float)
    if a.shape != (6, 3):
        return f"it has {a.shape[0]} joints; every Universal Robots arm has six"
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    cos = np.abs(np.einsum("ij,ij->i", a[:-1], a[1:]))  # |cos| of neighbours 1-2 ... 5-6
    parallel = cos > math.cos(_AXIS_TOL)
    perpendicular = cos < math.sin(_AXIS_TOL)
    if not (perpendicular[0] and parallel[1] and parallel[2] and perpendicular[3]
            and perpendicular[4]):
        return ("its joint axes are not laid out like a UR arm's (axis 1 perpendicular to 2, "
                "axes 2, 3, 4 parallel, 4 perpendicular to 5, 5 to 6)")
    named = bool(_UR_NAME.search(name)) or (
        joint_names is not None and tuple(joint_names) == UR_JOINT_NAMES)
    if not named:
        return ("neither its name nor its joint names say that it is a Universal Robots arm "
                "(name it e.g. 'UR5e ...', or use ur_description's joint names)")
    return None


def description_not_ur(desc: RobotDescription) -> str | None:
    """``not_universal_robot`` of a description (its axes at zero readings)."""
    frames = description_frames(desc, np.zeros((1, desc.n_joints)))
    axes = frames[:-1, 0, :3, 2]
    names = desc.meta.get("joint_names")
    return not_universal_robot(desc.name, axes, None if names is None else tuple(names))


def ur_segments(desc: RobotDescription) -> tuple[list[FloatArray], FloatArray]:
    """The six segment transforms (mm) and the probe point in the wrist_3 frame (mm).

    ``desc`` must be a standard DH description of a 6-joint arm (``export.to_description``
    with ``hayati='beta'``): ``desc.fixed[0] @ Rz(q_1) @ ... == S_1 Rz(r_1) ... S_6 Rz(r_6)``
    up to the probe point, with the readings ``r``.
    """
    if desc.n_joints != 6:
        raise InputError(f"the UR kinematics file has six joints; '{desc.name}' has "
                         f"{desc.n_joints}")
    if desc.table is None or desc.convention != "standard_dh":
        raise InputError("the UR kinematics file is written from a standard DH table")
    t = np.asarray(desc.table, dtype=float)
    segs = []
    for j in range(6):
        if j == 0:
            pre = np.asarray(desc.base, dtype=float)
        else:
            pre = trans(t[j - 1, 2], 0, 0) @ rot_x(t[j - 1, 3]) @ rot_y(t[j - 1, 4])
        segs.append(pre @ trans(0, 0, t[j, 1]) @ rot_z(t[j, 0]))
    tail = trans(t[5, 2], 0, 0) @ rot_x(t[5, 3]) @ rot_y(t[5, 4])
    for j in range(6):  # a reading sign -1: Rz(-r) = Rx(pi) Rz(r) Rx(pi)
        if desc.signs[j] < 0:
            segs[j] = segs[j] @ rot_x(math.pi)
            if j + 1 < 6:
                segs[j + 1] = rot_x(math.pi) @ segs[j + 1]
            else:
                tail = rot_x(math.pi) @ tail
    tool = (tail @ np.append(desc.tool, 1.0))[:3]
    return segs, tool


def _num(v: float) -> str:
    r = float(v)
    return repr(0.0 if abs(r) < 1e-15 else r)


def ur_kinematics_yaml(desc: RobotDescription, ur_hash: str, header: str = "") -> str:
    """The kinematics YAML text (m, rad) with the robot's own ``ur_hash``."""
    check_ur_hash(ur_hash)
    segs, tool = ur_segments(desc)
    out = [f"# {h}" for h in header.splitlines()]
    out.append("kinematics:")
    for nm, s in zip(UR_SEGMENTS, segs, strict=True):
        xyz, rpy = xyz_rpy_from_transform(s)
        out.append(f"  {nm}:")
        out += [f"    {k}: {_num(v / 1000.0)}" for k, v in zip("xyz", xyz, strict=True)]
        out += [f"    {k}: {_num(v)}" for k, v in zip(("roll", "pitch", "yaw"), rpy,
                                                      strict=True)]
    out.append(f"  hash: {ur_hash}")
    out.append(f"# probe point in the wrist_3_link (tool0) frame, mm: "
               f"[{', '.join(f'{v:.6f}' for v in tool)}]")
    return "\n".join(out) + "\n"


_TOOL_COMMENT = re.compile(r"^# probe point in the wrist_3_link \(tool0\) frame, mm: \[([^\]]*)\]",
                           re.M)


def description_from_ur_kinematics(text: str, source: str = "<UR kinematics>", *,
                                   tool: FloatArray | None = None,
                                   name: str = "UR (kinematics file)") -> RobotDescription:
    """Read a ``ur_description`` kinematics YAML (``ur_kinematics_yaml``, ``ur_calibration``)
    back as a description: base -> ``S_1 Rz(q_1) ... S_6 Rz(q_6)`` -> wrist_3 (mm, rad).

    ``tool`` (3,) mm: the probe point in the wrist_3 (tool0) frame; default the one in the
    file's comment (as ``ur_kinematics_yaml`` writes it), else the flange. Every problem is
    an ``InputError`` naming ``source``.
    """
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise InputError(f"{source}: not valid YAML: {err}") from err
    kin = doc.get("kinematics") if isinstance(doc, dict) else None
    if not isinstance(kin, dict) or any(seg not in kin for seg in UR_SEGMENTS):
        raise InputError(f"{source}: a UR kinematics file has kinematics: with "
                         f"{', '.join(UR_SEGMENTS)}")
    fixed = []
    for seg in UR_SEGMENTS:
        s = kin[seg]
        if not isinstance(s, dict) or any(
                isinstance(s.get(k), bool) or not isinstance(s.get(k), int | float)
                or not math.isfinite(s[k]) for k in ("x", "y", "z", "roll", "pitch", "yaw")):
            raise InputError(f"{source}: kinematics.{seg} needs finite x, y, z (m) and roll, "
                             "pitch, yaw (rad)")
        fixed.append(trans(1000.0 * s["x"], 1000.0 * s["y"], 1000.0 * s["z"])
                     @ rot_z(s["yaw"]) @ rot_y(s["pitch"]) @ rot_x(s["roll"]))
    fixed.append(np.eye(4))
    if tool is None:
        m = _TOOL_COMMENT.search(text)
        tool = np.array([float(v) for v in m.group(1).split(",")]) if m else np.zeros(3)
    return RobotDescription(name=name, fixed=np.array(fixed), signs=np.ones(6),
                            offsets=np.zeros(6), tool=np.asarray(tool, dtype=float),
                            convention="general", source=source,
                            meta={"ur_hash": kin.get("hash")})
