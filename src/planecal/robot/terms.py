"""The user's own terms: the entries of a DH description and how they relate to the
identification model.

A user writes a DH table (``theta_offset, d, a, alpha`` per joint, standard or modified
DH, optionally joint names); planecal identifies the parameters of its own identification
model (``core.model.Model``, frame -1 on the plane). This module goes back and forth:

- ``Entry`` names one table entry: ``joint<k>.<column>`` (k 1-based, as in the table) or
  ``<joint name>.<column>`` when the description names its joints (``U.d``).
- ``with_entries`` sets entries in a description (before conversion).
- ``table_jacobian`` is the numerical (central differences) Jacobian of the description
  table written back by ``export.to_description`` with respect to the identification
  model's parameters: it propagates the calibration covariance to the user's entries
  (``table_std``), and tells which identification parameter(s) an entry is
  (``entry_parameters``).
- ``undetermined_entries`` finds, by the same Jacobian, the entries plane touches cannot
  determine: those the set-up moves (the pose of the planes in the robot's base frame; the
  identification model's row 0, ``gamma1`` and ``d1``: ``export.shoulder_frame``), those
  that only parameters held for unobservability act on (a joint that never moves), and those
  no parameter acts on (an entry the tool point absorbs, one part of an offset along parallel
  axes). They are kept at their nominal value in the table and in every export, have no
  std, and ``--fix`` refuses them with the reason.

Units: mm and rad.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

import numpy as np

from planecal.core.model import Model
from planecal.errors import InputError
from planecal.robot.convert import Conversion, FloatArray
from planecal.robot.describe import (
    RobotDescription,
    description_frames,
    from_modified_dh,
    from_standard_dh,
)
from planecal.robot.export import to_description

COLUMNS = ("theta_offset", "d", "a", "alpha")
"""Columns of a DH table in the user's terms (modified DH: a, alpha are a_{j-1}, alpha_{j-1})."""
LENGTH_COLUMNS = ("d", "a")
STEP_MM = 1e-5
STEP_RAD = 1e-7
SUPPORT_TOL = 1e-6
"""An identification parameter takes part in a table entry when the entry's derivative with
respect to it exceeds this (mm/mm, rad/rad; mm/rad scaled by 1e-3, rad/mm by 1e3)."""


@dataclass(frozen=True)
class Entry:
    """One entry of the DH table: ``joint`` (0-based row), ``column`` (one of COLUMNS)."""

    joint: int
    column: str

    @property
    def label(self) -> str:
        return f"joint{self.joint + 1}.{self.column}"

    @property
    def is_length(self) -> bool:
        return self.column in LENGTH_COLUMNS


def has_table(desc: RobotDescription) -> bool:
    """True when the description is a DH table (standard or modified)."""
    return desc.table is not None and desc.convention in ("standard_dh", "modified_dh")


def joint_names(desc: RobotDescription) -> tuple[str, ...] | None:
    """The joint names the description gives (YAML ``name`` per row, URDF joints) or None."""
    names = desc.meta.get("joint_names")
    if names and len(names) == desc.n_joints:
        return tuple(str(s) for s in names)
    return None


def parse_entry(spec: str, desc: RobotDescription) -> Entry:
    """``joint4.d`` or ``U.d`` -> Entry (InputError naming what is allowed)."""
    head, dot, col = spec.strip().rpartition(".")
    names = joint_names(desc)
    allowed = ("joint<k>.<column> with k = 1.." f"{desc.n_joints}"
               + (f" or <name>.<column> with name in {', '.join(names)}" if names else "")
               + f", column one of {', '.join(COLUMNS)}")
    if not dot or col not in COLUMNS:
        raise InputError(f"option fixed={spec}: not a DH-table entry; use {allowed}")
    if not has_table(desc):
        raise InputError(f"option fixed={spec}: the robot '{desc.name}' has no DH table "
                         f"(convention {desc.convention}); fix identification parameters "
                         "by name instead")
    if names and head in names:
        return Entry(names.index(head), col)
    if head.startswith("joint") and head[5:].isdigit():
        k = int(head[5:])
        if 1 <= k <= desc.n_joints:
            return Entry(k - 1, col)
    raise InputError(f"option fixed={spec}: no joint '{head}'; use {allowed}")


