"""Robot descriptions: a revolute chain in the robot's own base frame.

A description is what a user has before calibration: a standard or modified DH table from
the datasheet, or a URDF, plus a probe point. It is *not* the identification model (that is
``planecal.core.model.Model``, built from a description by ``planecal.robot.convert``).

Internally every description is one general form, whatever it was read from::

    base_from_tip(q) = F_0 Rz(q_1) F_1 Rz(q_2) ... Rz(q_n) F_n,    q_j = s_j r_j + c_j

with ``F_j`` constant 4x4 transforms (mm), ``r_j`` the joint *reading* (what the
controller or the touch CSV reports, rad), ``s_j = +-1`` its sign and ``c_j`` its offset
(rad). The probe point is ``tool`` in the frame after ``F_n``.

- standard DH, row j = ``{theta_offset, d, a, alpha}``: ``A_j = Rz(q_j) Tz(d) Tx(a) Rx(alpha)``
  with ``q_j = s_j r_j + theta_offset_j``; so ``F_0 = base`` and ``F_j = Tz Tx Rx`` of row j.
  An optional ``beta`` per row appends ``Ry(beta)`` (Hayati's extension; written by
  ``export.to_description(..., hayati='beta')``).
- modified DH (Craig), row j = ``{alpha, a, theta_offset, d}`` with alpha, a meaning
  alpha_{j-1}, a_{j-1}: ``A_j = Rx(alpha) Tx(a) Rz(q_j) Tz(d)``. An optional ``beta`` (also
  meaning beta_{j-1}) inserts Hayati's ``Ry(beta)`` after ``Tx(a)``:
  ``A_j = Rx(alpha) Tx(a) Ry(beta) Rz(q_j) Tz(d)``, the same extra rotation as standard DH's
  ``Ry(beta)`` at the end of row j-1 (written by ``export.to_description(...,
  'modified_dh', hayati='beta')`` only on a row whose axes j-1, j are nearly parallel).
- URDF: the joint origins between ``base_link`` and ``tip_link``, fixed joints folded in;
  each revolute axis ``u`` is turned onto z by a constant rotation folded into the
  neighbouring ``F``. Readings are the URDF joint positions (m -> mm on the way in).

YAML keys of a description file (mm and degrees)::

    name: Motoman right arm
    frame: base                      # marks a description (robot base frame)
    convention: standard_dh          # or modified_dh
    joints: [{theta_offset: -90, d: -263.0, a: 0, alpha: 15}, ...]   # optional 'name' per row
    base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}   # optional, mm and deg, R = Rz(y) Ry(p) Rx(r)
    tool: [0, 0, 354]                # probe point in the last frame, mm
    ball_radius: 58                  # optional, mm
    joint_limits: [[lo, hi], ...]    # optional, deg, limits of the readings
    joint_signs: [1, 1, ...]         # optional

or, for a URDF, ``urdf: path`` (relative to the YAML file), ``base_link``, ``tip_link``,
``tool`` (in the tip link frame, mm), optional ``joint_signs``, ``joint_offsets`` (deg),
``joint_limits`` (deg; default: the URDF limits), ``ball_radius``.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from planecal.core.limits import finite_number, read_input_text, short_repr
from planecal.core.names import one_line, yaml_quoted
from planecal.errors import InputError, PlanecalError

FloatArray = npt.NDArray[np.float64]

CONVENTIONS = ("standard_dh", "modified_dh", "urdf", "general")
_DESC_KEYS = frozenset({
    "name", "frame", "convention", "joints", "base", "tool", "ball_radius", "joint_limits",
    "joint_signs", "urdf", "base_link", "tip_link", "joint_offsets", "calibrated_span",
})
_STD_ROW = frozenset({"theta_offset", "d", "a", "alpha", "beta"})
_MOD_ROW = frozenset({"alpha", "a", "theta_offset", "d", "beta"})


class DescriptionError(PlanecalError):
    """A description is inconsistent (programming error, not a user file)."""


# ---------------------------------------------------------------------------------------
# elementary transforms (4x4, mm, rad)
# ---------------------------------------------------------------------------------------
def rot_x(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_y(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans(x: float, y: float, z: float) -> FloatArray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def transform_from_xyz_rpy(xyz, rpy) -> FloatArray:
    """4x4 from a translation (mm) and URDF roll-pitch-yaw (rad): R = Rz(y) Ry(p) Rx(r)."""
    t = rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0])
    t[:3, 3] = xyz
    return t


def xyz_rpy_from_transform(t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Inverse of ``transform_from_xyz_rpy``: (xyz mm, rpy rad)."""
    r = t[:3, :3]
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if math.hypot(r[0, 0], r[1, 0]) < 1e-12:  # gimbal lock: put everything in roll
        yaw = 0.0
        roll = math.atan2(-r[1, 2], r[1, 1]) if pitch > 0 else -math.atan2(-r[1, 2], r[1, 1])
    else:
        yaw = math.atan2(r[1, 0], r[0, 0])
        roll = math.atan2(r[2, 1], r[2, 2])
    return t[:3, 3].copy(), np.array([roll, pitch, yaw])


