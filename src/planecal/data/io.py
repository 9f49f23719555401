"""Files in and out: model YAML, touch CSV, result JSON. Validation and atomic writes.

Everything a user hands planecal is checked here, and every problem becomes one
``InputError`` line naming the file, the line and the fix. Inside the library the data are
trusted. Lengths are mm and angles degrees in every file; radians inside.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import io
import json
import math
import os
import re
import signal
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from planecal.core.limits import (
    MAX_JOINTS,
    check_limit,
    check_touch_count,
    finite_number,
    parse_yaml_text,
    read_input_text,
    short_repr,
)
from planecal.core.model import CONVENTIONS, KINDS, Model, ModelError
from planecal.core.names import check_name, one_line, yaml_quoted
from planecal.core.problem import Touches, label_codes, to_display
from planecal.errors import InputError
from planecal.robot.builtin import builtin_doc, builtin_names
from planecal.robot.describe import RobotDescription, is_description_doc, referenced_files
from planecal.robot.load import description_from_dict

FloatArray = npt.NDArray[np.float64]

_ROW_KEYS = frozenset(KINDS) | {"convention"}
_MODEL_KEYS = frozenset({"name", "links", "joint_limits", "fixed", "frame"})


# ---------------------------------------------------------------------------------------
# atomic output
# ---------------------------------------------------------------------------------------
TMP_MARK = ".planecal-tmp-"
"""Temporary outputs are named ``.NAME.planecal-tmp-PID-XXXX`` beside ``NAME``."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. EPERM: someone else's live process
        return True
    return True


def clean_stale_temps(path: str | os.PathLike) -> list[Path]:
    """Remove temporary files of ``path`` left by killed runs (their process is gone).

    A SIGKILL cannot be caught, so a killed write leaves ``.NAME.planecal-tmp-PID-XXXX``
    behind; the next write of ``NAME`` removes it. Temp files of a live process are kept.
    """
    path = Path(path)
    removed: list[Path] = []
    try:
        entries = list(path.parent.glob(f".{glob_escape(path.name)}{TMP_MARK}*"))
    except OSError:
        return removed
    for tmp in entries:
        m = re.fullmatch(re.escape(f".{path.name}{TMP_MARK}") + r"(\d+)-.*", tmp.name)
        if m and not _pid_alive(int(m.group(1))):
            with contextlib.suppress(OSError):
                tmp.unlink()
                removed.append(tmp)
    return removed


def glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path``; rename it over ``path`` only on success.

    An interrupted or failing write leaves any earlier ``path`` untouched (old and whole or
    new and whole; two runs writing the same path leave one of the two whole files). A
    read-only existing ``path`` is refused, not replaced. Write errors (disk full, read-only
    folder) are one ``InputError`` line. Inside ``output_set()`` the rename waits for the
    end of the set (all outputs or none).
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory; give a file name for the output")
    if path.exists() and (not os.access(path, os.W_OK) or not path.stat().st_mode & 0o222):
        raise InputError(f"{path}: the existing output file is read-only; make it writable "
                         "or choose another output path")
    outputs = _OUTPUT_SET.get()
    tmp: str | None = None
    try:
        try:
            made = [d for d in (path.parent, *path.parent.parents) if not d.exists()]
            path.parent.mkdir(parents=True, exist_ok=True)
            if outputs is not None:
                outputs.made_dirs += reversed(made)
            clean_stale_temps(path)
            # Ctrl-C or SIGTERM between the file's creation and the name's assignment would
            # leave the file behind: the signals wait until ``tmp`` is set
            with _signals_deferred():
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TMP_MARK}{os.getpid()}-",
                                           dir=path.parent)
        except OSError as err:
            raise InputError(f"{path}: cannot write: {err.strerror}; check that the folder "
                             "exists and is writable") from err
        try:
            with os.fdopen(fd, mode) as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, _mode_for(path))  # mkstemp makes 0600 files; keep the usual mode
            if outputs is not None:
                outputs.staged.append((Path(tmp), path))
                tmp = None  # the set renames it (or removes it)
            else:
                os.replace(tmp, path)
        except OSError as err:
            raise InputError(f"{path}: cannot write: {err.strerror or err}; the earlier file "
                             "(if any) is unchanged; free space or choose another folder"
                             ) from err
    finally:
        if tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