def is_entry_spec(spec: str) -> bool:
    """True when ``spec`` (a --fix item without its value) looks like a table entry."""
    head, dot, col = spec.strip().rpartition(".")
    return bool(dot and head) and col in COLUMNS


def table_column(entry: Entry) -> int:
    """Column index of ``entry`` in ``RobotDescription.table``."""
    return COLUMNS.index(entry.column)


def with_entries(desc: RobotDescription, values: dict[Entry, float]) -> RobotDescription:
    """The description with table entries replaced (mm, rad)."""
    if not values:
        return desc
    if not has_table(desc):
        raise InputError(f"'{desc.name}' has no DH table")
    assert desc.table is not None  # has_table
    table = np.array(desc.table, dtype=float)
    for e, v in values.items():
        table[e.joint, table_column(e)] = v
    build = from_standard_dh if desc.convention == "standard_dh" else from_modified_dh
    out = build(desc.name, table, desc.tool, signs=desc.signs, base=desc.base,
                joint_limits=desc.joint_limits, ball_radius=desc.ball_radius,
                source=desc.source)
    return replace(out, meta=dict(desc.meta))


def entry_value(desc: RobotDescription, entry: Entry) -> float:
    assert desc.table is not None
    return float(desc.table[entry.joint, table_column(entry)])


# ---------------------------------------------------------------------------------------
# the table written back, and its Jacobian
# ---------------------------------------------------------------------------------------
def calibrated_description(conv: Conversion, model: Model, placement: str = "robot"
                           ) -> tuple[RobotDescription, str]:
    """``model`` written back in the description's own convention (DH tables only).

    Rows whose calibrated axes need Hayati's ``beta`` keep it (``export.to_description``,
    ``hayati='beta'``: standard DH after the row, modified DH before the joint rotation).
    Returns the description and its convention.
    """
    convention = conv.description.convention
    if convention not in ("standard_dh", "modified_dh"):
        convention = "standard_dh"
    return to_description(conv, model, convention, hayati="beta",
                          placement=placement), convention


def _table_vector(desc: RobotDescription) -> FloatArray:
    """(n*5 + 3,) the table (rows, 5 columns incl. beta) and the tool point."""
    assert desc.table is not None
    return np.concatenate([np.asarray(desc.table, dtype=float).ravel(), desc.tool])


def table_jacobian(conv: Conversion, model: Model, names: tuple[str, ...], *,
                   placement: str = "robot") -> tuple[FloatArray, FloatArray]:
    """Central-difference Jacobian of the written-back table w.r.t. model parameters.

    Returns (value (n*5+3,), J (n*5+3, len(names))): rows are the table entries in row-major
    order of ``RobotDescription.table`` (theta_offset, d, a, alpha, beta per joint), then the
    tool point x, y, z; names not in the model (plane parameters) give zero columns.
    ``placement``: that of ``export.to_description`` (the default places the calibrated
    shoulder frame at the nominal one, so the set-up parameters act on no entry).
    """
    desc, convention = calibrated_description(conv, model, placement)
    value = _table_vector(desc)
    J = np.zeros((value.size, len(names)))
    vec = model.vector
    for k, nm in enumerate(names):
        if nm not in model.names:
            continue
        i = model.index(nm)
        h = STEP_MM if nm[0] in "da" else STEP_RAD
        plus, minus = vec.copy(), vec.copy()
        plus[i] += h
        minus[i] -= h
        dp = _table_vector(calibrated_description(conv, model.with_vector(plus), placement)[0])
        dm = _table_vector(calibrated_description(conv, model.with_vector(minus), placement)[0])
        diff = dp - dm
        angles = np.zeros(value.size, dtype=bool)
        angles[:-3] = np.tile([True, False, False, True, True], desc.n_joints)
        diff[angles] = [(d + math.pi) % (2 * math.pi) - math.pi for d in diff[angles]]
        J[:, k] = diff / (2 * h)
    return value, J