def modified_link(row: FloatArray) -> FloatArray:
    """The part ``Rx(alpha) Tx(a) Ry(beta)`` of a modified DH row [theta_offset, d, a, alpha,
    beta] (mm, rad) that comes before its joint rotation."""
    return rot_x(row[3]) @ trans(row[2], 0, 0) @ rot_y(row[4])


def std_dh_row(d: float, a: float, alpha: float, beta: float = 0.0) -> FloatArray:
    """The constant part ``Tz(d) Tx(a) Rx(alpha) Ry(beta)`` of a standard DH row."""
    return trans(0, 0, d) @ trans(a, 0, 0) @ rot_x(alpha) @ rot_y(beta)


# ---------------------------------------------------------------------------------------
# the description
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RobotDescription:
    """A revolute chain in the robot's base frame.

    Attributes
    ----------
    name : str
    fixed : (n+1, 4, 4)
        Constant transforms ``F_0..F_n`` (mm), see the module docstring.
    signs : (n,) +1 or -1
        Joint reading signs: joint angle ``q_j = signs_j * reading_j + offsets_j``.
    offsets : (n,) rad
        Joint reading offsets (for DH input: theta_offset; for URDF: ``joint_offsets``).
    tool : (3,) mm
        Probe point in the frame after ``F_n``.
    joint_limits : (n, 2) rad or None
        Limits of the readings.
    ball_radius : float or None, mm
        Radius of a ball probe (its centre is ``tool``).
    convention : str
        What the description was read from: standard_dh, modified_dh, urdf or general.
    table : (n, 5) or None
        The DH table as read, columns [theta_offset, d, a, alpha, beta] (mm, rad); for
        modified DH, a and alpha of row j are a_{j-1}, alpha_{j-1}. None for URDF.
    base : (4, 4)
        Base transform of a DH table (identity unless the file gives ``base``).
    source : str
    meta : dict
        Free-form extras (the URDF loader stores its joint names and axes here).
    """

    name: str
    fixed: FloatArray
    signs: FloatArray
    offsets: FloatArray
    tool: FloatArray
    joint_limits: FloatArray | None = None
    ball_radius: float | None = None
    convention: str = "general"
    table: FloatArray | None = None
    base: FloatArray = field(default_factory=lambda: np.eye(4))
    source: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        fixed = np.array(self.fixed, dtype=float)
        if fixed.ndim != 3 or fixed.shape[1:] != (4, 4) or fixed.shape[0] < 2:
            raise DescriptionError(f"fixed must be (n+1, 4, 4) with n >= 1, got {fixed.shape}")
        n = fixed.shape[0] - 1
        arrays = {"fixed": fixed}
        for nm, shape in (("signs", (n,)), ("offsets", (n,)), ("tool", (3,))):
            a = np.array(getattr(self, nm), dtype=float)
            if a.shape != shape:
                raise DescriptionError(f"{nm} must have shape {shape}, got {a.shape}")
            arrays[nm] = a
        if not np.all(np.abs(arrays["signs"]) == 1):
            raise DescriptionError("signs must be +1 or -1")
        if self.joint_limits is not None:
            lim = np.array(self.joint_limits, dtype=float)
            if lim.shape != (n, 2) or np.any(lim[:, 0] > lim[:, 1]):
                raise DescriptionError(f"joint_limits must be (n, 2) with low <= high, got {lim}")
            arrays["joint_limits"] = lim
        if self.table is not None:
            arrays["table"] = np.array(self.table, dtype=float)
        arrays["base"] = np.array(self.base, dtype=float)
        if self.convention not in CONVENTIONS:
            raise DescriptionError(f"convention {self.convention!r} not in {CONVENTIONS}")
        for nm, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, nm, a)

    @property
    def n_joints(self) -> int:
        return self.fixed.shape[0] - 1

    def joint_angles(self, readings: FloatArray) -> FloatArray:
        """(m, n) joint angles ``q = signs * readings + offsets`` (rad)."""
        return np.atleast_2d(readings) * self.signs + self.offsets