# ---------------------------------------------------------------------------------------
# output sets: every output of a run, or none
# ---------------------------------------------------------------------------------------
@dataclass
class OutputSet:
    """The outputs of one run, written to temporary files and renamed together at its end
    (``output_set``). ``staged``: (temporary file, target) in the order written, where
    (None, target) removes an earlier target; ``made_dirs``: the folders the writes
    created, outermost first."""

    staged: list[tuple[Path | None, Path]] = field(default_factory=list)
    made_dirs: list[Path] = field(default_factory=list)

    def commit(self) -> None:
        """Rename every staged file over its target, in the order written (SIGINT and
        SIGTERM wait until the last rename)."""
        done: list[Path] = []
        with _signals_deferred():
            for k, (tmp, target) in enumerate(self.staged):
                try:
                    if tmp is None:
                        with contextlib.suppress(FileNotFoundError):
                            target.unlink()
                    else:
                        os.replace(tmp, target)
                except OSError as err:
                    for t, _ in self.staged[k:]:
                        if t is not None:
                            with contextlib.suppress(OSError):
                                t.unlink()
                    written = ", ".join(map(str, done)) or "none"
                    raise InputError(f"{target}: cannot write: {err.strerror or err}; of "
                                     f"this run's outputs, written: {written}; the others "
                                     "are unchanged") from err
                if tmp is not None:
                    done.append(target)
        self.staged.clear()

    def discard(self) -> None:
        """Remove every staged temporary file and the folders the writes created (if still
        empty): no output of the run is left, every earlier file is unchanged."""
        for tmp, _ in self.staged:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    tmp.unlink()
        self.staged.clear()
        for d in reversed(self.made_dirs):
            with contextlib.suppress(OSError):
                d.rmdir()
        self.made_dirs.clear()


_OUTPUT_SET: contextvars.ContextVar[OutputSet | None] = contextvars.ContextVar(
    "planecal_output_set", default=None)


@contextlib.contextmanager
def output_set() -> Iterator[OutputSet]:
    """All outputs or none: every file written inside the block (``atomic_open`` and the
    ``write_*`` functions, ``save_model``, the report, the exports) stays in a temporary
    file beside its target until the block ends; then they are renamed over their targets
    together, in the order written. If the block raises (an ``InputError`` after some
    outputs were written, Ctrl-C, a full disk), none is: the temporary files and the
    folders the writes created are removed, and every earlier file is unchanged.

    ``planecal.cli.main`` runs every command inside one set. A set inside a set joins it.
    Only SIGKILL or a crash during the renames themselves (microseconds) can leave a part
    of a set: each file is then still old-and-whole or new-and-whole, and the order of the
    writes decides which (the HTML report writes report.html last, after removing the old
    one). A file written inside the block is not readable at its target until the end.
    """
    outer = _OUTPUT_SET.get()
    if outer is not None:
        yield outer
        return
    outputs = OutputSet()
    token = _OUTPUT_SET.set(outputs)
    try:
        yield outputs
    except BaseException:
        _OUTPUT_SET.reset(token)
        outputs.discard()
        raise
    _OUTPUT_SET.reset(token)
    outputs.commit()


def read_output(path: str | os.PathLike) -> bytes | None:
    """The bytes of an output of this run: inside an ``output_set`` the staged file written
    last for ``path`` (its target is not written until the set ends), else the file at
    ``path``; None when neither exists (or the output was removed in this set)."""
    target = Path(path)
    outputs = _OUTPUT_SET.get()
    if outputs is not None:
        for tmp, staged in reversed(outputs.staged):
            if staged.absolute() == target.absolute():
                return None if tmp is None else tmp.read_bytes()
    return target.read_bytes() if target.is_file() else None


