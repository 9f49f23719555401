"""Resource limits and range checks for everything a user hands planecal.

Every count, size and number from a user has a stated range, checked before anything is
allocated or computed. Sizes that cost memory or time have a default limit that an
environment variable raises (the message says which). See RESOURCE_LIMITS.md.

This module sits just above ``planecal.errors`` so that every layer can use it; it never
prints.
"""

from __future__ import annotations

import math
import os
import reprlib
import stat
from dataclasses import dataclass

import yaml

from planecal.errors import InputError


@dataclass(frozen=True)
class Limit:
    """A resource limit: default value, the environment variable that overrides it."""

    name: str
    default: float
    env: str
    unit: str
    what: str

    @property
    def value(self) -> float:
        raw = os.environ.get(self.env)
        if raw is None or not raw.strip():
            return self.default
        try:
            v = float(raw)
        except ValueError:
            raise InputError(f"{self.env}={raw!r}: expected a positive number ({self.unit})"
                             ) from None
        if not (v > 0 and math.isfinite(v)):
            raise InputError(f"{self.env}={raw!r}: expected a positive number ({self.unit})")
        return v


MAX_INPUT_MB = Limit("input file size", 64, "PLANECAL_MAX_INPUT_MB", "MB",
                     "the size of one input file")
MAX_TOUCHES = Limit("touches", 200_000, "PLANECAL_MAX_TOUCHES", "touches",
                    "touches in one run (read, simulated or planned)")
MAX_JOINTS = Limit("joints", 64, "PLANECAL_MAX_JOINTS", "joints",
                   "the joints of one serial chain")
MAX_MEMORY_MB = Limit("working memory", 2048, "PLANECAL_MAX_MEMORY_MB", "MB",
                      "the estimated working memory of one step")
MAX_URDF_ELEMENTS = Limit("URDF elements", 100_000, "PLANECAL_MAX_URDF_ELEMENTS", "elements",
                          "the XML elements of one URDF")
MAX_SECONDS = Limit("estimated time", 300, "PLANECAL_MAX_SECONDS", "s",
                    "the estimated wall time of one step (simulations, studies)")
MAX_BAG_MESSAGES = Limit("bag messages", 20_000_000, "PLANECAL_MAX_BAG_MESSAGES", "messages",
                         "the messages read from one bag (on the topics used)")

MAX_YAML_VALUES = Limit("YAML values", 1_000_000, "PLANECAL_MAX_YAML_VALUES", "values",
                        "the values of one YAML file with its aliases expanded")

LIMITS = (MAX_INPUT_MB, MAX_TOUCHES, MAX_JOINTS, MAX_MEMORY_MB, MAX_URDF_ELEMENTS,
          MAX_SECONDS, MAX_YAML_VALUES, MAX_BAG_MESSAGES)

BYTES_PER_TOUCH = 6144
"""Working memory of one touch in calibration (Jacobians, residuals, copies) up to
``BLOCKED_ROWS`` touches, and of point data at any count: the peak RSS of ``planecal
calibrate`` above its ~120 MB of code and libraries, measured 2.8-4.1 KB per touch for a
6-joint arm at 1e5 touches (default/map on a two-plane description, NLS, ILM, the guard on;
benchmarks/scale.py, benchmarks/RESULTS.md), rounded up. Nothing in a calibration grows
faster than the touches (issue 25)."""
BLOCKED_ROWS = 200_000
"""Above this many plane touches a fit is blocked (``core.solver.BLOCKED_ROWS``): it never
holds an (m, N) Jacobian but its normal equations and per-touch vectors."""
BYTES_PER_BLOCKED_TOUCH = 1024
"""Working memory of one touch in a blocked calibration (above ``BLOCKED_ROWS``): the peak
RSS above the code and libraries, measured 0.5-0.7 KB per touch at 1e6 touches (default,
NLS, and ILM with joint noise, which keeps its Jacobian once; benchmarks/RESULTS.md),
rounded up."""


def calibration_bytes(count: int, points: bool = False) -> int:
    """Estimated working memory (bytes) of calibrating ``count`` touches: ``BYTES_PER_TOUCH``
    each, or ``BYTES_PER_BLOCKED_TOUCH`` each above ``BLOCKED_ROWS`` plane touches (point
    data, x, y, z columns, is never blocked)."""
    if points or count <= BLOCKED_ROWS:
        return count * BYTES_PER_TOUCH
    return count * BYTES_PER_BLOCKED_TOUCH