def _rz_batch(q: FloatArray) -> FloatArray:
    """(m, 4, 4) rotations about z."""
    m = q.shape[0]
    out = np.zeros((m, 4, 4))
    c, s = np.cos(q), np.sin(q)
    out[:, 0, 0] = c
    out[:, 0, 1] = -s
    out[:, 1, 0] = s
    out[:, 1, 1] = c
    out[:, 2, 2] = 1.0
    out[:, 3, 3] = 1.0
    return out


def description_frames(desc: RobotDescription, readings: FloatArray) -> FloatArray:
    """(n+1, m, 4, 4) frames after each ``F_j`` in the base frame: frame j carries joint j+1.

    ``readings`` is (m, n) rad. Frame 0 is ``F_0``; frame n is the last link frame (the
    tool point is ``tool`` in it).
    """
    q = desc.joint_angles(readings)
    m = q.shape[0]
    out = np.empty((desc.n_joints + 1, m, 4, 4))
    t = np.broadcast_to(desc.fixed[0], (m, 4, 4)).copy()
    out[0] = t
    for j in range(desc.n_joints):
        t = t @ _rz_batch(q[:, j]) @ desc.fixed[j + 1]
        out[j + 1] = t
    return out


def description_fk(desc: RobotDescription, readings: FloatArray) -> FloatArray:
    """(m, 3) tool points in the robot base frame, mm, for (m, n) readings in rad."""
    readings = np.atleast_2d(np.asarray(readings, dtype=float))
    if readings.shape[1] != desc.n_joints:
        raise DescriptionError(
            f"readings have {readings.shape[1]} joints, the description {desc.n_joints}"
        )
    # the tool point carried from the last frame to the base, right to left:
    # p = F_0 Rz(q_1) F_1 ... Rz(q_n) F_n [tool; 1], one (m, 4) point instead of (m, 4, 4)
    # frames (the same products in another order: equal to rounding, ~1e-13 mm)
    q = desc.joint_angles(readings)
    v = np.broadcast_to(desc.fixed[-1] @ np.append(desc.tool, 1.0), (q.shape[0], 4)).copy()
    for j in range(desc.n_joints - 1, -1, -1):
        c, s = np.cos(q[:, j]), np.sin(q[:, j])
        x, y = v[:, 0].copy(), v[:, 1]
        v[:, 0] = c * x - s * y
        v[:, 1] = s * x + c * y
        v = v @ desc.fixed[j].T
    return np.ascontiguousarray(v[:, :3])


def axis_lines(desc: RobotDescription) -> tuple[FloatArray, FloatArray]:
    """Joint axes at zero readings, in the base frame.

    Returns
    -------
    points : (n, 3) mm, a point on each axis (the origin of the frame that carries it)
    directions : (n, 3) unit vectors, ``signs_j`` times the frame's z: a positive reading
        turns the chain positively about this direction.
    """
    frames = description_frames(desc, np.zeros((1, desc.n_joints)))[:-1, 0]
    return frames[:, :3, 3].copy(), frames[:, :3, 2] * desc.signs[:, None]


def tool_at_zero(desc: RobotDescription) -> FloatArray:
    """(3,) tool point at zero readings, base frame, mm."""
    return description_fk(desc, np.zeros((1, desc.n_joints)))[0]