def _is_length_name(nm: str) -> bool:
    return nm[0] in "da" and not nm.startswith("alpha")


def _support(row: FloatArray, names: tuple[str, ...], is_length: bool
             ) -> list[tuple[str, float]]:
    """(name, derivative) of the names that act on one table entry (``SUPPORT_TOL``)."""
    out = []
    for nm, w in zip(names, row, strict=True):
        scale = 1.0
        if is_length and not _is_length_name(nm):
            scale = 1e-3
        elif not is_length and _is_length_name(nm):
            scale = 1e3
        if abs(w) * scale > SUPPORT_TOL:
            out.append((nm, float(w)))
    return out


def entry_parameters(conv: Conversion, model: Model, entry: Entry,
                     names: tuple[str, ...]) -> list[tuple[str, float]]:
    """The identification parameters (among ``names``) that the entry depends on, with the
    derivative of the entry w.r.t. each (mm/mm, rad/rad, mm/rad or rad/mm)."""
    _, J = table_jacobian(conv, model, names)
    return _support(J[entry.joint * 5 + table_column(entry)], names, entry.is_length)


def setup_names(model: Model) -> tuple[str, ...]:
    """The identification model's set-up parameters: row 0 (the reference plane to axis 1),
    ``gamma1`` and ``d1`` (about and along axis 1, to where joint 1's link starts), defined
    ones included (``export.shoulder_frame``). The written-back table does not depend on
    them (``placement='robot'``)."""
    return tuple(nm for nm in model.names if nm.endswith("0") and nm[-2:-1].isalpha()) + (
        "gamma1", "d1")


PLACEMENT_REASON = (
    "changing it moves the whole robot rigidly in its base frame, which plane touches cannot "
    "tell from the planes' own poses (the base frame and the planes own it)")
LAST_ROW_REASON = "the tool point, given in this row's frame, absorbs it"
TOOL_REASON = "the last row's theta_offset carries the probe's angle about the last axis"
NOTHING_REASON = ("no calibrated parameter acts on it alone (an offset along parallel axes "
                  "whose sum sits in another row)")
_RIGID_READINGS = np.array([[0.0], [0.9], [-1.7], [2.6]])
"""Joint readings (rad, one column broadcast to every joint, times the joint number) at
which ``rigid_entries`` compares the chain's frames."""


def rigid_entries(desc: RobotDescription) -> tuple[Entry, ...]:
    """The table entries whose change moves every link frame (after joint 1) and the tool by
    one and the same rigid motion, at any joint readings.

    Such an entry places the whole robot in its base frame: joint 1's theta_offset and d
    (standard DH), also joint 1's alpha and a (modified DH), a d along axes parallel to axis
    1. Each plane's own pose absorbs a rigid motion of the robot, so plane touches never
    determine these. Found by central differences of ``description_frames``.
    """
    if not has_table(desc):
        return ()
    n = desc.n_joints
    r = _RIGID_READINGS * np.arange(1, n + 1)
    out = []
    for j in range(n):
        for c in COLUMNS:
            e = Entry(j, c)
            h = STEP_MM if e.is_length else STEP_RAD
            v = entry_value(desc, e)
            fp = description_frames(with_entries(desc, {e: v + h}), r)[1:]
            fm = description_frames(with_entries(desc, {e: v - h}), r)[1:]
            f0 = description_frames(desc, r)[1:]
            inv = np.linalg.inv(f0)
            twist = ((fp - fm) / (2 * h)) @ inv  # (n, m, 4, 4): the motion of each frame
            ref = twist[0, 0]
            if np.abs(ref).max() > 1e-6 and np.abs(twist - ref).max() <= 1e-6 * (
                    1.0 + np.abs(twist).max()):
                out.append(e)
    return tuple(out)