def remove_output(path: str | os.PathLike) -> None:
    """Remove an earlier output file (e.g. an old report.html that new figures would
    contradict); inside ``output_set()`` at its end, in order with the writes."""
    path = Path(path)
    outputs = _OUTPUT_SET.get()
    if outputs is not None:
        outputs.staged.append((None, path))
        return
    try:
        path.unlink()
    except FileNotFoundError:
        pass
    except OSError as err:
        raise InputError(f"{path}: cannot remove the earlier output: {err.strerror}") from err


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM held back (delivered on exit) in this thread, where supported."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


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
    """Write ``data`` as JSON atomically (``json_text``)."""
    write_text(path, json_text(data))


def json_text(data: object) -> str:
    """JSON of ``data``: objects indented by 2, a list that holds no object on one line;
    numpy values as numbers, NaN and inf as null. Lists of plain numbers are encoded by the
    json module's C encoder in one call (a 1e5-long list in milliseconds, where the indenting
    encoder walks it in Python)."""
    return "".join(_json_parts(data, "")) + "\n"


def _json_parts(obj: object, pad: str) -> Iterator[str]:
    if isinstance(obj, dict):
        if not obj:
            yield "{}"
            return
        inner = pad + "  "
        yield "{\n"
        for i, (k, v) in enumerate(obj.items()):
            yield f"{inner}{json.dumps(str(k))}: "
            yield from _json_parts(v, inner)
            yield ",\n" if i < len(obj) - 1 else "\n"
        yield pad + "}"
        return
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, list | tuple):
        if not any(isinstance(v, dict) for v in obj):
            try:  # plain numbers, strings, None and lists of them: one C-encoder call
                yield json.dumps(obj, allow_nan=False)
            except (TypeError, ValueError):  # a numpy value or a non-finite number inside
                yield json.dumps(_jsonable(obj), allow_nan=False)
            return
        inner = pad + "  "
        yield "[\n"
        for i, v in enumerate(obj):
            yield inner
            yield from _json_parts(v, inner)
            yield ",\n" if i < len(obj) - 1 else "\n"
        yield pad + "]"
        return
    yield json.dumps(_jsonable(obj), allow_nan=False)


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


TABLE_ROWS_PER_CHUNK = 100_000


def write_table(path: str | os.PathLike, columns: dict[str, npt.NDArray]) -> None:
    """Write equal-length columns atomically: ``.npy`` as one structured array (numeric
    columns float64 or int64, text columns fixed-width unicode; ``np.load`` reads it without
    pickle), any other name as CSV with a header (floats with 9 significant digits, NaN as an
    empty cell). Written in chunks of ``TABLE_ROWS_PER_CHUNK`` rows."""
    names = list(columns)
    cols = [np.asarray(columns[k]) for k in names]
    m = len(cols[0]) if cols else 0
    if str(path).endswith(".npy"):
        fields: list[tuple[str, object]] = []
        for k, c in zip(names, cols, strict=True):
            if c.dtype.kind in "fiub":
                fields.append((k, c.dtype if c.dtype.kind == "f" else np.int64))
            else:
                fields.append((k, f"U{max(1, max((len(str(v)) for v in c), default=1))}"))
        table = np.empty(m, dtype=fields)
        for k, c in zip(names, cols, strict=True):
            table[k] = c
        buf = io.BytesIO()
        np.save(buf, table, allow_pickle=False)
        write_bytes(path, buf.getvalue())
        return
    kinds = ["f" if c.dtype.kind == "f" else "s" for c in cols]
    with atomic_open(path) as fh:
        fh.write(",".join(names) + "\n")
        for a in range(0, m, TABLE_ROWS_PER_CHUNK):
            b = min(m, a + TABLE_ROWS_PER_CHUNK)
            parts = []
            for c, kind in zip(cols, kinds, strict=True):
                seg = c[a:b]
                if kind == "f":
                    txt = np.char.mod("%.9g", seg).astype(object)
                    txt[~np.isfinite(seg)] = ""
                    parts.append(txt)
                else:
                    parts.append(seg.astype(str).astype(object))
            rows = [",".join(r) for r in zip(*parts, strict=True)]
            fh.write("\n".join(rows) + "\n")


