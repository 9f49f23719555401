"""Touch planes in the robot's base frame: the ``--planes planes.yaml`` file and ``--plane``.

A planes file is a YAML list; each entry is one plane (mm)::

    - {label: table, z: 150}                                # the plane z = 150 mm
    - {label: wall, point: [800, 0, 400], normal: [1, 0, 0]}
    - {label: ramp, point: [600, 0, 200], normal: [1, 0, 1], region: [300, 200],
       center: [600, 100, 200]}

``x: V`` and ``y: V`` work like ``z: V``. ``region`` is the extent of the touch grid along
the plane (one value for a square or ``[along_u, along_v]``, mm); ``center`` a point the
touch grid is centred on (projected onto the plane). Both default to what the robot can
reach (``planecal.data.describesim``). The sign of the normal does not matter: the side the
probe comes from is the robot's side.

``--plane "table: z = 150"`` or ``--plane "wall: point 800,0,400 normal 1,0,0"`` gives one
plane on the command line (repeatable). Every problem is one ``InputError`` naming the file
and line.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.limits import finite_number, short_repr
from planecal.data.io import _parse_yaml, _read_text
from planecal.errors import InputError

FloatArray = npt.NDArray[np.float64]

_KEYS = frozenset({"label", "point", "normal", "x", "y", "z", "region", "center"})
_AXES = {"x": 0, "y": 1, "z": 2}
_LABEL = re.compile(r"[A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class PlaneDef:
    """One touch plane in the robot base frame.

    Attributes
    ----------
    label : str, the ``plane`` column value of its touches
    point : (3,) mm, a point of the plane
    normal : (3,) unit normal (sign arbitrary)
    region : (2,) mm or None, extent of the touch grid along the plane axes u, v
    center : (3,) mm or None, the grid centre (on the plane)
    """

    label: str
    point: FloatArray
    normal: FloatArray
    region: FloatArray | None = None
    center: FloatArray | None = None

    def axes(self) -> tuple[FloatArray, FloatArray]:
        """Two unit in-plane axes u, v (u = the base x axis projected, or y if x is normal)."""
        n = self.normal
        e = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = e - (e @ n) * n
        u /= np.linalg.norm(u)
        return u, np.cross(n, u)

    def distance(self, points: FloatArray) -> FloatArray:
        """(m,) signed distances (mm) of base-frame points along ``normal``."""
        return (np.atleast_2d(points) - self.point) @ self.normal

    def describe(self) -> str:
        p = ", ".join(f"{v:g}" for v in self.point)
        n = ", ".join(f"{v:.4g}" for v in self.normal)
        return f"'{self.label}': point ({p}) mm, normal ({n})"


MAX_PLANE_MM = 1e7
"""|coordinate| of a plane's point, normal, region or centre at most this (mm, 10 km)."""


def _vec(value: object, size: int, where: str, what: str) -> FloatArray:
    if isinstance(value, int | float) and not isinstance(value, bool) and size == 2:
        value = [value, value]
    if not isinstance(value, list | tuple) or len(value) != size:
        raise InputError(f"{where}: {what} must be a list of {size} numbers, got "
                         f"{short_repr(value)}")
    return np.array([finite_number(v, f"{where}: {what}", MAX_PLANE_MM, "mm") for v in value])