BYTES_PER_SIMULATED_TOUCH = 16384
"""Working memory of one simulated touch (IK batches of 16 tilts, rotations)."""
SEED_MAX = 2**63 - 1


def _over(limit: Limit, amount: float, what: str) -> InputError:
    return InputError(
        f"{what}: {amount:.6g} {limit.unit} is above the limit of {limit.value:.6g} "
        f"{limit.unit} on {limit.what}; set {limit.env} to a larger value to go past it"
    )


def check_limit(limit: Limit, amount: float, what: str) -> None:
    """``InputError`` when ``amount`` exceeds ``limit`` (message names the env var)."""
    if amount > limit.value:
        raise _over(limit, amount, what)


def check_memory(nbytes: float, what: str) -> None:
    """Refuse a step whose estimated working memory is above ``MAX_MEMORY_MB``."""
    mb = nbytes / 2**20
    if mb > MAX_MEMORY_MB.value:
        raise InputError(
            f"{what}: needs about {mb:.0f} MB of memory, above the limit of "
            f"{MAX_MEMORY_MB.value:.0f} MB; set {MAX_MEMORY_MB.env} to a larger value "
            "to go past it, or use fewer touches"
        )


def check_touch_count(count: int, what: str, bytes_per_touch: int | None = None,
                      points: bool = False) -> None:
    """Refuse more touches than ``MAX_TOUCHES`` or than the memory limit allows
    (``bytes_per_touch`` each, default ``calibration_bytes``)."""
    check_limit(MAX_TOUCHES, count, what)
    check_memory(calibration_bytes(count, points) if bytes_per_touch is None
                 else count * bytes_per_touch, what)


# ---------------------------------------------------------------------------------------
# option values
# ---------------------------------------------------------------------------------------
def int_option(value: object, option: str, low: int, high: int,
               limit: Limit | None = None) -> int:
    """An integer option in ``[low, high]``; ``InputError`` saying the range otherwise
    (and, when ``high`` comes from ``limit``, the environment variable that raises it)."""
    if isinstance(value, bool):
        raise InputError(f"{option} {value}: expected an integer in [{low}, {high}]")
    if isinstance(value, str):
        text = value.strip()
        try:
            v = int(text, 10) if len(text) <= 40 else None
        except ValueError:
            v = None
        if v is None:
            raise InputError(f"{option} {value[:40]}: expected an integer in [{low}, {high}]")
    elif isinstance(value, int):
        v = value
    else:
        raise InputError(f"{option}: expected an integer in [{low}, {high}]")
    if not low <= v <= high:
        shown = str(v) if abs(v) < 10**30 else f"{str(v)[:20]}..."
        hint = (f"; set {limit.env} to a larger value to go past {high}"
                if limit is not None and v > high else "")
        raise InputError(f"{option} {shown}: must be an integer in [{low}, {high}]{hint}")
    return v