def undetermined_entries(conv: Conversion, model: Model, free: tuple[str, ...],
                         held: dict[str, str] | None = None) -> dict[Entry | str, str]:
    """The DH-table entries (and tool axes 'x', 'y', 'z') plane touches do not determine,
    each with the reason (one phrase).

    Found by computation, not by a list:

    - the entry places the whole robot rigidly in its base frame (``rigid_entries``): the
      set-up parameters (``setup_names``) and the planes' poses absorb it;
    - else no parameter of ``free`` (set-up parameters excluded) acts on it in the table
      as written: the central-difference Jacobian ``table_jacobian`` of the table w.r.t.
      the identification parameters has a zero row. ``held`` (name -> why it is held, e.g.
      'joint 3 never moves in these touches') names the reason when a held parameter acts
      on it; an entry of the last row is absorbed by the tool point; else
      ``NOTHING_REASON``.

    ``free``: identification names (plane parameters are ignored). Returns entry -> reason.
    """
    held = dict(held or {})
    setup = setup_names(model)
    robot = tuple(nm for nm in free if nm in model.names and nm not in setup)
    holders = tuple(nm for nm in held if nm in model.names and nm not in robot)
    _, J = table_jacobian(conv, model, robot + holders)
    rigid = set(rigid_entries(conv.description))
    n = model.n_joints
    out: dict[Entry | str, str] = {}
    for j in range(n):
        for c in COLUMNS:
            e = Entry(j, c)
            if e in rigid:
                out[e] = PLACEMENT_REASON
                continue
            acting = _support(J[5 * j + table_column(e)], robot + holders, e.is_length)
            if any(nm in robot for nm, _ in acting):
                continue
            why = [held[nm] for nm, _ in acting if nm in held]
            out[e] = why[0] if why else LAST_ROW_REASON if j == n - 1 else NOTHING_REASON
    for i, ax in enumerate("xyz"):
        acting = _support(J[5 * n + i], robot + holders, True)
        if not any(nm in robot for nm, _ in acting):
            why = [held[nm] for nm, _ in acting if nm in held]
            out[ax] = why[0] if why else TOOL_REASON
    return out


def tool_std(J: FloatArray, cov: FloatArray, n: int) -> FloatArray:
    """(3,) std of the tool point from the table Jacobian (mm)."""
    Jt = J[5 * n:]
    return np.sqrt(np.clip(np.einsum("ij,jk,ik->i", Jt, cov, Jt), 0.0, None))


def table_std(J: FloatArray, cov: FloatArray, n: int) -> FloatArray:
    """(n, 5) std of every table entry (mm, rad): sqrt(diag(J C J^T))."""
    var = np.einsum("ij,jk,ik->i", J[:5 * n], cov, J[:5 * n])
    return np.sqrt(np.clip(var, 0.0, None)).reshape(n, 5)


# ---------------------------------------------------------------------------------------
# holding entries
# ---------------------------------------------------------------------------------------
GIVEN_TOLERANCE_MM = 10.0
GIVEN_TOLERANCE_FRACTION = 0.2
GIVEN_TOLERANCE_RAD = math.radians(10.0)
"""A value given for an entry (``--fix joint4.d=VALUE``) must lie within max(10 mm, 20%)
(lengths) or 10 deg (angles) of the description's: farther is a wrong unit, entry or
description, and holding it would stretch the robot (the nominal check would then refuse
the touches with a less direct message)."""


@dataclass(frozen=True)
class HeldEntry:
    """A DH-table entry the user holds, and what it holds in the identification model.

    Attributes
    ----------
    label : 'joint4.d' (the spec as given is ``spec``)
    entry : Entry
    value : float, mm or rad: the value held (given, or the description's nominal)
    nominal : float, mm or rad: the description's value before it was set
    given : True when the user gave the value (a measured one), False: held at nominal
    parameters : identification parameters held for it, with the entry's derivative
    note : one sentence for the summary
    """

    spec: str
    label: str
    entry: Entry
    value: float
    nominal: float
    given: bool
    parameters: tuple[tuple[str, float], ...]
    note: str