def sha256_of(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def _identity(p: Path) -> tuple[Path, tuple[int, int] | None]:
    """Resolved path (symlinks, ``..``) and (st_dev, st_ino) if the file exists."""
    r = p.expanduser().resolve()
    try:
        st = r.stat()
        return r, (st.st_dev, st.st_ino)
    except OSError:
        return r, None


def input_files(inputs) -> list[Path]:
    """The files behind input options: each given path, plus the files a robot
    description refers to (its ``urdf:``). Built-in names and missing paths are skipped."""
    out: list[Path] = []
    for i in inputs:
        if i is None:
            continue
        for part in ([i] if isinstance(i, str | os.PathLike) else list(i)):
            p = Path(part)
            if not p.is_file():
                continue
            out.append(p)
            if p.suffix in (".yaml", ".yml"):
                out.extend(referenced_files(p))
    return out


def check_outputs(outputs, inputs, *, folder_names: tuple[str, ...] = ()) -> None:
    """Refuse any output that would write an input file. The one check every command uses.

    Parameters
    ----------
    outputs : iterable of (option, path) or paths (None entries are skipped). A path is a
        file the command writes, or a folder when ``folder_names`` lists the files it
        writes into it.
    inputs : iterable of paths or lists of paths (None skipped): every input option.
    folder_names : the names written inside each folder output.

    Paths are compared resolved (symlinks, ``..``) and by (st_dev, st_ino), so hard links
    count too. Two outputs naming the same file are refused as well.
    """
    ins: dict[object, Path] = {}
    for p in input_files(inputs):
        r, ident = _identity(p)
        ins[r] = p
        if ident is not None:
            ins[ident] = p
    seen: dict = {}
    for item in outputs:
        option, out = item if isinstance(item, tuple) else (None, item)
        if out is None:
            continue
        targets = [Path(out)]
        if folder_names:
            targets = [Path(out) / nm for nm in folder_names]
        for t in targets:
            r, ident = _identity(t)
            label = f"{option} {t}" if option else str(t)
            for key in (r, ident):
                if key is not None and key in ins:
                    raise InputError(f"{label}: this is an input file "
                                     f"({ins[key]}); choose another output path")
            for key in (r, ident):
                if key is not None and key in seen and seen[key] != option:
                    raise InputError(f"{seen[key] or 'an output'} and {option or 'another'} "
                                     f"both name {t}; give each output its own path")
            seen[r] = option
            if ident is not None:
                seen[ident] = option
            check_writable(t, label)


def check_writable(path: str | os.PathLike, label: str | None = None) -> None:
    """Refuse, before any work, an output whose folder cannot be written: the nearest
    existing folder of ``path`` must be a folder this user may write (the folders below it
    are created by the write)."""
    p = Path(path)
    label = label or str(p)
    d = p.parent
    while not d.exists() and d != d.parent:
        d = d.parent
    if not d.is_dir():
        raise InputError(f"{label}: cannot write: {d} is a file, not a folder; choose another "
                         "output path")
    if not os.access(d, os.W_OK | os.X_OK):
        raise InputError(f"{label}: cannot write: the folder {d} is read-only for you; "
                         "choose another output path")


def check_not_input(out: str | os.PathLike | None, inputs: list) -> None:
    """Refuse an output path that is one of the input files (``check_outputs`` for one)."""
    check_outputs([out], inputs)


# ---------------------------------------------------------------------------------------
# model YAML
# ---------------------------------------------------------------------------------------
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
            f"{at(unknown[0])}: unknown key {short_repr(unknown[0])}; "
            f"allowed: {sorted(_MODEL_KEYS)}"
        )
    links = doc.get("links")
    lim = doc.get("joint_limits")
    if not isinstance(links, list) or len(links) < 2:
        raise InputError(
            f"{at('links')}: 'links' must list row 0 (the base row) and one row per joint"
        )
    n = len(links) - 1
    check_limit(MAX_JOINTS, n, f"{at('links')}: 'links' lists {n} joints")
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
            raise InputError(f"{at('links', j, bad[0])}: {where}: unknown key "
                             f"{short_repr(bad[0])}; allowed: {sorted(_ROW_KEYS)}")
        conv = row.get("convention", "dh")
        if not isinstance(conv, str) or conv not in CONVENTIONS:
            raise InputError(f"{at('links', j, 'convention')}: {where}: convention "
                             f"{short_repr(conv)} is not one of {list(CONVENTIONS)}")
        conventions.append(conv)
        for k, kind in enumerate(KINDS):
            v = finite_number(row.get(kind, 0), f"{at('links', j, kind)}: {where}.{kind}")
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
            limits[i] = [finite_number(x, f"{at('joint_limits', i)}: joint_limits[{i}]")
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
    name = doc.get("name", one_line(Path(source).stem))
    if not isinstance(name, str):
        raise InputError(f"{at('name')}: 'name' must be a string")
    name = check_name(name, "robot name", at("name"))
    try:
        return Model(name=name, params=params, conventions=tuple(conventions),
                     joint_limits=limits, fixed=tuple(fixed), meta={"source": source})
    except ModelError as err:
        raise InputError(f"{source}: {err}") from err


def load_yaml(path: str | os.PathLike) -> object:
    """Read a YAML file with the safe loader; errors name the line."""
    return _parse_yaml(_read_text(path), str(path))[0]


def _read_text(path: str | os.PathLike, what: str = "a text file") -> str:
    """Text of a regular input file, bounded in size; never blocks on a FIFO."""
    return read_input_text(path, what)


def _parse_yaml(text: str, source: str) -> tuple[object, dict[tuple, int]]:
    """Safe-load ``text``; also return the 1-based line of every mapping/list entry.

    The line map is keyed by the path of the entry, e.g. ``("links", 3, "d")``.
    """
    node, doc = parse_yaml_text(text, source)
    lines: dict[tuple, int] = {}
    seen: set[int] = set()

    def walk(n, path: tuple) -> None:
        # An alias is the same node object again: map it once, never expand it (a
        # recursive alias or a "billion laughs" would otherwise recurse or blow up).
        if n is None or id(n) in seen or len(seen) > _MAX_YAML_NODES:
            return
        seen.add(id(n))
        lines.setdefault(path, n.start_mark.line + 1)
        if isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                key = k.value if isinstance(k, yaml.ScalarNode) else None
                lines[path + (key,)] = k.start_mark.line + 1
                walk(v, path + (key,))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                walk(v, path + (i,))

    try:
        walk(node, ())
    except RecursionError as err:
        raise InputError(f"{source}: the YAML is nested too deeply") from err
    return doc, lines


_MAX_YAML_NODES = 1_000_000


def load_model(spec: str | os.PathLike) -> Model:
    """Load a model: a built-in name (``'puma560'``) or a YAML path."""
    s = str(spec)
    if s in builtin_names() and not Path(s).exists():
        return model_from_dict(builtin_doc(s), f"<built-in {s}>")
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
    lines = [f"name: {yaml_quoted(doc['name'])}", "links:"]
    for row in doc["links"]:
        inner = ", ".join(f"{k}: {v}" for k, v in row.items())
        lines.append(f"  - {{{inner}}}")
    if "joint_limits" in doc:
        lines.append(f"joint_limits: {json.dumps(doc['joint_limits'])}")
    if "fixed" in doc:
        lines.append(f"fixed: {json.dumps(doc['fixed'])}")
    return "\n".join(lines) + "\n"


def save_model(path: str | os.PathLike, model: Model, header: str = "") -> None:
    text = "".join(f"# {one_line(h)}\n" for h in header.splitlines()) + dump_model(model)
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
    if "\r" in raw:
        raw = raw.replace("\r\n", "\n")
    fast = _read_touches_fast(raw, src, n_joints)
    if fast is not None:
        return fast
    rows = [(i + 1, ln) for i, ln in enumerate(raw.split("\n"))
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
    check_touch_count(len(rows) - 1, f"{src}: {len(rows) - 1} touches", points=all(xyz))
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
            theta[r, i] = _cell(cells[ci], src, lineno, ci, cols[ci], MAX_READING_DEG, "deg")
        if points is not None:
            for k, c in enumerate(("x", "y", "z")):
                points[r, k] = _cell(cells[cols.index(c)], src, lineno, cols.index(c), c,
                                     MAX_POINT_MM, "mm")
        for col, names in (("plane", plane), ("pose", pose)):
            if col in cols:
                cell = cells[cols.index(col)]
                if one_line(cell) != cell:
                    raise InputError(f"{src}:{lineno}: column {cols.index(col) + 1} ({col}): "
                                     f"{short_repr(cell)} holds a control character; use "
                                     "printable characters")
                names.append(cell)
        lines.append(lineno)
    return Touches(
        theta=np.radians(theta),
        plane=tuple(plane) if "plane" in cols else None,
        pose=tuple(pose) if "pose" in cols else None,
        points=points,
        lines=tuple(lines),
        source=src,
    )


FAST_LABEL_CHARS = 256
"""Field width bound of plane and pose labels on the fast CSV path (longer: the exact path)."""


def _header_of(raw: str) -> tuple[int, str, int]:
    """(1-based line, text, offset of the next line) of the first line that is neither blank
    nor a comment, or (0, '', len(raw)) when there is none."""
    pos, line = 0, 1
    while pos < len(raw):
        end = raw.find("\n", pos)
        end = len(raw) if end < 0 else end
        text = raw[pos:end]
        if text.strip() and not text.lstrip().startswith("#"):
            return line, text, end + 1
        pos, line = end + 1, line + 1
    return 0, "", len(raw)


def _read_touches_fast(raw: str, src: str, n_joints: int | None) -> Touches | None:
    """``read_touches`` of a well-formed file by a C parser, or None: pyarrow's for bodies
    of ``ARROW_BYTES`` or more when it is installed, else numpy's (``np.loadtxt``).

    Taken only when every row after the header is a data row (no comment, no blank line, so
    that row k is line header + k) and every check of the exact path passes: the same
    header rules, the same cell count per row, every number finite and within its bound,
    labels of at most ``FAST_LABEL_CHARS`` characters. Anything else returns None and the
    exact row-by-row path reads the file and names the line of the first problem. Both
    parse numbers to the nearest double, so both give the same values.
    """
    hline, header, start = _header_of(raw)
    # the body is raw[start:], looked at in place (a copy is 1 byte per character)
    if (not hline or _NON_BLANK.search(raw, start) is None or raw.find("#", start) >= 0
            or raw.find("\n\n", start) >= 0 or raw.startswith("\n", start)):
        return None
    cols = [c.strip() for c in header.split(",")]
    qcols = [c for c in cols if _QCOL.fullmatch(c)]
    nq = len(qcols)
    if (len(set(cols)) != len(cols) or any(c not in qcols and c not in _OPTIONAL for c in cols)
            or sorted(qcols, key=lambda c: int(c[1:])) != [f"q{i}" for i in range(1, nq + 1)]
            or not nq or (n_joints is not None and nq != n_joints)
            or len({"x", "y", "z"} & set(cols)) not in (0, 3)):
        return None  # the exact path says what is wrong with the header
    count = raw.count("\n", start) + (0 if raw.endswith("\n") else 1)
    labels = [c for c in cols if c in ("plane", "pose")]
    table = (_parse_arrow(raw, start, cols, labels) if len(raw) - start >= ARROW_BYTES
             else None)
    if table is None:
        table = _parse_loadtxt(raw[start:], cols, labels)
    if table is None or table.rows != count:
        return None
    check_touch_count(count, f"{src}: {count} touches", points="x" in cols)
    theta = np.column_stack([table.numbers[f"q{i}"] for i in range(1, nq + 1)])
    if not np.all(np.isfinite(theta)) or np.max(np.abs(theta)) > MAX_READING_DEG:
        return None
    points = None
    if "x" in cols:
        points = np.column_stack([table.numbers[c] for c in ("x", "y", "z")])
        if not np.all(np.isfinite(points)) or np.max(np.abs(points)) > MAX_POINT_MM:
            return None
    text: dict[str, tuple[str, ...]] = {}
    for c in labels:
        unique, index = table.labels[c]
        clean = [v.strip() for v in unique]
        if any(one_line(v) != v for v in clean):  # a control character: the exact path
            return None  # names its line
        text[c] = tuple(np.array(clean, dtype=object)[index].tolist())
    return Touches(theta=np.radians(theta), plane=text.get("plane"), pose=text.get("pose"),
                   points=points, lines=tuple(range(hline + 1, hline + 1 + count)),
                   source=src)


ARROW_BYTES = 2_000_000
"""Touch CSV bodies of at least this many characters (about 25,000 rows) are parsed by
pyarrow's multi-threaded CSV reader when it is installed (the ``fast`` extra; 4-6x faster
than ``np.loadtxt`` at 1e6 rows, and its import costs 0.05 s); smaller ones, or any body it
declines, by ``np.loadtxt``."""


@dataclass(frozen=True)
class _Table:
    """The parsed columns of a touch CSV body: ``numbers`` q1.., x, y, z, each (rows,)
    float64; ``labels`` plane, pose, each (distinct values as written, (rows,) index into
    them)."""

    rows: int
    numbers: dict[str, FloatArray]
    labels: dict[str, tuple[list[str], npt.NDArray[np.integer]]]


_NON_BLANK = re.compile(r"\S")


def _parse_arrow(raw: str, start: int, cols: list[str], labels: list[str]) -> _Table | None:
    """The columns of a CSV body (``raw[start:]``, no header) by pyarrow, or None (not
    installed, or a row it does not read as numbers and labels: the caller falls back to
    ``np.loadtxt``).

    No quoting, no null values and no empty lines: every cell is a number or a label as
    written. Numbers are parsed to the nearest double, as ``np.loadtxt`` and ``float`` do.
    """
    try:
        import pyarrow as pa  # optional dependency (the fast extra), and only for large files
        import pyarrow.csv as pacsv  # optional dependency
    except ImportError:
        return None
    types = {c: pa.dictionary(pa.int32(), pa.string()) if c in labels else pa.float64()
             for c in cols}
    try:
        data = pa.py_buffer(raw.encode("utf-8"))  # the one copy: pyarrow reads bytes
        offset = start if raw.isascii() else len(raw[:start].encode("utf-8"))
        table = pacsv.read_csv(
            pa.BufferReader(data.slice(offset)),
            # malloc, not pyarrow's mimalloc, which reserves ~1.2 GB of address space at
            # its first use (a user's ulimit -v, and the memory tests, would see it); nothing
            # below allocates in pyarrow's default pool
            memory_pool=pa.system_memory_pool(),
            read_options=pacsv.ReadOptions(column_names=cols),
            parse_options=pacsv.ParseOptions(delimiter=",", quote_char=False,
                                             double_quote=False, escape_char=False,
                                             newlines_in_values=False,
                                             ignore_empty_lines=False),
            convert_options=pacsv.ConvertOptions(column_types=types, null_values=[],
                                                 strings_can_be_null=False,
                                                 quoted_strings_can_be_null=False))
    except (pa.ArrowException, ValueError, TypeError, UnicodeError):
        return None
    try:
        return _arrow_columns(table, cols, labels)
    finally:
        del table, data
        _trim_heap()


def _trim_heap() -> None:
    """Give the C heap's free memory back to the system (glibc's ``malloc_trim``): the parser's
    threads leave ~80 MB of freed arenas per 1e6 rows, which would count in every later peak
    of the calibration. A no-op where there is no glibc."""
    try:
        import ctypes  # standard library; only after a large pyarrow read

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _arrow_columns(table: Any, cols: list[str], labels: list[str]) -> _Table | None:
    """``_Table`` of a pyarrow table (see ``_parse_arrow``), or None (a null cell)."""
    numbers: dict[str, FloatArray] = {}
    text: dict[str, tuple[list[str], npt.NDArray[np.integer]]] = {}
    for c in cols:
        col = table.column(c)
        if col.null_count:
            return None
        if c in labels:  # each chunk has a dictionary of its own: merged here, in numpy
            where: dict[str, int] = {}
            parts = [np.zeros(0, dtype=np.intp)]
            for ch in col.chunks:
                pos = np.array([where.setdefault(v, len(where))
                                for v in ch.dictionary.to_pylist()] or [0], dtype=np.intp)
                parts.append(pos[ch.indices.to_numpy(zero_copy_only=False)])
            text[c] = (list(where), np.concatenate(parts))
        else:  # chunk by chunk (zero-copy views): a chunked to_numpy allocates in mimalloc
            numbers[c] = np.concatenate([np.zeros(0)] + [ch.to_numpy(zero_copy_only=False)
                                                         for ch in col.chunks])
    return _Table(rows=table.num_rows, numbers=numbers, labels=text)


def _parse_loadtxt(body: str, cols: list[str], labels: list[str]) -> _Table | None:
    """``_parse_arrow`` by numpy's C parser, or None (a row it does not read, or a label
    that may have been cut at the field width: twice the widest label of the first 1000
    rows, plus 8, at most ``FAST_LABEL_CHARS``)."""
    width = 1
    if labels:  # wide enough for the labels of the first rows; a longer one is seen below
        end = 0
        for _ in range(1000):  # the first 1000 rows (not a copy of the whole body)
            end = body.find("\n", end + 1)
            if end < 0:
                end = len(body)
                break
        head = [ln.split(",") for ln in body[:end].split("\n")]
        width = max((len(cells[cols.index(c)]) for cells in head if len(cells) == len(cols)
                     for c in labels), default=0)
        width = min(2 * width + 8, FAST_LABEL_CHARS)
    dtype = [(f"c{i}", f"U{width}" if c in labels else "f8") for i, c in enumerate(cols)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = np.loadtxt(io.StringIO(body), delimiter=",", comments=None, dtype=dtype,
                               ndmin=1, quotechar=None)
    except (ValueError, TypeError):
        return None
    numbers: dict[str, FloatArray] = {}
    text: dict[str, tuple[list[str], npt.NDArray[np.integer]]] = {}
    for i, c in enumerate(cols):
        cells = table[f"c{i}"]
        if c not in labels:
            numbers[c] = cells
        elif cells.size and np.max(np.char.str_len(cells)) >= width:  # perhaps cut
            return None
        else:
            text[c] = label_codes(cells.tolist())
    return _Table(rows=table.shape[0], numbers=numbers, labels=text)


MAX_READING_DEG = 1e5
"""|joint reading| above this (deg, 278 turns) is refused when read (not a reading)."""
MAX_POINT_MM = 1e7
"""|x|, |y|, |z| above this (mm, 10 km) is refused when read (not a lab measurement)."""


def _cell(text: str, src: str, line: int, index: int, col: str,
          bound: float = math.inf, unit: str = "") -> float:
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
    if abs(v) > bound:
        raise InputError(f"{where}: {text[:40]} is out of range: |value| must be at most "
                         f"{bound:g} {unit}")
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
    out = [f"# {one_line(c)}" for c in comments]  # a name with a line break stays a comment
    out.append(",".join(cols))
    deg = np.degrees(touches.theta)
    for r in range(touches.count):
        cells: list[str] = []
        if touches.pose is not None:
            cells.append(_csv_name(touches.pose[r], "pose name", r, True))
        if touches.plane is not None:
            cells.append(_csv_name(touches.plane[r], "plane label", r, touches.pose is None))
        cells += [f"{v:.10f}" for v in deg[r]]
        if touches.points is not None:
            cells += [f"{v:.6f}" for v in touches.points[r]]
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def _csv_name(value: object, what: str, row: int, first: bool) -> str:
    """A pose or plane cell: no ',' or line break (the CSV has no quoting), and no leading
    '#' in the first column (the row would read as a comment)."""
    text = str(value)
    if "," in text or one_line(text) != text or (first and text.lstrip().startswith("#")):
        raise InputError(f"touch {row + 1}: the {what} {short_repr(text)} cannot be written "
                         "to a touch CSV (it holds ',', a line break or control character, "
                         "or starts with '#'); rename it")
    return text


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
    source = s
    if s in builtin_names() and not Path(s).exists():
        doc, source = builtin_doc(s), f"<built-in {s}>"
        if not is_description_doc(doc):  # an identification model: the same parse
            return model_from_dict(doc, source)
    elif Path(s).is_file() and s.endswith((".yaml", ".yml")):
        doc, lines = _parse_yaml(_read_text(s), s)
        if not is_description_doc(doc):  # an identification model: the same parse
            return model_from_dict(doc, s, lines)
    else:
        doc = None
    if is_description_doc(doc):
        return description_from_dict(doc, source)  # the document is read once
    return load_model(s)