def float_option(value: object, option: str, low: float, high: float, *,
                 low_open: bool = False) -> float:
    """A finite float option in ``[low, high]`` (``(low, high]`` with ``low_open``)."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{option} {str(value)[:40]}: expected a number") from None
    ok = math.isfinite(v) and (v > low if low_open else v >= low) and v <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise InputError(f"{option} {str(value)[:40]}: must be a finite number in "
                         f"{bracket}{low:g}, {high:g}]")
    return v


def seed_option(value: object, option: str = "--seed") -> int:
    """A random seed: an integer in [0, 2**63 - 1]."""
    return int_option(value, option, 0, SEED_MAX)


# ---------------------------------------------------------------------------------------
# reading input files
# ---------------------------------------------------------------------------------------
def read_input_bytes(path: str | os.PathLike, what: str = "a file") -> bytes:
    """The bytes of a regular file, at most ``MAX_INPUT_MB``; never blocks on a FIFO.

    A FIFO, a device (``/dev/zero``), a socket or a directory is refused with one
    ``InputError`` line, and so is a file above the size limit.
    """
    src = str(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(src, flags)
    except IsADirectoryError as err:
        raise InputError(f"{src}: is a directory, not {what}") from err
    except OSError as err:
        raise InputError(f"{src}: cannot read: {err.strerror}") from err
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{src}: is a directory, not {what}")
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{src}: not a regular file (a pipe, device or socket); "
                             f"give {what} on disk")
        cap = int(MAX_INPUT_MB.value * 2**20)
        if st.st_size > cap:
            raise _over(MAX_INPUT_MB, st.st_size / 2**20, src)
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        chunks = []
        total = 0
        while True:
            chunk = os.read(fd, min(1 << 20, cap + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > cap:  # the file grew while reading
                raise _over(MAX_INPUT_MB, total / 2**20, src)
        return b"".join(chunks)
    except OSError as err:
        raise InputError(f"{src}: cannot read: {err.strerror}") from err
    finally:
        os.close(fd)


def read_input_text(path: str | os.PathLike, what: str = "a text file") -> str:
    """``read_input_bytes`` decoded as UTF-8 (InputError if it is not)."""
    data = read_input_bytes(path, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise InputError(f"{path}:{line}: not {what} (it is not UTF-8 text)") from err


_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxstring, _SHORT.maxother, _SHORT.maxlong = 3, 60, 60, 60
_SHORT.maxlist = _SHORT.maxtuple = _SHORT.maxdict = _SHORT.maxset = 6


def short_repr(value: object, limit: int = 60) -> str:
    """repr of ``value`` cut to ``limit`` characters, for messages. Bounded work whatever
    the value: containers are shown to 3 levels and 6 items (a YAML "billion laughs" list is
    never walked whole), and huge ints and recursive lists are safe."""
    try:
        text = _SHORT.repr(value)
    except (ValueError, RecursionError):  # an int beyond Python's digit limit
        text = f"<{type(value).__name__} too large to show>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ---------------------------------------------------------------------------------------
# YAML
# ---------------------------------------------------------------------------------------
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when available (10x)


def parse_yaml_text(text: str, source: str) -> tuple[yaml.Node | None, object]:
    """Safe-load ``text``: its node graph and the document; one ``InputError`` line for a
    syntax error (with the line), a bad character or value, or a document whose aliases
    expand beyond ``MAX_YAML_VALUES`` or refer to themselves (``check_yaml_expansion``).

    A YAML alias is the same node (and the same Python object) again: nothing here expands
    it, and the check bounds every later walk of the document."""
    try:
        loader = _YAML_LOADER(text)  # one pass: the node graph, then the document from it
        try:
            node = loader.get_single_node()
            if node is not None:
                check_yaml_expansion(node, source)
            doc = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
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
        raise InputError(f"{source}: a value cannot be read: {short_repr(str(err), 200)}"
                         ) from err
    except RecursionError as err:
        raise InputError(f"{source}: the YAML is nested too deeply") from err
    return node, doc


def _yaml_children(n: yaml.Node) -> list[yaml.Node]:
    if isinstance(n, yaml.MappingNode):
        return [c for kv in n.value for c in kv]
    if isinstance(n, yaml.SequenceNode):
        return list(n.value)
    return []


def check_yaml_expansion(node: yaml.Node, source: str) -> None:
    """Refuse a YAML node graph whose aliases, expanded, give more than ``MAX_YAML_VALUES``
    values (a "billion laughs": 1.5 KB that expand to 1e9 values), or an alias inside the
    value it names (a recursive value). Linear in the nodes of the file: each node is
    sized once, its aliases by the size already found."""
    cap = MAX_YAML_VALUES.value
    size: dict[int, int] = {}
    open_: set[int] = set()  # nodes on the current path (started, not finished)
    stack: list[tuple[yaml.Node, bool]] = [(node, False)]
    while stack:
        n, finished = stack.pop()
        key = id(n)
        if finished:
            open_.discard(key)
            total = 1 + sum(size[id(c)] for c in _yaml_children(n))
            if total > cap:
                check_limit(MAX_YAML_VALUES, total, f"{source}:{n.start_mark.line + 1}: this "
                            "value with its YAML aliases (*name) expanded")
            size[key] = total
            continue
        if key in size:
            continue
        if key in open_:
            raise InputError(f"{source}:{n.start_mark.line + 1}: a YAML alias refers to a "
                             "value that contains it (a recursive value); planecal reads "
                             "finite values only")
        open_.add(key)
        stack.append((n, True))
        stack += [(c, False) for c in _yaml_children(n) if id(c) not in size]


def finite_number(value: object, where: str, bound: float = math.inf,
                  unit: str = "mm or deg") -> float:
    """A number read from a file (YAML): an int or float, finite, |v| <= ``bound``; else an
    ``InputError`` naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{where}: expected a number, got {short_repr(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise InputError(f"{where}: {short_repr(value)} is too large (at most 1e308)") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: {short_repr(value)} is not a finite number")
    if abs(v) > bound:
        raise InputError(f"{where}: {short_repr(value)} is out of range (|value| <= "
                         f"{bound:g}, {unit})")
    return v