# ---------------------------------------------------------------------------------------
# building descriptions
# ---------------------------------------------------------------------------------------
def from_standard_dh(
    name: str,
    table: FloatArray,
    tool: FloatArray,
    *,
    signs: FloatArray | None = None,
    base: FloatArray | None = None,
    joint_limits: FloatArray | None = None,
    ball_radius: float | None = None,
    source: str = "",
) -> RobotDescription:
    """Description from a standard DH table (n, 4 or 5): [theta_offset, d, a, alpha(, beta)]."""
    table = np.array(table, dtype=float)
    if table.shape[1] == 4:
        table = np.hstack([table, np.zeros((table.shape[0], 1))])
    base = np.eye(4) if base is None else np.asarray(base, dtype=float)
    fixed = [base] + [std_dh_row(r[1], r[2], r[3], r[4]) for r in table]
    n = table.shape[0]
    return RobotDescription(
        name=name, fixed=np.array(fixed), signs=np.ones(n) if signs is None else signs,
        offsets=table[:, 0], tool=tool, joint_limits=joint_limits, ball_radius=ball_radius,
        convention="standard_dh", table=table, base=base, source=source,
    )


def from_modified_dh(
    name: str,
    table: FloatArray,
    tool: FloatArray,
    *,
    signs: FloatArray | None = None,
    base: FloatArray | None = None,
    joint_limits: FloatArray | None = None,
    ball_radius: float | None = None,
    source: str = "",
) -> RobotDescription:
    """Description from a modified (Craig) DH table (n, 4 or 5).

    Columns [theta_offset, d, a_{j-1}, alpha_{j-1}(, beta_{j-1})], mm and rad: row j is
    ``Rx(alpha) Tx(a) Ry(beta) Rz(q_j) Tz(d)`` (beta, Hayati's, only for nearly parallel
    axes j-1 and j; 0 otherwise).
    """
    table = np.array(table, dtype=float)
    if table.shape[1] == 4:
        table = np.hstack([table, np.zeros((table.shape[0], 1))])
    base = np.eye(4) if base is None else np.asarray(base, dtype=float)
    n = table.shape[0]
    fixed = [base @ modified_link(table[0])]
    for j in range(n):
        f = trans(0, 0, table[j, 1])
        if j + 1 < n:
            f = f @ modified_link(table[j + 1])
        fixed.append(f)
    return RobotDescription(
        name=name, fixed=np.array(fixed), signs=np.ones(n) if signs is None else signs,
        offsets=table[:, 0], tool=tool, joint_limits=joint_limits, ball_radius=ball_radius,
        convention="modified_dh", table=table, base=base, source=source,
    )


def _keys(keys) -> list[str]:
    """Keys of a mapping as sorted strings (a YAML mapping may mix key types)."""
    return sorted(short_repr(k) if not isinstance(k, str) else k for k in keys)


def _num(value: object, where: str) -> float:
    """A description value: finite, |v| <= ``MAX_VALUE`` (mm or deg)."""
    return finite_number(value, where, MAX_VALUE)


MAX_VALUE = 1e9
"""|number| above this (mm or deg) in a description is refused. Far above any robot, but
the plain-DH (common normal) form of nearly parallel axes reaches 1e7-1e8 mm
(``export.to_description(..., hayati='common_normal')``)."""


def referenced_files(path: str | os.PathLike) -> list[Path]:
    """Files a description YAML refers to (its ``urdf:``), for the output-overwrite check.
    Anything unreadable gives an empty list (the loader reports it)."""
    try:  # a top-level "urdf: PATH" line; no YAML parse of the whole file (it may be huge)
        m = re.search(r"(?m)^urdf[ \t]*:[ \t]*(\S.*?)[ \t]*$",
                      read_input_text(path, "a YAML file"))
        value = yaml.safe_load(m.group(1)) if m else None
    except (PlanecalError, yaml.YAMLError, ValueError, TypeError, RecursionError):
        return []
    if not isinstance(value, str):
        return []
    u = Path(value)
    if not u.is_absolute():
        u = Path(path).parent / u
    return [u] if u.is_file() else []


def _vector(value, length: int, where: str) -> FloatArray:
    if not isinstance(value, list) or len(value) != length:
        raise InputError(f"{where}: expected a list of {length} numbers, got {short_repr(value)}")
    return np.array([_num(v, f"{where}[{i}]") for i, v in enumerate(value)])


def is_description_doc(doc: object) -> bool:
    """True when a parsed YAML document is a robot description (not an identification model)."""
    return isinstance(doc, dict) and (
        doc.get("frame") == "base" or "urdf" in doc or "joints" in doc
        or (isinstance(doc.get("convention"), str) and doc["convention"].endswith("_dh"))
    )


