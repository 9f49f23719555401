"""Decoding the raw messages of a bag in batches, for ``planecal.data.rosbag``.

rosbags deserializes one message at a time into Python objects (about 12 us for a
JointState). A driver publishes the same layout again and again: the same frame id, joint
names and array lengths, only the numbers change. So for each new layout on a connection,
one message is deserialized with rosbags, re-serialized to check that rosbags writes it
byte for byte, and the byte offset of every wanted number (the stamp, the joint positions,
the force) is found by serializing it twice with two sentinel values (``probe``). A batch
of messages is then checked against the layout, every byte that is not a wanted number
compared, and the numbers are read with numpy at their offsets. A message that matches no
layout (after ``MAX_LAYOUTS`` per connection, or one that rosbags cannot re-serialize
exactly) goes through rosbags' deserializer.

Kinds: 'joints' (the stamp and the positions of the wanted joints, matched by name),
'wrench' (the stamp and the force x, y, z of a WrenchStamped or Wrench), 'stamp' (a
trigger: its stamp only) and 'label' (a std_msgs/String).
"""

from __future__ import annotations

import dataclasses
import operator
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from planecal.errors import InputError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

MAX_LAYOUTS = 16
"""Layouts kept per connection; further messages of new layouts use rosbags."""

Path_ = tuple[str | int, ...]


def _get(msg: object, path: Path_) -> Any:
    for p in path:
        msg = msg[p] if isinstance(p, int) else getattr(msg, p)  # type: ignore[index]
    return msg


def _set(msg: Any, path: Path_, value: object) -> Any:
    head, rest = path[0], path[1:]
    if isinstance(head, int):
        arr = np.array(msg, copy=True)
        arr[head] = value
        return arr
    child = getattr(msg, head)
    return dataclasses.replace(msg, **{head: _set(child, rest, value) if rest else value})


def stamp_path(msg: object) -> Path_ | None:
    """Where a message keeps its time: a Time itself, a Header (``stamp``), a message with
    a ``header``, or ``std_msgs/Time`` (``data``); None when it has none."""
    def is_time(v: object) -> bool:
        return hasattr(v, "sec") and hasattr(v, "nanosec")

    if is_time(msg):
        return ()
    for head in (("stamp",), ("header", "stamp"), ("data",)):
        try:
            v = _get(msg, head)
        except (AttributeError, TypeError, IndexError):
            continue
        if is_time(v):
            return head
    return None


def _stamp_ns(msg: object, path: Path_ | None) -> int:
    """The stamp (ns) at ``path``, 0 when there is none or it is not set."""
    if path is None:
        return 0
    s = _get(msg, path)
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


@dataclass(frozen=True)
class _Layout:
    """Messages whose first ``len(prefix)`` bytes equal ``prefix`` at ``check``: their
    stamp and values sit at the same byte offsets (found with rosbags' serializer)."""

    prefix: npt.NDArray[np.uint8]
    check: npt.NDArray[np.intp]
    sec: tuple[int, str] | None
    nanosec: tuple[int, str] | None
    values: tuple[tuple[int, str], ...]
    names: tuple[str, ...] = ()
    usable: bool = True  # JointState: all the wanted joints are there


def probe(serialize: Callable[[object], bytes], msg: object, raw: bytes, path: Path_,
           width: int) -> int | None:
    """Byte offset of the leaf at ``path`` in the serialized message, or None."""
    pats = [bytes([b]) * width for b in (0x11, 0x22)]
    vals = [struct.unpack("<d", p)[0] if width == 8 else int.from_bytes(p, "little")
            for p in pats]
    try:
        a, b = (np.frombuffer(serialize(_set(msg, path, v)), np.uint8) for v in vals)
    except Exception:  # noqa: BLE001 - a type the probe cannot set: no fast path
        return None
    if a.size != len(raw) or b.size != len(raw):
        return None
    diff = np.flatnonzero(a != b)
    if diff.size != width or diff[-1] - diff[0] != width - 1:
        return None
    return int(diff[0])