def display(entry: Entry, value: float) -> str:
    """'302.7 mm' or '-90 deg' (tiny values as 0)."""
    if entry.is_length:
        return f"{clean(value, 4):g} mm"
    return f"{clean(math.degrees(value), 6):g} deg"


def clean(v: float, digits: int = 4) -> float:
    """``v`` rounded to ``digits`` decimals, with -0.0 and tiny values made 0.0."""
    r = round(float(v), digits)
    return 0.0 if r == 0 else r


def not_determined_error(spec: str, entry: Entry, reason: str, nominal: float) -> InputError:
    """The refusal of ``--fix`` on an entry plane touches do not determine."""
    return InputError(
        f"option fixed={spec}: {entry.label} is not determined by plane touches: {reason}; "
        f"it is kept at its nominal value ({display(entry, nominal)}) in the table and in "
        "every export, so there is nothing to hold (a measured value belongs in the "
        "description file)")


def set_entries(desc: RobotDescription, specs: dict[str, float | None]
                ) -> tuple[RobotDescription, list[tuple[str, Entry, float, float, bool]]]:
    """Parse ``specs`` (entry -> value mm/rad, or None for nominal) and set the values.

    Returns the description with the given values and, per spec, (spec, entry, value,
    nominal, given).
    """
    out = []
    values: dict[Entry, float] = {}
    rigid = rigid_entries(desc) if specs else ()
    for spec, v in specs.items():
        e = parse_entry(spec, desc)
        if e in values:
            raise InputError(f"option fixed={spec}: {e.label} is given twice")
        nominal = entry_value(desc, e)
        if e in rigid:
            raise not_determined_error(spec, e, PLACEMENT_REASON, nominal)
        value = nominal if v is None else float(v)
        if not math.isfinite(value):
            raise InputError(f"option fixed={spec}: the value must be finite")
        limit = max(GIVEN_TOLERANCE_MM, GIVEN_TOLERANCE_FRACTION * abs(nominal)) \
            if e.is_length else GIVEN_TOLERANCE_RAD
        if abs(value - nominal) > limit:
            raise InputError(
                f"option fixed={spec}: {e.label} = {display(e, value)} is far from the "
                f"description's {display(e, nominal)} (limit {display(e, limit)}): a held "
                "entry is a measured value of this robot, near its nominal one; check the "
                "value, its unit (mm, deg) and the entry, or correct the description")
        values[e] = value
        out.append((spec, e, value, nominal, v is not None))
    return with_entries(desc, values), out


def hold_entries(conv: Conversion, model: Model, parsed: list, candidates: tuple[str, ...],
                 held: dict[str, str] | None = None) -> tuple[HeldEntry, ...]:
    """Which identification parameters (among ``candidates``) make each entry held.

    An entry whose written-back value depends on one identification parameter holds that
    one. An entry that depends on several holds all of them (more than the entry alone:
    said in its note). An entry plane touches do not determine (``undetermined_entries``;
    ``held``: name -> why, the parameters already held for unobservability) is refused
    (``InputError`` with the reason): it is kept at its nominal value anyway.
    """
    out = []
    if parsed:
        undetermined = undetermined_entries(conv, model, candidates, held)
    for spec, e, value, nominal, given in parsed:
        what = f"{e.label} = {display(e, value)} ({'given' if given else 'nominal'})"
        if e in undetermined:
            raise not_determined_error(spec, e, undetermined[e], nominal)
        params = entry_parameters(conv, model, e, candidates)
        if not params:
            raise InputError(
                f"option fixed={spec}: {e.label} cannot be held alone: no calibrated "
                "parameter acts on it; if its value is known, write it in the description "
                "file")
        if len(params) == 1:
            note = f"{what}: held exactly in the calibration"
        else:
            note = (f"{what} cannot be held alone: it is a combination of {len(params)} "
                    f"identification parameters ({', '.join(p for p, _ in params)}), all of "
                    "which are held (more than the entry itself)")
        out.append(HeldEntry(spec=spec, label=e.label, entry=e, value=value, nominal=nominal,
                             given=given, parameters=tuple(params), note=note))
    return tuple(out)


