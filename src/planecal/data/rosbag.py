"""Touches from a ROS 1 or ROS 2 bag: touch events, joint positions at the events.

Pure functions over arrays find the touch instants and interpolate the joint stream to
them; ``read_bag`` reads the topics with the pure-Python ``rosbags`` package (no ROS
installation; ``pip install 'planecal[ros]'``), and ``touches_from_bag`` puts the two
together.

A touch is one of

* a message on a trigger topic (any type): its ``header.stamp`` when it has one, else the
  bag time (``trigger_times``);
* a rising edge of the contact force along the probe axis of a ``geometry_msgs/
  WrenchStamped`` topic above a threshold, with hysteresis (``rising_edges``);
* the onset of the robot standing still: every joint within a tolerance for a set time
  after having moved (``still_onsets``).

At each event the joint positions are interpolated linearly (``interpolate_joints``). An
event is rejected, with the reason as text, when it lies outside the joint stream or in a
gap of it, when the robot moves at the event faster than a limit, when it comes too soon
after the previous kept touch, or when a plane topic is used and no plane label came before
it (``reject``).

Units: times in seconds from the bag start, joint positions rad (as ``sensor_msgs/
JointState`` has them), forces N. The touch CSV written from the result is in degrees.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from planecal.core.problem import Touches
from planecal.errors import InputError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
STRING = "std_msgs/msg/String"
AXES = ("x", "y", "z", "+x", "+y", "+z", "-x", "-y", "-z")


# ---------------------------------------------------------------------------------------
# pure functions over arrays
# ---------------------------------------------------------------------------------------
def _wrap(a: FloatArray) -> FloatArray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _bracket(t: FloatArray, te: FloatArray) -> tuple[npt.NDArray[np.intp], BoolArray]:
    """Index i of the joint sample at or before each event (so t[i] <= te <= t[i+1]) and
    whether the event lies inside the stream [t[0], t[-1]]."""
    inside = (te >= t[0]) & (te <= t[-1])
    i = np.clip(np.searchsorted(t, te, side="right") - 1, 0, max(len(t) - 2, 0))
    return i, inside


def interpolate_joints(t: FloatArray, q: FloatArray, te: FloatArray
                       ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Joint positions at the events, linear between the bracketing samples.

    Parameters
    ----------
    t : (k,) sample times, s, increasing (k >= 2)
    q : (k, n) joint positions, rad
    te : (m,) event times, s

    Returns
    -------
    q_e : (m, n) rad (NaN for events outside [t[0], t[-1]])
    gap : (m,) s, the spacing of the two samples around each event
    speed : (m,) rad/s, the largest joint speed between those two samples

    The step between the two samples is wrapped to (-pi, pi], so a continuous joint that
    passes +-180 deg is interpolated the short way.
    """
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    te = np.asarray(te, float)
    if t.ndim != 1 or q.shape[:1] != t.shape or t.size < 2:
        raise InputError(f"joint stream: need at least 2 samples, got times {t.shape} and "
                         f"positions {q.shape}")
    i, inside = _bracket(t, te)
    dt = t[i + 1] - t[i]
    dq = _wrap(q[i + 1] - q[i])
    w = np.where(dt > 0, (te - t[i]) / np.where(dt > 0, dt, 1.0), 0.0)
    q_e = q[i] + w[:, None] * dq
    q_e[~inside] = np.nan
    speed = np.max(np.abs(dq), axis=1) / np.where(dt > 0, dt, np.inf)
    return q_e, dt, speed


