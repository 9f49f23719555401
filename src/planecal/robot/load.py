"""Reading robot description files: a built-in name or a YAML file (mm and degrees) with a
DH table or a ``urdf:`` path (the keys: ``planecal.robot.describe``). The URDF case goes
through ``planecal.robot.urdf``, which is why this sits above both.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from planecal.core.limits import (
    MAX_JOINTS,
    check_limit,
    parse_yaml_text,
    read_input_text,
    short_repr,
)
from planecal.core.names import JOINT_NAME_FORBIDDEN, check_name, one_line
from planecal.errors import InputError
from planecal.robot.builtin import builtin_doc, builtin_names
from planecal.robot.describe import (
    _DESC_KEYS,
    _MOD_ROW,
    _STD_ROW,
    RobotDescription,
    _keys,
    _limits,
    _num,
    _signs,
    _vector,
    from_modified_dh,
    from_standard_dh,
    is_description_doc,
    transform_from_xyz_rpy,
)
from planecal.robot.urdf import _from_urdf_doc


def description_from_dict(doc: object, source: str) -> RobotDescription:
    """Build a description from a parsed YAML document (mm and degrees).

    ``source`` names the file in error messages; a relative ``urdf:`` path is resolved
    against its directory. Every problem raises ``InputError`` naming the file and key.
    """
    if not isinstance(doc, dict):
        raise InputError(f"{source}: a robot description is a mapping with 'joints' or 'urdf'")
    unknown = set(doc) - _DESC_KEYS
    if unknown:
        raise InputError(
            f"{source}: unknown key(s) {_keys(unknown)}; allowed: {sorted(_DESC_KEYS)}"
        )
    if doc.get("frame", "base") != "base":
        raise InputError(f"{source}: frame: {short_repr(doc['frame'])}; a description has "
                         "frame: base")
    if "name" in doc:
        if not isinstance(doc["name"], str):
            raise InputError(f"{source}: 'name' must be a string")
        name = check_name(doc["name"], "robot name", f"{source}: name")
    else:
        name = one_line(Path(source).stem)
    if "tool" not in doc:
        raise InputError(f"{source}: 'tool' is missing: the probe point [x, y, z] in mm "
                         "in the last link frame")
    tool = _vector(doc["tool"], 3, f"{source}: tool")
    ball = doc.get("ball_radius")
    if ball is not None:
        ball = _num(ball, f"{source}: ball_radius")
        if ball < 0:
            raise InputError(f"{source}: ball_radius must be >= 0 mm, got {ball}")
    if "urdf" in doc:
        if "joints" in doc or "convention" in doc:
            raise InputError(f"{source}: give either 'urdf' or 'convention' with 'joints'")
        return _from_urdf_doc(doc, source, name, tool, ball)
    for key in ("base_link", "tip_link", "joint_offsets"):
        if key in doc:
            raise InputError(f"{source}: '{key}' belongs to a URDF description (urdf: path)")
    conv = doc.get("convention")
    if conv not in ("standard_dh", "modified_dh"):
        raise InputError(
            f"{source}: convention: {short_repr(conv)}; use standard_dh or modified_dh "
            "(or urdf: path)"
        )
    rows = doc.get("joints")
    if not isinstance(rows, list) or not rows:
        raise InputError(f"{source}: 'joints' must list one row per joint, e.g. "
                         "{theta_offset: 0, d: 89.159, a: 0, alpha: 90}")
    check_limit(MAX_JOINTS, len(rows), f"{source}: 'joints' lists {len(rows)} joints")
    allowed = _STD_ROW if conv == "standard_dh" else _MOD_ROW
    table = np.zeros((len(rows), 5))
    names: list[str] = []
    for j, row in enumerate(rows):
        where = f"{source}: joints[{j}]"
        if not isinstance(row, dict):
            raise InputError(f"{where}: each row is a mapping such as {{d: 0, a: 431.8}}")
        bad = set(row) - allowed - {"name"}
        if "name" in row:
            names.append(check_name(row["name"], "joint name", f"{where}.name",
                                    forbid=JOINT_NAME_FORBIDDEN))
        if bad:
            raise InputError(f"{where}: unknown key(s) {_keys(bad)} for {conv}; "
                             f"allowed: {sorted(allowed)}")
        for k, key in enumerate(("theta_offset", "d", "a", "alpha", "beta")):
            v = _num(row.get(key, 0), f"{where}.{key}")
            table[j, k] = v if key in ("d", "a") else math.radians(v)
    n = len(rows)
    signs = _signs(doc, n, source)
    limits = _limits(doc.get("joint_limits"), n, source)
    base = np.eye(4)
    if doc.get("base") is not None:
        b = doc["base"]
        if not isinstance(b, dict) or set(b) - {"xyz", "rpy"}:
            raise InputError(f"{source}: base must be {{xyz: [mm x3], rpy: [deg x3]}}")
        xyz = _vector(b.get("xyz", [0, 0, 0]), 3, f"{source}: base.xyz")
        rpy = np.radians(_vector(b.get("rpy", [0, 0, 0]), 3, f"{source}: base.rpy"))
        base = transform_from_xyz_rpy(xyz, rpy)
    if names and len(names) != n:
        raise InputError(f"{source}: name the joints of every row or of none "
                         f"({len(names)} of {n} rows have a name)")
    if len(set(names)) != len(names):
        raise InputError(f"{source}: joint names must be unique, got {names}")
    build = from_standard_dh if conv == "standard_dh" else from_modified_dh
    desc = build(name, table, tool, signs=signs, base=base, joint_limits=limits,
                 ball_radius=ball, source=source)
    meta: dict = {}
    if names:
        meta["joint_names"] = tuple(names)
    if doc.get("calibrated_span") is not None:
        meta["calibrated_span"] = _span(doc["calibrated_span"], n, source)
    if meta:
        desc = replace(desc, meta=meta)
    return desc


def _span(value: object, n: int, source: str) -> dict:
    """``calibrated_span: [[lo, hi], ...]`` (deg, one pair per joint): the joint readings a
    calibration saw (written by ``calibrate --export``)."""
    what = f"{source}: calibrated_span"
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"{what} must list one [min, max] pair (deg) per joint ({n})")
    lo, hi = [], []
    for k, pair in enumerate(value):
        if not isinstance(pair, list) or len(pair) != 2:
            raise InputError(f"{what}[{k}] must be a [min, max] pair in deg")
        a, b = _num(pair[0], f"{what}[{k}]"), _num(pair[1], f"{what}[{k}]")
        if a > b:
            raise InputError(f"{what}[{k}]: min {a:g} is above max {b:g}")
        lo.append(a)
        hi.append(b)
    return {"min_deg": lo, "max_deg": hi}


def load_description(spec: str | os.PathLike) -> RobotDescription:
    """Load a description: a built-in name (``'motoman_right'``, ``'ur5'``, ...) or a YAML path."""
    s = str(spec)
    if s in builtin_names() and not Path(s).exists():
        doc = builtin_doc(s)
        if not is_description_doc(doc):
            raise InputError(f"built-in '{s}' is an identification model, not a description; "
                             "load it with planecal.data.io.load_model")
        return description_from_dict(doc, f"<built-in {s}>")
    path = Path(s)
    if not path.exists():
        raise InputError(f"{s}: no such description file or built-in robot "
                         f"(built-ins: {', '.join(builtin_names())})")
    text = read_input_text(path, "a robot description (YAML)")
    return description_from_dict(parse_yaml_text(text, s)[1], s)