def entry_of_parameters(conv: Conversion, model: Model, names: tuple[str, ...]
                        ) -> dict[str, Entry]:
    """identification name -> the table entry that is exactly that parameter (one-to-one
    dependence), for the names that have one."""
    _, J = table_jacobian(conv, model, names)
    n = model.n_joints
    out: dict[str, Entry] = {}
    for j in range(n):
        for c in COLUMNS:
            e = Entry(j, c)
            row = J[5 * j + table_column(e)]
            big = [k for k in range(len(names)) if abs(row[k]) > SUPPORT_TOL]
            if len(big) == 1 and names[big[0]] not in out:
                out[names[big[0]]] = e
    return out


# ---------------------------------------------------------------------------------------
# messages in the user's terms
# ---------------------------------------------------------------------------------------
SETUP_TERMS = {"gamma0": "set-up: plane turn about its normal",
               "d0": "set-up: plane distance to axis 1",
               "a0": "set-up: plane offset",
               "alpha0": "set-up: plane tilt 1",
               "beta0": "set-up: plane tilt 2",
               "gamma1": "set-up: plane turn about axis 1",
               "d1": "set-up: plane height on axis 1"}
"""What the identification model's set-up parameters are, in words (``setup_names``)."""
_NAME = re.compile(r"(?<![\w.])(gamma|alpha|beta|d|a)(\d+)(?![\w.])")


def parameter_terms(conv: Conversion, model: Model) -> dict[str, str]:
    """Identification parameter name -> the user's term for it, for messages.

    Set-up parameters are named in words (``SETUP_TERMS``); every other parameter by the
    entries of the written-back table (and ``tool.x/y/z``) it moves (central-difference
    Jacobian, ``SUPPORT_TOL``): 'joint4.d', or 'joint2.a/joint3.d' for one that moves
    several. A parameter that moves none keeps its name.
    """
    setup = setup_names(model)
    names = tuple(nm for nm in model.free_names() if nm not in setup)
    _, J = table_jacobian(conv, model, names)
    n = model.n_joints
    labels = [f"joint{j + 1}.{c}" for j in range(n) for c in (*COLUMNS, "beta")]
    labels += ["tool.x", "tool.y", "tool.z"]
    lengths = [c in LENGTH_COLUMNS for _ in range(n) for c in (*COLUMNS, "beta")] + [True] * 3
    out = {nm: SETUP_TERMS[nm] for nm in setup if nm in SETUP_TERMS}
    for k, nm in enumerate(names):
        moved = [labels[i] for i in range(len(labels))
                 if _support(J[i, k:k + 1], (nm,), lengths[i])]
        if moved:
            out[nm] = "/".join(moved[:3]) + ("/..." if len(moved) > 3 else "")
    return out


def in_user_terms(text: str, terms: dict[str, str]) -> str:
    """``text`` with every identification parameter name that ``terms`` knows (``d4``,
    ``alpha0``) replaced by the user's term (``parameter_terms``)."""
    if not terms:
        return text
    return _NAME.sub(lambda m: terms.get(m.group(0), m.group(0)), text)


_HELD_AT = re.compile(r"; held at [-+0-9.eE]+ (mm|deg)")


def auto_fix_in_terms(conv: Conversion, model: Model, reasons: tuple[str, ...] | list[str],
                      terms: dict[str, str]) -> tuple[str, ...]:
    """Auto-fix reasons ('a2: ...; held at -425 mm.') in the user's terms: the name by
    ``terms``, the value held as the entry's own nominal value ('held at joint2.a = -425 mm
    (nominal)'), or 'held at its nominal value' when no one entry is that parameter."""
    out = []
    one = entry_of_parameters(conv, model, model.free_names()) if reasons else {}
    for why in reasons:
        entry = one.get(why.partition(":")[0].strip())
        held = "; held at its nominal value" if entry is None else \
            f"; held at {entry.label} = {display(entry, entry_value(conv.description, entry))} " \
            "(nominal)"
        out.append(in_user_terms(_HELD_AT.sub(held, why), terms))
    return tuple(out)