def _signs(doc: dict, n: int, source: str) -> FloatArray:
    if doc.get("joint_signs") is None:
        return np.ones(n)
    s = _vector(doc["joint_signs"], n, f"{source}: joint_signs")
    if not np.all(np.abs(s) == 1):
        raise InputError(f"{source}: joint_signs must be 1 or -1, got "
                         f"{short_repr(doc['joint_signs'])}")
    return s


def _limits(lim, n: int, source: str) -> FloatArray | None:
    if lim is None:
        return None
    if not isinstance(lim, list) or len(lim) != n:
        raise InputError(f"{source}: joint_limits must list {n} [low, high] pairs (deg)")
    out = np.zeros((n, 2))
    for i, pair in enumerate(lim):
        out[i] = np.radians(_vector(pair, 2, f"{source}: joint_limits[{i}]"))
        if out[i, 0] > out[i, 1]:
            raise InputError(f"{source}: joint_limits[{i}]: low {pair[0]} is above high {pair[1]}")
    return out


# ---------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------
def _fmt(v: float) -> str:
    r = round(float(v), 10)
    text = repr(0.0 if r == 0 else r)
    mant, e, exp = text.partition("e")
    if e and "." not in mant:  # YAML 1.1 reads '1e-10' as a string, '1.0e-10' as a number
        text = f"{mant}.0e{exp}"
    return text


def description_to_yaml(desc: RobotDescription, header: str = "") -> str:
    """YAML text of a DH description (the format ``description_from_dict`` reads).

    Raises ``DescriptionError`` for a description without a DH table (URDF or general):
    write those with ``planecal.robot.urdf.description_to_urdf``.
    """
    if desc.table is None or desc.convention not in ("standard_dh", "modified_dh"):
        raise DescriptionError(
            f"'{desc.name}' has no DH table (convention {desc.convention}); export it with "
            "export.to_description(..., convention='standard_dh') first, or write a URDF"
        )
    out = [f"# {one_line(h)}" for h in header.splitlines()]
    out += [f"name: {yaml_quoted(desc.name)}",
            "frame: base", f"convention: {desc.convention}"]
    if not np.allclose(desc.base, np.eye(4), atol=1e-15, rtol=0):
        xyz, rpy = xyz_rpy_from_transform(desc.base)
        out.append(f"base: {{xyz: [{', '.join(_fmt(v) for v in xyz)}], "
                   f"rpy: [{', '.join(_fmt(math.degrees(v)) for v in rpy)}]}}")
    out.append("joints:")
    names = desc.meta.get("joint_names")
    for j, row in enumerate(desc.table):
        cells = [f"theta_offset: {_fmt(math.degrees(row[0]))}", f"d: {_fmt(row[1])}",
                 f"a: {_fmt(row[2])}", f"alpha: {_fmt(math.degrees(row[3]))}"]
        if row[4] != 0:  # only a row that needs Hayati's beta gets the key
            cells.append(f"beta: {_fmt(math.degrees(row[4]))}")
        if names and len(names) == desc.n_joints and desc.convention != "urdf":
            cells.append(f"name: {yaml_quoted(names[j])}")
        out.append(f"  - {{{', '.join(cells)}}}")
    out.append(f"tool: [{', '.join(_fmt(v) for v in desc.tool)}]")
    if desc.ball_radius is not None:
        out.append(f"ball_radius: {_fmt(desc.ball_radius)}")
    if desc.joint_limits is not None:
        pairs = ", ".join(f"[{_fmt(math.degrees(a))}, {_fmt(math.degrees(b))}]"
                          for a, b in desc.joint_limits)
        out.append(f"joint_limits: [{pairs}]")
    if np.any(desc.signs != 1):
        out.append(f"joint_signs: [{', '.join(str(int(s)) for s in desc.signs)}]")
    span = desc.meta.get("calibrated_span")
    if span is not None:  # the readings the calibration saw (deg): it is claimed only there
        pairs = ", ".join(f"[{_fmt(a)}, {_fmt(b)}]"
                          for a, b in zip(span["min_deg"], span["max_deg"], strict=True))
        out.append(f"calibrated_span: [{pairs}]")
    return "\n".join(out) + "\n"
