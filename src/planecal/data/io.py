"""Files in and out: model YAML, touch CSV, result JSON. Validation and atomic writes.

Everything a user hands planecal is checked here, and every problem becomes one
``InputError`` line naming the file, the line and the fix. Inside the library the data are
trusted. Lengths are mm and angles degrees in every file; radians inside.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from planecal.core.model import CONVENTIONS, KINDS, Model, ModelError
from planecal.core.problem import Touches, to_display
from planecal.errors import InputError
from planecal.robot.builtin import builtin_names, builtin_text
from planecal.robot.describe import RobotDescription, is_description_doc
from planecal.robot.load import load_description

FloatArray = npt.NDArray[np.float64]

_ROW_KEYS = frozenset(KINDS) | {"convention"}
_MODEL_KEYS = frozenset({"name", "links", "joint_limits", "fixed", "frame"})


# ---------------------------------------------------------------------------------------
# atomic output
# ---------------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path``; rename it over ``path`` only on success.

    An interrupted or failing write leaves any earlier ``path`` untouched.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory; give a file name for the output")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror}") from err
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _mode_for(path))  # mkstemp makes 0600 files; keep the usual mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _mode_for(path: Path) -> int:
    """The permission bits of an existing ``path``, else 0666 minus the umask."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_open(path) as fh:
        fh.write(text)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` atomically (PNG figures, for example)."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_json(path: str | os.PathLike, data: dict) -> None:
    write_text(path, json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.floating | float):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def sha256_of(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def check_not_input(out: str | os.PathLike | None, inputs: list) -> None:
    """Refuse an output path that is one of the input files."""
    if out is None:
        return
    o = Path(out).resolve()
    for i in inputs:
        if i is not None and Path(i).exists() and Path(i).resolve() == o:
            raise InputError(f"{out}: this is an input file; choose another output path")


# ---------------------------------------------------------------------------------------
# model YAML
# ---------------------------------------------------------------------------------------
def _short(value: object, limit: int = 60) -> str:
    """repr of ``value`` cut to ``limit`` characters (safe for huge ints and lists)."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond Python's digit limit
        text = f"<{type(value).__name__} too large to show>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where}: expected a number, got {_short(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise InputError(f"{where}: {_short(value)} is too large") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: {_short(value)} is not a finite number")
    return v


def _radians_like(v: float) -> bool:
    """True for a degree value that is pi/2, pi or 3 pi/2 in radians (to 1e-4)."""
    return any(abs(abs(v) - k * math.pi / 2) < 1e-4 for k in (1, 2, 3))


def model_from_dict(doc: object, source: str, lines: dict[tuple, int] | None = None) -> Model:
    """Build a ``Model`` from a parsed YAML document (mm and degrees).

    ``lines`` (from the YAML parser) maps entry paths such as ``("links", 3, "d")`` to file
    lines, so that messages read ``file:line: links[3].d: ...``.
    """
    lines = lines or {}

    def at(*path) -> str:
        while path and path not in lines:
            path = path[:-1]
        return f"{source}:{lines[path]}" if path in lines else source

    if not isinstance(doc, dict):
        raise InputError(f"{at()}: a model file is a mapping with keys 'name' and 'links'")
    if "joints" in doc and "links" not in doc:
        raise InputError(
            f"{at('joints')}: this is a robot description (joints in the base frame), not an "
            "identification model with 'links' relative to the plane; convert it first "
            "(planecal.robot.convert.to_identification, given the plane's pose)"
        )
    unknown = sorted((k for k in doc if k not in _MODEL_KEYS), key=str)
    if unknown:
        raise InputError(
            f"{at(unknown[0])}: unknown key {_short(unknown[0])}; allowed: {sorted(_MODEL_KEYS)}"
        )
    links = doc.get("links")
    lim = doc.get("joint_limits")
    if not isinstance(links, list) or len(links) < 2:
        raise InputError(
            f"{at('links')}: 'links' must list row 0 (the base row) and one row per joint"
        )
    n = len(links) - 1
    if isinstance(lim, list) and len(lim) == n + 1:
        raise InputError(
            f"{at('links')}: 'links' has {n + 1} rows but joint_limits lists {n + 1} joints: "
            f"a row is missing (links needs row 0, the base row, then one row per joint)"
        )
    params = np.zeros((len(links), 5))
    conventions = []
    for j, row in enumerate(links):
        where = f"links[{j}]"
        if not isinstance(row, dict):
            raise InputError(
                f"{at('links', j)}: {where}: each row is a mapping such as {{d: 0, a: 431.8}}")
        bad = sorted((k for k in row if k not in _ROW_KEYS), key=str)
        if bad:
            raise InputError(f"{at('links', j, bad[0])}: {where}: unknown key {_short(bad[0])}; "
                             f"allowed: {sorted(_ROW_KEYS)}")
        conv = row.get("convention", "dh")
        if not isinstance(conv, str) or conv not in CONVENTIONS:
            raise InputError(f"{at('links', j, 'convention')}: {where}: convention "
                             f"{_short(conv)} is not one of {list(CONVENTIONS)}")
        conventions.append(conv)
        for k, kind in enumerate(KINDS):
            v = _number(row.get(kind, 0), f"{at('links', j, kind)}: {where}.{kind}")
            if kind not in ("d", "a") and _radians_like(v):
                raise InputError(
                    f"{at('links', j, kind)}: {where}.{kind} = {v:g} looks like radians "
                    f"({math.degrees(v):.4g} deg); model files give angles in degrees"
                )
            params[j, k] = v if kind in ("d", "a") else math.radians(v)
    limits = None
    if lim is not None:
        if not isinstance(lim, list) or len(lim) != n:
            raise InputError(
                f"{at('joint_limits')}: joint_limits must list {n} [low, high] pairs (deg), "
                f"one per joint"
            )
        limits = np.zeros((n, 2))
        for i, pair in enumerate(lim):
            if not isinstance(pair, list) or len(pair) != 2:
                raise InputError(
                    f"{at('joint_limits', i)}: joint_limits[{i}] must be [low, high] in deg")
            limits[i] = [_number(x, f"{at('joint_limits', i)}: joint_limits[{i}]")
                         for x in pair]
        if np.all(np.abs(limits) <= 2 * math.pi + 1e-6) and np.ptp(limits) > 0:
            raise InputError(
                f"{at('joint_limits')}: every joint limit is within +-{2 * math.pi:.2f}, "
                "which looks like radians; model files give joint_limits in degrees"
            )
        limits = np.radians(limits)
    fixed = doc.get("fixed", []) or []
    if not isinstance(fixed, list) or not all(isinstance(f, str) for f in fixed):
        raise InputError(
            f"{at('fixed')}: 'fixed' must be a list of parameter names such as [a2]")
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise InputError(f"{at('name')}: 'name' must be a string")
    try:
        return Model(name=name, params=params, conventions=tuple(conventions),
                     joint_limits=limits, fixed=tuple(fixed), meta={"source": source})
    except ModelError as err:
        raise InputError(f"{source}: {err}") from err


def load_yaml(path: str | os.PathLike) -> object:
    """Read a YAML file with the safe loader; errors name the line."""
    return _parse_yaml(_read_text(path), str(path))[0]


def _read_text(path: str | os.PathLike, what: str = "a text file") -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except IsADirectoryError as err:
        raise InputError(f"{path}: is a directory, not {what}") from err
    except OSError as err:
        raise InputError(f"{path}: cannot read: {err.strerror}") from err
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: not {what} (it is not UTF-8 text)") from err


def _parse_yaml(text: str, source: str) -> tuple[object, dict[tuple, int]]:
    """Safe-load ``text``; also return the 1-based line of every mapping/list entry.

    The line map is keyed by the path of the entry, e.g. ``("links", 3, "d")``.
    """
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        doc = yaml.safe_load(text)
    except yaml.reader.ReaderError as err:  # a control character or bad encoding
        line = text.count("\n", 0, max(err.position, 0)) + 1
        raise InputError(f"{source}:{line}: not valid YAML: character {err.character!r} is "
                         "not allowed") from err
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f"{mark.line + 1}:" if mark is not None else ""
        why = " ".join(str(getattr(err, "problem", None) or err).split())
        raise InputError(f"{source}:{at} not valid YAML: {why}") from err
    except (ValueError, TypeError, OverflowError) as err:  # e.g. a date such as 2001-13-45
        raise InputError(f"{source}: a value cannot be read: {err}") from err
    except RecursionError as err:
        raise InputError(f"{source}: the YAML is nested too deeply") from err
    lines: dict[tuple, int] = {}

    def walk(n, path: tuple) -> None:
        if n is None:
            return
        lines.setdefault(path, n.start_mark.line + 1)
        if isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                key = k.value if isinstance(k, yaml.ScalarNode) else None
                lines[path + (key,)] = k.start_mark.line + 1
                walk(v, path + (key,))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                walk(v, path + (i,))

    walk(node, ())
    return doc, lines


def load_model(spec: str | os.PathLike) -> Model:
    """Load a model: a built-in name (``'puma560'``) or a YAML path."""
    s = str(spec)
    if s in builtin_names() and not Path(s).exists():
        return model_from_dict(yaml.safe_load(builtin_text(s)), f"<built-in {s}>")
    if not Path(s).is_file():
        raise InputError(
            f"{s}: no such model file or built-in robot (built-ins: {', '.join(builtin_names())})"
        )
    doc, lines = _parse_yaml(_read_text(s), s)
    return model_from_dict(doc, s, lines)


def model_to_dict(model: Model) -> dict:
    """The YAML document of a model, mm and degrees (the format ``load_model`` reads)."""
    links = []
    for j in range(model.n_joints + 1):
        row: dict = {}
        for k, kind in enumerate(KINDS):
            if model.conventions[j] == "dh" and kind == "beta":
                continue
            if model.conventions[j] == "hayati" and kind == "d":
                continue
            row[kind] = round(to_display(f"{kind}{j}", model.params[j, k]), 12)
        if model.conventions[j] != "dh":
            row["convention"] = model.conventions[j]
        links.append(row)
    doc: dict = {"name": model.name, "links": links}
    if model.joint_limits is not None:
        doc["joint_limits"] = [[round(math.degrees(v), 9) for v in p] for p in model.joint_limits]
    if model.fixed:
        doc["fixed"] = list(model.fixed)
    return doc


def dump_model(model: Model) -> str:
    doc = model_to_dict(model)
    lines = [f"name: {json.dumps(doc['name'])}", "links:"]
    for row in doc["links"]:
        inner = ", ".join(f"{k}: {v}" for k, v in row.items())
        lines.append(f"  - {{{inner}}}")
    if "joint_limits" in doc:
        lines.append(f"joint_limits: {json.dumps(doc['joint_limits'])}")
    if "fixed" in doc:
        lines.append(f"fixed: {json.dumps(doc['fixed'])}")
    return "\n".join(lines) + "\n"


def save_model(path: str | os.PathLike, model: Model, header: str = "") -> None:
    text = "".join(f"# {h}\n" for h in header.splitlines()) + dump_model(model)
    write_text(path, text)


# ---------------------------------------------------------------------------------------
# touch CSV
# ---------------------------------------------------------------------------------------
_OPTIONAL = ("plane", "pose", "x", "y", "z")
_QCOL = re.compile(r"q[1-9][0-9]{0,2}")


def read_touches(path: str | os.PathLike, n_joints: int | None = None) -> Touches:
    """Read a touch CSV: header ``q1,...,qn`` (deg), optional ``plane``, ``pose``, ``x,y,z``.

    Lines starting with ``#`` are comments. Every problem is one ``InputError`` naming the
    file, line and column.
    """
    src = str(path)
    raw = _read_text(path, "a touch CSV (a text file with a q1,...,qn header)")
    if raw.startswith("\ufeff"):  # a byte-order mark from a spreadsheet
        raw = raw[1:]
    rows = [(i + 1, ln) for i, ln in enumerate(raw.replace("\r\n", "\n").split("\n"))
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise InputError(
            f"{src}: the file is empty; expected a header q1,...,qn and one row per touch")
    hline, header = rows[0]
    cols = [c.strip() for c in header.split(",")]
    qcols = [c for c in cols if _QCOL.fullmatch(c)]
    unknown = [c for c in cols if c not in qcols and c not in _OPTIONAL]
    if unknown:
        raise InputError(
            f"{src}:{hline}: unknown column '{unknown[0]}'; columns are q1..qn and optionally "
            "plane, pose, x, y, z"
        )
    if len(set(cols)) != len(cols):
        dup = next(c for c in cols if cols.count(c) > 1)
        raise InputError(f"{src}:{hline}: column '{dup}' appears twice")
    if not qcols:
        raise InputError(f"{src}:{hline}: no joint columns; the header must name q1,...,qn")
    nq = len(qcols)
    expected = [f"q{i}" for i in range(1, nq + 1)]
    if sorted(qcols, key=lambda c: int(c[1:])) != expected:
        missing = sorted(set(expected) - set(qcols), key=lambda c: int(c[1:]))
        raise InputError(f"{src}:{hline}: joint columns must be q1..q{nq}; missing {missing[0]}")
    if n_joints is not None and nq != n_joints:
        raise InputError(
            f"{src}:{hline}: {nq} joint columns (q1..q{nq}) but the model has {n_joints} joints"
        )
    xyz = [c in cols for c in ("x", "y", "z")]
    if any(xyz) and not all(xyz):
        raise InputError(f"{src}:{hline}: a measured point needs all three columns x, y, z")
    if len(rows) == 1:
        raise InputError(f"{src}: the file has a header but no touches")
    theta = np.zeros((len(rows) - 1, nq))
    points = np.zeros((len(rows) - 1, 3)) if all(xyz) else None
    plane: list[str] = []
    pose: list[str] = []
    lines: list[int] = []
    qidx = [cols.index(f"q{i}") for i in range(1, nq + 1)]
    for r, (lineno, text) in enumerate(rows[1:]):
        cells = [c.strip() for c in text.split(",")]
        if len(cells) != len(cols):
            raise InputError(
                f"{src}:{lineno}: {len(cells)} values but the header has {len(cols)} columns"
            )
        for i, ci in enumerate(qidx):
            theta[r, i] = _cell(cells[ci], src, lineno, ci, cols[ci])
        if points is not None:
            for k, c in enumerate(("x", "y", "z")):
                points[r, k] = _cell(cells[cols.index(c)], src, lineno, cols.index(c), c)
        if "plane" in cols:
            plane.append(cells[cols.index("plane")])
        if "pose" in cols:
            pose.append(cells[cols.index("pose")])
        lines.append(lineno)
    return Touches(
        theta=np.radians(theta),
        plane=tuple(plane) if "plane" in cols else None,
        pose=tuple(pose) if "pose" in cols else None,
        points=points,
        lines=tuple(lines),
        source=src,
    )


def _cell(text: str, src: str, line: int, index: int, col: str) -> float:
    """One numeric cell; ``index`` is the 0-based column number (messages count from 1)."""
    where = f"{src}:{line}: column {index + 1} ({col})"
    if not text:
        raise InputError(f"{where}: the value is missing")
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{where}: {text[:40]!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: {text[:40]!r} is not a finite number (NaN and inf are "
                         "not allowed)")
    return v


def touches_to_csv(touches: Touches, comments: tuple[str, ...] = ()) -> str:
    """CSV text of touches: joint readings in degrees, 10 decimals."""
    n = touches.theta.shape[1]
    cols: list[str] = []
    if touches.pose is not None:
        cols.append("pose")
    if touches.plane is not None:
        cols.append("plane")
    cols += [f"q{i}" for i in range(1, n + 1)]
    if touches.points is not None:
        cols += ["x", "y", "z"]
    out = [f"# {c}" for c in comments]
    out.append(",".join(cols))
    deg = np.degrees(touches.theta)
    for r in range(touches.count):
        cells: list[str] = []
        if touches.pose is not None:
            cells.append(str(touches.pose[r]))
        if touches.plane is not None:
            cells.append(str(touches.plane[r]))
        cells += [f"{v:.10f}" for v in deg[r]]
        if touches.points is not None:
            cells += [f"{v:.6f}" for v in touches.points[r]]
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def write_touches(path: str | os.PathLike, touches: Touches,
                  comments: tuple[str, ...] = ()) -> None:
    write_text(path, touches_to_csv(touches, comments))


# ---------------------------------------------------------------------------------------
# several touch files, and a robot by name or file
# ---------------------------------------------------------------------------------------
def merge_touches(parts: list[Touches]) -> Touches:
    """Concatenate touch files (in order). Plane labels are kept; a file without a ``plane``
    column is labelled by its file name stem."""
    if not parts:
        raise InputError("no touch files given")
    if len(parts) == 1:
        return parts[0]
    n = {t.theta.shape[1] for t in parts}
    if len(n) > 1:
        raise InputError("the touch files have different numbers of joints: "
                         + ", ".join(f"{t.source} ({t.theta.shape[1]})" for t in parts))
    if len({t.points is None for t in parts}) > 1:
        raise InputError("some touch files have x,y,z columns and some do not: "
                         + ", ".join(t.source for t in parts))
    planes: list[str] = []
    for t in parts:
        planes += list(t.plane) if t.plane is not None else [Path(t.source).stem] * t.count
    return Touches(
        theta=np.vstack([t.theta for t in parts]), plane=tuple(planes),
        pose=None,
        points=None if parts[0].points is None
        else np.vstack([t.points for t in parts if t.points is not None]),
        lines=tuple(ln for t in parts for ln in (t.lines or (0,) * t.count)),
        source="+".join(t.source for t in parts))


def split_list(items: str | list[str] | tuple[str, ...] | None) -> list[str]:
    """Comma-separated and/or repeated values as one list (blanks dropped)."""
    if items is None:
        return []
    seq = [items] if isinstance(items, str) else list(items)
    return [p.strip() for item in seq for p in str(item).split(",") if p.strip()]


def read_touch_files(spec: str | list[str] | tuple[str, ...], n_joints: int | None
                     ) -> tuple[Touches, list[str]]:
    """One or several touch CSV files (comma-separated and/or a list), merged in order.

    Returns the merged touches and the file paths.
    """
    paths = split_list(spec)
    if not paths:
        raise InputError("no touch file given")
    return merge_touches([read_touches(p, n_joints) for p in paths]), paths


def load_robot(spec: str | os.PathLike) -> Model | RobotDescription:
    """A built-in name or a YAML file: an identification ``Model`` (rows relative to the
    plane) or a ``RobotDescription`` (DH/URDF in its base frame)."""
    s = str(spec)
    if s in builtin_names() and not Path(s).exists():
        doc = yaml.safe_load(builtin_text(s))
    elif Path(s).is_file() and s.endswith((".yaml", ".yml")):
        doc = load_yaml(s)
    else:
        doc = None
    if is_description_doc(doc):
        return load_description(s)
    return load_model(s)