class Decoder:
    """Decode one role's raw messages in batches (see the module docstring).

    ``kind``: 'joints' (stamp, the wanted positions), 'wrench' (stamp, force x y z),
    'stamp' (a trigger: the stamp only) or 'label' (a std_msgs/String's data)."""

    def __init__(self, reader: Any, kind: str, wanted: tuple[str, ...] = (),
                 where: str = "") -> None:
        self.reader = reader
        self.kind = kind
        self.wanted = wanted
        self.where = where
        self.layouts: dict[int, list[_Layout]] = {}
        self.full: set[int] = set()  # connections with MAX_LAYOUTS layouts
        self.other_sets: dict[tuple[str, ...], int] = {}
        self.stampless: set[int] = set()  # connections whose type has no stamp
        ser = reader.typestore.serialize_cdr if reader.is2 else reader.typestore.serialize_ros1
        self.serialize = ser

    # -- one message, the rosbags way -----------------------------------------------------
    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        try:
            return self.reader.deserialize(raw, msgtype)
        except Exception as err:  # noqa: BLE001 - anything rosbags raises on corrupt data
            raise InputError(f"{self.where}: a message that rosbags cannot decode as "
                             f"{msgtype} ({short_error(err)}); the bag is corrupt") from err

    def _paths(self, msg: Any) -> tuple[list[Path_], tuple[str, ...], bool]:
        """The value paths of this message, its joint names, usable."""
        if self.kind == "joints":
            names = tuple(str(s) for s in msg.name)
            pos = np.asarray(msg.position)
            have = {nm: i for i, nm in enumerate(names)}
            dup = sorted({nm for nm in self.wanted if names.count(nm) > 1})
            if dup:
                raise InputError(f"{self.where}: a JointState names the joint "
                                 f"{printable(dup[0])} more than once "
                                 f"({', '.join(map(printable, names))}); its value is "
                                 "ambiguous: fix the publisher")
            usable = all(nm in have and have[nm] < pos.size for nm in self.wanted)
            paths: list[Path_] = ([("position", have[nm]) for nm in self.wanted]
                                  if usable else [])
            return paths, names, usable
        if self.kind == "wrench":
            base: Path_ = ("wrench",) if hasattr(msg, "wrench") else ()
            return [(*base, "force", c) for c in "xyz"], (), True
        return [], (), True

    def _values(self, msg: Any, paths: list[Path_]) -> list[float]:
        return [float(_get(msg, p)) for p in paths]

    def _layout(self, conn: Any, raw: bytes, msg: Any) -> _Layout | None:
        """The layout of ``raw`` (deserialized as ``msg``), or None (no fast path)."""
        ser = self.serialize
        try:
            if bytes(ser(msg, msg.__msgtype__)) != bytes(raw):
                return None
        except Exception:  # noqa: BLE001 - rosbags cannot re-serialize it: no fast path
            return None

        def serialize(m: object) -> bytes:
            return bytes(ser(m, msg.__msgtype__))

        paths, names, usable = self._paths(msg)
        sp = stamp_path(msg)
        fields: list[tuple[int, int]] = []
        sec = nsec = None
        if sp is not None:
            o1 = probe(serialize, msg, raw, (*sp, "sec"), 4)
            o2 = probe(serialize, msg, raw, (*sp, "nanosec"), 4)
            if o1 is None or o2 is None:
                return None
            sec, nsec = (o1, "<u4" if not self.reader.is2 else "<i4"), (o2, "<u4")
            fields += [(o1, 4), (o2, 4)]
        values = []
        for p in paths:
            o = probe(serialize, msg, raw, p, 8)
            if o is None:
                return None
            values.append((o, "<f8"))
            fields.append((o, 8))
        free: list[tuple[int, int]] = []
        if sp is not None and len(sp) >= 1:  # a ROS 1 header's seq varies too
            seq = (*sp[:-1], "seq")
            try:
                _get(msg, seq)
                o = probe(serialize, msg, raw, seq, 4)
            except AttributeError:
                o = None
            if o is not None:
                free.append((o, 4))
        size = max((o + w for o, w in fields), default=0)
        if self.kind == "joints":  # the names decide the layout too: up to the positions
            if np.asarray(msg.position).size:
                o = probe(serialize, msg, raw, ("position", 0), 8)
                if o is None:
                    return None
                size = max(size, o)
            else:
                size = len(raw)
        if sp is None:
            self.stampless.add(conn.id)
            if self.kind == "stamp":
                return None
        mask = np.ones(size, dtype=bool)
        for o, w in fields + free:
            mask[o:o + w] = False
        prefix = np.frombuffer(raw[:size], np.uint8).copy()
        return _Layout(prefix=prefix, check=np.flatnonzero(mask), sec=sec, nanosec=nsec,
                       values=tuple(values), names=names, usable=usable)

    # -- a batch ----------------------------------------------------------------------------
    def decode(self, conn: Any, raws: list[bytes]) -> tuple[IntArray, FloatArray, BoolArray]:
        """(stamps ns (0 = none), values (k, v), used (k,) bool) of a batch of one
        connection's messages (values of unused rows are NaN)."""
        k = len(raws)
        nv = {"joints": len(self.wanted), "wrench": 3}.get(self.kind, 0)
        stamps = np.zeros(k, dtype=np.int64)
        values = np.full((k, nv), np.nan)
        used = np.zeros(k, dtype=bool)
        if conn.id in self.stampless and self.kind == "stamp":
            used[:] = True
            return stamps, values, used
        todo = np.arange(k)
        layouts = self.layouts.setdefault(conn.id, [])
        for lay in list(layouts):
            if not todo.size:
                break
            todo = self._fast(lay, raws, todo, stamps, values, used)
        while todo.size:
            r = int(todo[0])
            msg = self.deserialize(raws[r], conn.msgtype)
            new = None if conn.id in self.full else self._layout(conn, raws[r], msg)
            if new is not None:
                layouts.append(new)
                if len(layouts) >= MAX_LAYOUTS:
                    self.full.add(conn.id)
                rest = self._fast(new, raws, todo, stamps, values, used)
                if rest.size < todo.size:
                    todo = rest
                    continue
            self._slow(conn, msg, r, stamps, values, used)
            todo = todo[1:]
        return stamps, values, used

    def _fast(self, lay: _Layout, raws: list[bytes], rows: npt.NDArray[np.intp],
              stamps: IntArray, values: FloatArray, used: BoolArray) -> npt.NDArray[np.intp]:
        """Decode the rows that match ``lay``; return the others."""
        size = lay.prefix.size
        every = rows.size == len(raws)  # the common case: a whole batch (no Python loop)
        sub = raws if every else [raws[r] for r in rows]
        lengths = np.fromiter(map(len, sub), dtype=np.intp, count=len(sub))
        ok_len = lengths >= size
        cand = rows[ok_len]
        if not cand.size:
            return rows
        if not ok_len.all():
            sub = [raws[r] for r in cand]
        cut = operator.itemgetter(slice(None, size))
        block = np.frombuffer(b"".join(map(cut, sub)), np.uint8).reshape(cand.size, size)
        match = np.all(block[:, lay.check] == lay.prefix[lay.check], axis=1)
        hit = cand[match]
        if hit.size:
            b = block[match]
            if lay.sec is not None and lay.nanosec is not None:
                sec = _column(b, *lay.sec).astype(np.int64)
                nsec = _column(b, *lay.nanosec).astype(np.int64)
                stamps[hit] = sec * 1_000_000_000 + nsec
            if lay.usable:
                for j, (o, dt) in enumerate(lay.values):
                    values[hit, j] = _column(b, o, dt)
                used[hit] = True
            else:
                self.other_sets[lay.names] = self.other_sets.get(lay.names, 0) + hit.size
        done = np.zeros(len(raws), dtype=bool)
        done[hit] = True
        return rows[~done[rows]]

    def _slow(self, conn: Any, msg: Any, r: int, stamps: IntArray, values: FloatArray,
              used: BoolArray) -> None:
        paths, names, usable = self._paths(msg)
        sp = stamp_path(msg)
        if sp is None:
            self.stampless.add(conn.id)
        try:
            stamps[r] = _stamp_ns(msg, sp)
        except (TypeError, ValueError, OverflowError):
            stamps[r] = 0
        if not usable:
            self.other_sets[names] = self.other_sets.get(names, 0) + 1
            return
        try:
            values[r] = self._values(msg, paths)
        except (TypeError, ValueError, OverflowError, IndexError):
            return
        used[r] = True


def _column(block: npt.NDArray[np.uint8], offset: int, dtype: str) -> npt.NDArray[Any]:
    width = np.dtype(dtype).itemsize
    return np.ascontiguousarray(block[:, offset:offset + width]).view(dtype).ravel()


def short_error(err: BaseException) -> str:
    return " ".join(f"{type(err).__name__}: {err}".split())[:160]


def printable(s: str) -> str:
    """A name as it can travel into a file or a message: itself when it is plain, else
    quoted with its control characters escaped."""
    s = str(s)
    if s and s.isprintable() and "," not in s and s.strip() == s and '"' not in s:
        return s
    return '"' + s.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