def plane_from_dict(entry: object, where: str, index: int) -> PlaneDef:
    """One plane entry (see the module docstring); ``where`` is 'file:line' for errors."""
    if not isinstance(entry, dict):
        raise InputError(f"{where}: plane {index + 1} must be a mapping such as "
                         "{label: table, z: 150}")
    unknown = sorted(short_repr(k) if not isinstance(k, str) else k for k in entry
                     if k not in _KEYS)
    if unknown:
        raise InputError(f"{where}: unknown key '{unknown[0]}' in plane {index + 1}; keys are "
                         "label, point, normal (or x/y/z: value), region, center")
    label = entry.get("label", f"plane{index + 1}")
    if isinstance(label, bool) or not (isinstance(label, str) or (isinstance(label, int)
                                                                  and abs(label) < 10**12)):
        raise InputError(f"{where}: plane {index + 1}: label must be a word such as table, got "
                         f"{short_repr(label)}")
    label = str(label)
    if not _LABEL.fullmatch(label):
        raise InputError(f"{where}: plane label {short_repr(label)} must be letters, digits, _ . - "
                         "(it goes into the CSV plane column)")
    axis = [k for k in _AXES if k in entry]
    if axis and ("point" in entry or "normal" in entry):
        raise InputError(f"{where}: plane '{label}': give either {axis[0]}: VALUE or point "
                         "and normal, not both")
    if len(axis) > 1:
        raise InputError(f"{where}: plane '{label}': give one of x, y, z, not {axis}")
    if axis:
        v = finite_number(entry[axis[0]], f"{where}: plane '{label}': {axis[0]}",
                          MAX_PLANE_MM, "mm")
        normal = np.zeros(3)
        normal[_AXES[axis[0]]] = 1.0
        point = normal * float(v)
    else:
        if "point" not in entry or "normal" not in entry:
            raise InputError(f"{where}: plane '{label}' needs point: [x, y, z] (mm) and "
                             "normal: [nx, ny, nz], or z: VALUE")
        point = _vec(entry["point"], 3, where, f"plane '{label}': point")
        normal = _vec(entry["normal"], 3, where, f"plane '{label}': normal")
        if np.linalg.norm(normal) < 1e-9:
            raise InputError(f"{where}: plane '{label}': the normal must not be zero")
        normal = normal / np.linalg.norm(normal)
    region = None
    if "region" in entry:
        region = _vec(entry["region"], 2, where, f"plane '{label}': region")
        if np.any(region <= 0):
            raise InputError(f"{where}: plane '{label}': region must be > 0 mm")
    center = None
    if "center" in entry:
        c = _vec(entry["center"], 3, where, f"plane '{label}': center")
        center = c - ((c - point) @ normal) * normal
    return PlaneDef(label=label, point=point, normal=normal, region=region, center=center)


def load_planes(path: str | os.PathLike) -> tuple[PlaneDef, ...]:
    """Read a planes YAML file (a list of planes)."""
    src = str(path)
    doc, lines = _parse_yaml(_read_text(path, "a planes YAML file"), src)
    if isinstance(doc, dict) and "planes" in doc and len(doc) == 1:
        doc, lines = doc["planes"], {k[1:]: v for k, v in lines.items() if k[:1] == ("planes",)}
    if not isinstance(doc, list) or not doc:
        raise InputError(f"{src}: expected a list of planes, e.g. '- {{label: table, z: 150}}'")
    planes = tuple(plane_from_dict(e, f"{src}:{lines.get((i,), 1)}", i)
                   for i, e in enumerate(doc))
    return _unique(planes, src)


_OPTION = re.compile(r"\s*([A-Za-z0-9_.-]+)\s*:\s*(.*)$")
_AXIS_EQ = re.compile(r"([xyz])\s*=\s*(\S+)\s*$")
_POINT_NORMAL = re.compile(r"point\s*=?\s*(\S+)\s+normal\s*=?\s*(\S+)\s*$")


def parse_plane_option(text: str) -> PlaneDef:
    """``"LABEL: z = 150"`` or ``"LABEL: point X,Y,Z normal NX,NY,NZ"`` (mm)."""
    where = f"--plane {text!r}"
    m = _OPTION.match(text)
    if not m:
        raise InputError(f"{where}: expected 'LABEL: z = 150' or 'LABEL: point X,Y,Z normal "
                         "NX,NY,NZ' (mm)")
    label, rest = m.group(1), m.group(2).strip()
    ax = _AXIS_EQ.fullmatch(rest)
    pn = _POINT_NORMAL.fullmatch(rest)
    try:
        if ax:
            entry: dict = {"label": label, ax.group(1): float(ax.group(2))}
        elif pn:
            entry = {"label": label, "point": [float(v) for v in pn.group(1).split(",")],
                     "normal": [float(v) for v in pn.group(2).split(",")]}
        else:
            raise ValueError
    except ValueError:
        raise InputError(f"{where}: expected 'LABEL: z = 150' or 'LABEL: point X,Y,Z normal "
                         "NX,NY,NZ' (mm)") from None
    return plane_from_dict(entry, where, 0)


def _unique(planes: tuple[PlaneDef, ...], where: str) -> tuple[PlaneDef, ...]:
    labels = [p.label for p in planes]
    dup = next((lab for lab in labels if labels.count(lab) > 1), None)
    if dup is not None:
        raise InputError(f"{where}: plane label '{dup}' appears twice")
    return planes


def planes_from_options(path: str | None, options: list[str] | None) -> tuple[PlaneDef, ...]:
    """The planes of ``--planes FILE`` and every ``--plane TEXT`` (file first)."""
    planes = list(load_planes(path)) if path else []
    planes += [parse_plane_option(t) for t in options or []]
    return _unique(tuple(planes), "--planes/--plane")