def rising_edges(t: FloatArray, x: FloatArray, threshold: float,
                 release: float | None = None) -> FloatArray:
    """Times at which ``x`` rises above ``threshold``, interpolated between samples.

    After an edge, ``x`` must fall below ``release`` (default half the threshold) before
    the next edge counts (hysteresis against noise around the threshold). A signal that
    starts above the threshold gives no edge at its start.
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    release = 0.5 * threshold if release is None else release
    up = np.flatnonzero((x[:-1] <= threshold) & (x[1:] > threshold)) + 1
    down = np.flatnonzero(x < release)
    keep: list[int] = []
    armed_from = 0  # an edge at sample >= armed_from counts
    for i in up:  # loop over edges only (few)
        if i < armed_from:
            continue
        keep.append(int(i))
        later = down[np.searchsorted(down, i):]
        armed_from = int(later[0]) if later.size else len(x)
    k = np.asarray(keep, dtype=np.intp)
    x0, x1 = x[k - 1], x[k]
    frac = (threshold - x0) / (x1 - x0)
    return t[k - 1] + frac * (t[k] - t[k - 1])


def axis_component(force: FloatArray, axis: str) -> FloatArray:
    """The force component along ``axis`` ('x', 'y', 'z', or with a sign, '-z').

    Without a sign, the magnitude of the component (a contact in either direction)."""
    if axis not in AXES:
        raise InputError(f"force axis {axis!r}: use one of {', '.join(AXES)}")
    f = np.asarray(force, float)[:, "xyz".index(axis[-1])]
    if axis[0] == "-":
        return -f
    return f if axis[0] == "+" else np.abs(f)


def still_onsets(t: FloatArray, q: FloatArray, tol: float, duration: float) -> FloatArray:
    """Times at which the robot has rested for ``duration`` s, one per rest.

    The robot rests at sample i when, over the trailing window of ``duration`` s ending at
    i, every joint stays within a range of ``tol`` (rad) and the window has no gap (samples
    assumed about evenly spaced; the window is the median spacing times its length). An
    onset is a sample that rests after one that did not (the end of the first full window
    of a rest: the most settled instant that is known then), so a bag that starts at rest
    gives no event at its start.
    """
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    if t.size < 3:
        return np.zeros(0)
    step = float(np.median(np.diff(t)))
    w = max(2, int(np.ceil(duration / step)) + 1)  # samples per window
    if w > t.size:
        return np.zeros(0)
    # trailing window [i - w + 1, i]: a centred filter of size w shifted by origin
    origin = (w - 1) // 2 if w % 2 else w // 2 - 1
    # deferred: scipy.ndimage takes ~0.2 s to import, and only rest detection needs it
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    hi = maximum_filter1d(q, size=w, axis=0, origin=origin, mode="nearest")
    lo = minimum_filter1d(q, size=w, axis=0, origin=origin, mode="nearest")
    rest = np.all(hi - lo <= tol, axis=1)
    start = np.arange(t.size) - (w - 1)
    valid = start >= 0
    span = np.where(valid, t - t[np.maximum(start, 0)], np.inf)
    rest &= valid & (span <= duration + 1.5 * step)  # no gap inside the window
    onset = np.flatnonzero(rest[1:] & ~rest[:-1]) + 1
    onset = onset[valid[onset - 1]]  # the sample before had a full window that moved
    return t[onset]


def latest_labels(t_label: FloatArray, labels: tuple[str, ...], te: FloatArray
                  ) -> list[str | None]:
    """The last label published at or before each event (None before the first)."""
    t_label = np.asarray(t_label, float)
    k = np.searchsorted(t_label, np.asarray(te, float), side="right") - 1
    return [labels[j] if j >= 0 else None for j in k]


def reject(te: FloatArray, t: FloatArray, gap: FloatArray, speed: FloatArray, *,
           max_gap: float, max_speed: float, min_gap: float,
           plane: list[str | None] | None = None) -> list[str]:
    """One reason per event ('' = kept), in time order of the events.

    ``te`` sorted; ``t`` the joint sample times; ``gap`` and ``speed`` from
    ``interpolate_joints``; ``max_speed`` rad/s; times s. The spacing rule compares an event
    with the previous *kept* one.
    """
    reasons: list[str] = []
    last_kept = -np.inf
    for j, tj in enumerate(np.asarray(te, float)):
        if tj < t[0]:
            r = f"before the first joint message ({t[0] - tj:.3f} s)"
        elif tj > t[-1]:
            r = f"after the last joint message ({tj - t[-1]:.3f} s)"
        elif gap[j] > max_gap:
            r = f"in a gap of {gap[j]:.3f} s of the joint stream (limit {max_gap:g} s)"
        elif speed[j] > max_speed:
            r = (f"moving {np.degrees(speed[j]):.3g} deg/s at the event "
                 f"(limit {np.degrees(max_speed):g} deg/s)")
        elif tj - last_kept < min_gap:
            r = f"{tj - last_kept:.3f} s after the previous touch (minimum {min_gap:g} s)"
        elif plane is not None and plane[j] is None:
            r = "no plane label was published before it"
        else:
            r = ""
            last_kept = tj
        reasons.append(r)
    return reasons


# ---------------------------------------------------------------------------------------
# the bag
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BagStreams:
    """The topics of a bag needed for touches, as arrays (times s from the bag start).

    Attributes
    ----------
    t, q, names : the joint stream: (k,) times, (k, n) positions (rad) in the order of
        ``names``.
    skipped : joint messages that lacked one of ``names`` (left out).
    trigger_t : (m,) times of the trigger messages, or None.
    wrench_t, force : (k2,) times and (k2, 3) forces (N) of the wrench topic, or None.
    plane_t, plane_labels : the plane topic's times and strings, or None.
    start_ns : the bag's start time (ns since the epoch).
    """

    t: FloatArray
    q: FloatArray
    names: tuple[str, ...]
    skipped: int = 0
    trigger_t: FloatArray | None = None
    wrench_t: FloatArray | None = None
    force: FloatArray | None = None
    plane_t: FloatArray | None = None
    plane_labels: tuple[str, ...] | None = None
    start_ns: int = 0


def _stamp_ns(msg: object) -> int | None:
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    ns = int(getattr(stamp, "sec", 0)) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0))
    return ns or None  # a zero stamp means 'not set'


def _bag_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such bag; give a ROS 1 .bag file or a ROS 2 bag directory")
    if p.is_file() and p.suffix in (".db3", ".mcap", ".yaml"):
        return p.parent  # a file inside a ROS 2 bag directory
    return p


def read_bag(path: str | os.PathLike, joints: str, *, names: tuple[str, ...] | None = None,
             trigger: str | None = None, wrench: str | None = None, plane: str | None = None,
             time: str = "header") -> BagStreams:
    """Read the joint, trigger, wrench and plane topics of a ROS 1 or ROS 2 bag.

    ``names``: the joints wanted, in this order (default: the order of the first joint
    message); messages name their joints and are matched by name. ``time``: 'header' (a
    message's ``header.stamp`` when set, else its bag time) or 'bag' (always the bag time).
    """
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError  # optional dependency
        from rosbags.typesys import Stores, get_typestore  # optional dependency
    except ImportError:
        raise InputError("reading bags needs the rosbags package: pip install "
                         "'planecal[ros]' (or pip install rosbags)") from None
    if time not in ("header", "bag"):
        raise InputError(f"time source {time!r}: use 'header' or 'bag'")
    src = _bag_path(path)
    try:
        reader = AnyReader([src], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except (AnyReaderError, OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable ROS 1 bag or ROS 2 bag directory "
                         f"({' '.join(str(err).split())[:120]})") from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        wanted = {"joints": (joints, JOINT_STATE), "trigger": (trigger, None),
                  "wrench": (wrench, WRENCH_STAMPED), "plane": (plane, STRING)}
        for what, (topic, msgtype) in wanted.items():
            if topic is None:
                continue
            if topic not in topics:
                have = ", ".join(f"{k} ({v})" for k, v in sorted(topics.items())) or "none"
                raise InputError(f"{path}: no topic {topic} (the {what} topic); the bag has "
                                 f"{have}")
            if msgtype is not None and topics[topic] != msgtype:
                raise InputError(f"{path}: topic {topic} has type {topics[topic]}; the {what} "
                                 f"topic must be {msgtype}")
        start = int(reader.start_time)
        by_topic: dict[str, list[tuple[int, object]]] = {
            tp: [] for tp, _ in wanted.values() if tp is not None}
        conns = [c for c in reader.connections if c.topic in by_topic]
        for conn, bag_ns, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            ns = _stamp_ns(msg) if time == "header" else None
            by_topic[conn.topic].append((bag_ns if ns is None else ns, msg))
    except (AnyReaderError, ValueError, KeyError) as err:
        raise InputError(f"{path}: cannot read the bag ({' '.join(str(err).split())[:120]})"
                         ) from None
    finally:
        reader.close()

    def secs(ns: list[int]) -> FloatArray:
        return (np.asarray(ns, dtype=np.int64) - start).astype(float) * 1e-9

    t, q, used, skipped = _joint_arrays(by_topic[joints], names, f"{path}: {joints}")
    out = BagStreams(t=secs(t), q=q, names=used, skipped=skipped, start_ns=start)
    if trigger is not None:
        ts = sorted(ns for ns, _ in by_topic[trigger])
        out = replace(out, trigger_t=secs(ts))
    if wrench is not None:
        rows = sorted(by_topic[wrench], key=lambda r: r[0])
        f = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]  # type: ignore[attr-defined]
                      for _, m in rows], dtype=np.float64).reshape(-1, 3)
        out = replace(out, wrench_t=secs([ns for ns, _ in rows]), force=f)
    if plane is not None:
        rows = sorted(by_topic[plane], key=lambda r: r[0])
        out = replace(out, plane_t=secs([ns for ns, _ in rows]),
                       plane_labels=tuple(str(m.data).strip() for _, m in rows))  # type: ignore[attr-defined]
    return out


def _joint_arrays(rows: list[tuple[int, object]], names: tuple[str, ...] | None, where: str
                  ) -> tuple[list[int], FloatArray, tuple[str, ...], int]:
    """Times (ns), positions (k, n) and joint names of JointState messages, sorted by time,
    matched by name; messages lacking a wanted joint are skipped (counted)."""
    if not rows:
        raise InputError(f"{where}: the joint topic has no messages")
    rows = sorted(rows, key=lambda r: r[0])
    first = tuple(str(s) for s in rows[0][1].name)  # type: ignore[attr-defined]
    used = tuple(names) if names else first
    if not used:
        raise InputError(f"{where}: the first joint message names no joints; give --names")
    index: dict[tuple[str, ...], npt.NDArray[np.intp] | None] = {}
    ts: list[int] = []
    qs: list[FloatArray] = []
    skipped = 0
    for ns, msg in rows:
        key = tuple(str(s) for s in msg.name)  # type: ignore[attr-defined]
        if key not in index:
            pos = {nm: i for i, nm in enumerate(key)}
            index[key] = (np.array([pos[nm] for nm in used], dtype=np.intp)
                          if all(nm in pos for nm in used) else None)
        idx = index[key]
        p = np.asarray(msg.position, dtype=np.float64)  # type: ignore[attr-defined]
        if idx is None or p.size < len(key):
            skipped += 1
            continue
        ts.append(ns)
        qs.append(p[idx])
    if not ts:
        seen = ", ".join(sorted({nm for k in index for nm in k})) or "none"
        raise InputError(f"{where}: no joint message has all of the joints "
                         f"{', '.join(used)}; the messages name {seen}")
    t = np.asarray(ts, dtype=np.int64)
    q = np.vstack(qs)
    keep = np.r_[True, np.diff(t) > 0]  # one sample per time stamp (the first)
    return [int(v) for v in t[keep]], q[keep], used, skipped


# ---------------------------------------------------------------------------------------
# bag -> touches
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TouchEvents:
    """Every touch event found, kept or rejected (times s from the bag start).

    Attributes
    ----------
    t : (m,) event times
    theta : (m, n) joint positions at the events, rad (NaN outside the joint stream)
    reasons : (m,) '' for a kept touch, else why it was rejected
    plane : (m,) plane labels (None where unknown), or None without plane labels
    names : the joint names, in the column order of ``theta``
    kind : how the events were found ('trigger /topic', ...)
    """

    t: FloatArray
    theta: FloatArray
    reasons: tuple[str, ...]
    plane: tuple[str | None, ...] | None
    names: tuple[str, ...]
    kind: str
    notes: tuple[str, ...] = field(default=())

    @property
    def kept(self) -> BoolArray:
        return np.array([r == "" for r in self.reasons], dtype=bool)

    def touches(self, source: str = "") -> Touches:
        """The kept touches; pose labels 't<seconds from the bag start>'."""
        k = np.flatnonzero(self.kept)
        plane = None if self.plane is None else tuple(str(self.plane[i]) for i in k)
        return Touches(theta=self.theta[k], plane=plane,
                       pose=tuple(f"t{self.t[i]:.3f}" for i in k), source=source)


def touch_events(s: BagStreams, *, mode: str, axis: str = "z", threshold: float = 5.0,
                 still_tol: float = np.radians(0.01), still_s: float = 0.5,
                 plane: str | None = None, max_gap: float = 0.1,
                 max_speed: float = np.radians(0.5), min_gap: float = 0.5) -> TouchEvents:
    """Find the touch events of ``mode`` ('trigger', 'wrench', 'still') in the streams.

    ``still_tol`` and ``max_speed`` in rad and rad/s; ``plane`` a fixed label, else the
    plane topic's latest label (when read), else none.
    """
    notes: list[str] = []
    if s.t.size < 2:
        raise InputError("the joint topic has fewer than 2 usable messages")
    if mode == "trigger":
        if s.trigger_t is None:
            raise InputError("mode 'trigger' needs the trigger topic read")
        te = np.sort(s.trigger_t)
        kind = "trigger messages"
    elif mode == "wrench":
        if s.wrench_t is None or s.force is None:
            raise InputError("mode 'wrench' needs the wrench topic read")
        if s.wrench_t.size < 2:
            raise InputError("the wrench topic has fewer than 2 messages")
        f = axis_component(s.force, axis)
        te = rising_edges(s.wrench_t, f, threshold)
        kind = f"force rising above {threshold:g} N along {axis}"
        if te.size == 0:
            comp = s.force[:, "xyz".index(axis[-1])]
            notes.append(f"the force along {axis[-1]} ranges from {comp.min():.3g} to "
                         f"{comp.max():.3g} N")
    elif mode == "still":
        te = still_onsets(s.t, s.q, still_tol, still_s)
        kind = f"rests within {np.degrees(still_tol):g} deg for {still_s:g} s"
    else:
        raise InputError(f"touch mode {mode!r}: use 'trigger', 'wrench' or 'still'")
    q_e, gap, speed = interpolate_joints(s.t, s.q, te)
    labels: list[str | None] | None = None
    if plane is not None:
        labels = [plane] * te.size
    elif s.plane_t is not None and s.plane_labels is not None:
        labels = latest_labels(s.plane_t, s.plane_labels, te)
    reasons = reject(te, s.t, gap, speed, max_gap=max_gap, max_speed=max_speed,
                     min_gap=min_gap, plane=labels)
    return TouchEvents(t=te, theta=q_e, reasons=tuple(reasons),
                       plane=None if labels is None else tuple(labels), names=s.names,
                       kind=kind, notes=tuple(notes))
