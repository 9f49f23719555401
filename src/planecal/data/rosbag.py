"""Touches from a ROS 1 or ROS 2 bag: touch events, joint positions at the events.

Pure functions over arrays find the touch instants and interpolate the joint stream to
them; the bag is read with the pure-Python ``rosbags`` package (no ROS installation;
``pip install 'planecal[ros]'``). ``touches_from_bag`` streams a bag in receive order with
bounded memory; ``read_bag`` + ``touch_events`` do the same on arrays held in memory (for
small bags and the Python API). Both run one event finder (``EventRules``).

A touch is one of

* a message on a trigger topic (any type): its stamp when it has one (a ``std_msgs/Header``
  itself, any message with a ``header``, a ``builtin_interfaces/Time`` or ``std_msgs/Time``),
  else its bag (receive) time;
* a rising edge of the contact force along the probe axis of a ``geometry_msgs/
  WrenchStamped`` (or ``Wrench``) topic above a threshold, with hysteresis
  (``rising_edges``), that stays above the release level for a minimum contact duration;
* the onset of the robot standing still: every joint within a tolerance for a set time
  after having moved (``still_onsets``), in a rest that lasts a minimum dwell.

At each event the joint positions are interpolated linearly (``interpolate_joints``). An
event is rejected, with the reason as text (``reject``), when it lies outside the joint
stream or in a gap of it, when the robot moves faster than a limit at the event or just
before it (the approach: a guarded move ends in a stop, so the speed over a short window
before the event is the one that tells a touch from a pass-by), when a contact or a rest
is too short, when it comes too soon after the previous kept touch, or when a plane topic
is used and no plane label came before it. With a robot, each kept touch is also scored by
its distance to its plane under the nominal model (``validate.far_from_planes``): far
outliers are dropped and listed.

Times: a message's time is its header stamp (``time='header'``) unless it has none or it is
zero, then its bag time; ``time='bag'`` uses the bag time of every message. Stamps that go
backwards in receive order on the joint or wrench topic are refused (a clock jump or mixed
publishers: use the bag time). Joint messages are matched by name: the names come from
``names``, else from the robot description (URDF joints, DH ``name:`` keys), else from the
one joint set that the topic carries (refused when it carries several).

Bounded memory: messages are read in receive order, decoded in batches
(``planecal.data.bagdecode``: numpy reads at the byte offsets of a message layout found with
rosbags' own serializer, checked byte by byte on every message; rosbags' deserializer for
anything else), and only a window of joint samples (``EventRules.window``) is kept. A bag
with more than ``limits.MAX_BAG_MESSAGES`` messages on the topics read is refused before
reading.

Units: times in seconds from the bag start, joint positions rad (as ``sensor_msgs/
JointState`` has them), forces N. The touch CSV written from the result is in degrees.
"""

from __future__ import annotations

import dataclasses
import os
import stat
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from planecal.core.limits import MAX_BAG_MESSAGES, MAX_INPUT_MB, MAX_TOUCHES, check_limit
from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.bagdecode import Decoder, printable, short_error
from planecal.data.defaults import AXES
from planecal.data.validate import (
    FAR_PLANE_MAX_FRACTION,
    FAR_PLANE_MIN_MM,
    FAR_PLANE_Z,
    far_from_planes,
    nominal_tips,
)
from planecal.errors import InputError, PlanecalError
from planecal.robot.describe import RobotDescription
from planecal.robot.terms import joint_names

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
WRENCH = "geometry_msgs/msg/Wrench"
STRING = "std_msgs/msg/String"
MODES = ("trigger", "wrench", "still")

MAX_MESSAGE_BYTES = 1 << 20
"""The largest message read on a topic used (a JointState of 64 joints is under 5 KB)."""
MAX_ABS_POSITION = 1000.0
"""A joint position beyond +-1000 (rad, or m for a prismatic joint: 159 turns) is no
reading; such a message is left out, like a non-finite one."""
BATCH = 8192
"""Messages decoded together (all topics); the joint window holds at least one batch."""
_PEEK = 500
"""Joint messages looked at first to learn the joint sets the topic carries."""
_MAX_LAYOUTS = 16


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


def speed_before(t: FloatArray, q: FloatArray, te: FloatArray, window: float) -> FloatArray:
    """(m,) rad/s: the largest joint speed between consecutive samples over the interval
    from ``window`` s before each event to the sample after it (the approach speed)."""
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    te = np.asarray(te, float)
    out = np.zeros(te.size)
    if t.size < 2:
        return out
    rate = np.max(np.abs(_wrap(np.diff(q, axis=0))), axis=1) / np.maximum(np.diff(t), 1e-12)
    lo = np.clip(np.searchsorted(t, te - window, side="right") - 1, 0, t.size - 2)
    hi = np.clip(np.searchsorted(t, te, side="left"), 1, t.size - 1)  # sample after te
    for j in range(te.size):  # a few events per call
        out[j] = float(np.max(rate[lo[j]:max(hi[j], lo[j] + 1)]))
    return out


def rising_edges(t: FloatArray, x: FloatArray, threshold: float,
                 release: float | None = None) -> FloatArray:
    """Times at which ``x`` rises above ``threshold``, interpolated between samples.

    After an edge, ``x`` must fall below ``release`` (default half the threshold) before
    the next edge counts (hysteresis against noise around the threshold). A signal that
    starts above the threshold gives no edge at its start.
    """
    edges = _Edges(threshold, release)
    found = edges.feed(np.asarray(t, float), np.asarray(x, float))
    return np.array([te for te, _ in found], dtype=float)


class _Edges:
    """``rising_edges`` over a signal that arrives in pieces; also the contact durations
    (edge to the first sample below the release level; None while still in contact)."""

    def __init__(self, threshold: float, release: float | None = None) -> None:
        self.threshold = threshold
        self.release = 0.5 * threshold if release is None else release
        self.armed = True
        self.prev: tuple[float, float] | None = None
        self.open_te: float | None = None  # the edge of the contact in progress

    def feed(self, t: FloatArray, x: FloatArray) -> list[tuple[float, float | None]]:
        """(edge time, contact duration or None) of the edges in this piece; a contact
        that was open and ends here is reported again with its duration."""
        out: list[tuple[float, float | None]] = []
        if t.size == 0:
            return out
        had_prev = self.prev is not None
        if self.prev is not None:
            tt, xx = np.r_[self.prev[0], t], np.r_[self.prev[1], x]
        else:
            tt, xx = t, x
        self.prev = (float(tt[-1]), float(xx[-1]))
        thr = self.threshold
        up = np.flatnonzero((xx[:-1] <= thr) & (xx[1:] > thr)) + 1
        down = np.flatnonzero(xx < self.release)
        if had_prev:  # the previous piece's last sample was looked at then
            down = down[down >= 1]
        armed_from = 0
        if not self.armed:
            if not down.size:
                return out
            d = int(down[0])
            if self.open_te is not None:
                out.append((self.open_te, float(tt[d]) - self.open_te))
            self.open_te = None
            self.armed = True
            armed_from = d
        for i in up:  # loop over edges only (few)
            if i < armed_from:
                continue
            x0, x1 = xx[i - 1], xx[i]
            te = float(tt[i - 1] + (thr - x0) / (x1 - x0) * (tt[i] - tt[i - 1]))
            later = down[np.searchsorted(down, i):]
            if later.size:
                out.append((te, float(tt[later[0]]) - te))
                armed_from = int(later[0])
            else:
                out.append((te, None))
                self.open_te = te
                self.armed = False
                break
        return out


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
    rests = _Rests(tol, duration)
    found = rests.feed(np.asarray(t, float), np.asarray(q, float), final=True)
    return np.array([te for te, _, _ in found if te is not None], dtype=float)


class _Rests:
    """``still_onsets`` over a joint stream that arrives in pieces, with each rest's dwell.

    The sample spacing is the median of the first piece (``BATCH`` samples when streaming).
    A rest's dwell runs from the first sample of its onset's window to its last resting
    sample."""

    FIRST = 64
    """Samples gathered before the spacing is estimated (all of them in a shorter stream)."""

    def __init__(self, tol: float, duration: float) -> None:
        self.tol, self.duration = tol, duration
        self.step: float | None = None
        self.w = 0
        self.tail_t = np.zeros(0)
        self.tail_q: FloatArray | None = None
        self.seen = 0
        self.prev_rest = False
        self.open: tuple[float, float] | None = None  # (onset time, rest start) in progress
        self.last_rest_t = 0.0

    def feed(self, t: FloatArray, q: FloatArray, final: bool = False
             ) -> list[tuple[float | None, float | None, float | None]]:
        """(onset time or None, dwell or None, onset time of a dwell that ended) items:
        new onsets (dwell None while the rest lasts) and ended rests."""
        out: list[tuple[float | None, float | None, float | None]] = []
        if self.step is None:  # gather the first samples in the tail
            tail_q = self.tail_q if self.tail_q is not None else np.zeros((0, q.shape[1]))
            T, Q = np.r_[self.tail_t, t], np.vstack([tail_q, q])
            if T.size < self.FIRST and not final or T.size < 3:
                self.tail_t, self.tail_q = T, Q
                return out
            self.tail_t, self.tail_q = np.zeros(0), None
            self.step = float(np.median(np.diff(T)))
            # samples per window (1e-6 of a sample of slack: the spacing's rounding must
            # not add one)
            self.w = max(2, int(np.ceil(self.duration / max(self.step, 1e-12) - 1e-6)) + 1)
            t, q = T, Q
        if t.size == 0:
            return out
        w, step = self.w, self.step
        tail_q = self.tail_q if self.tail_q is not None else np.zeros((0, q.shape[1]))
        T = np.r_[self.tail_t, t]
        Q = np.vstack([tail_q, q])
        k0 = self.tail_t.size  # index of the first new sample in T
        base = self.seen - k0  # global index of T[0]
        origin = (w - 1) // 2 if w % 2 else w // 2 - 1
        # deferred: scipy.ndimage takes ~0.2 s to import, and only rest detection needs it
        from scipy.ndimage import maximum_filter1d, minimum_filter1d

        hi = maximum_filter1d(Q, size=w, axis=0, origin=origin, mode="nearest")
        lo = minimum_filter1d(Q, size=w, axis=0, origin=origin, mode="nearest")
        rest = np.all(hi - lo <= self.tol, axis=1)
        g = base + np.arange(T.size)  # global sample index
        valid = g - (w - 1) >= 0
        start = np.maximum(np.arange(T.size) - (w - 1), 0)
        span = np.where(valid, T - T[start], np.inf)
        rest &= valid & (span <= self.duration + 1.5 * step)
        r = rest[k0:]
        before = np.r_[self.prev_rest, r[:-1]]
        starts = np.flatnonzero(r & ~before) + k0
        ends = np.flatnonzero(~r & before) + k0
        for j, is_start in sorted([(int(j), True) for j in starts]
                                  + [(int(j), False) for j in ends]):  # transitions only
            if is_start and g[j] - 1 - (w - 1) >= 0:
                self.open = (float(T[j]), float(T[j - (w - 1)]))
                out.append((float(T[j]), None, None))
            elif not is_start and self.open is not None:
                out.append((None, float(T[j - 1]) - self.open[1], self.open[0]))
                self.open = None
        if r.any():
            self.last_rest_t = float(T[k0 + np.flatnonzero(r)[-1]])
        self.prev_rest = bool(r[-1])
        keep = min(w, T.size)
        self.tail_t, self.tail_q = T[T.size - keep:], Q[T.size - keep:]
        self.seen += T.size - k0
        return out

    def finish(self) -> tuple[float, float] | None:
        """(onset, dwell) of a rest still open at the end of the stream."""
        if self.open is None:
            return None
        onset, begin = self.open
        self.open = None
        return onset, self.last_rest_t - begin


def latest_labels(t_label: FloatArray, labels: tuple[str, ...], te: FloatArray
                  ) -> list[str | None]:
    """The last label published at or before each event (None before the first)."""
    t_label = np.asarray(t_label, float)
    k = np.searchsorted(t_label, np.asarray(te, float), side="right") - 1
    return [labels[j] if j >= 0 else None for j in k]


def reject(te: FloatArray, t: FloatArray, gap: FloatArray, speed: FloatArray, *,
           max_gap: float, max_speed: float, min_gap: float,
           plane: list[str | None] | None = None, pre: list[str] | None = None,
           contact: list[float | None] | None = None, min_contact: float = 0.0,
           dwell: list[float | None] | None = None, min_dwell: float = 0.0) -> list[str]:
    """One reason per event ('' = kept), in time order of the events.

    ``te`` sorted; ``t`` the joint sample times (only its first and last are used); ``gap``
    and ``speed`` from ``interpolate_joints`` (``speed``: the larger of that and
    ``speed_before``); ``max_speed`` rad/s; times s. ``pre``: a reason found earlier (''
    for none); ``contact`` / ``dwell``: each force edge's contact duration and each rest's
    dwell (None: unknown, not checked). The spacing rule compares an event with the
    previous *kept* one.
    """
    reasons: list[str] = []
    last_kept = -np.inf
    for j, tj in enumerate(np.asarray(te, float)):
        c = contact[j] if contact is not None else None
        dw = dwell[j] if dwell is not None else None
        if pre is not None and pre[j]:
            r = pre[j]
        elif tj < t[0]:
            r = f"before the first joint message ({t[0] - tj:.3f} s)"
        elif tj > t[-1]:
            r = f"after the last joint message ({tj - t[-1]:.3f} s)"
        elif gap[j] > max_gap:
            r = f"in a gap of {gap[j]:.3f} s of the joint stream (limit {max_gap:g} s)"
        elif speed[j] > max_speed:
            r = (f"moving {np.degrees(speed[j]):.3g} deg/s at or just before the event "
                 f"(limit {np.degrees(max_speed):g} deg/s)")
        elif c is not None and c < min_contact:
            r = (f"a contact of only {c:.3f} s: the force fell below the release level "
                 f"(minimum contact {min_contact:g} s)")
        elif dw is not None and dw < min_dwell:
            r = f"a rest of only {dw:.3f} s (minimum dwell {min_dwell:g} s)"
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
# the event finder (one for arrays and for a streamed bag)
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EventRules:
    """How touch events are found and which are kept (times s, angles rad, forces N).

    mode : 'trigger' (messages of a trigger topic), 'wrench' (force edges) or 'still'
        (the robot coming to rest)
    axis, threshold, release : force axis ('z', '-z', ...), the edge threshold and the
        level it must fall below to re-arm (default half the threshold)
    min_contact : a force edge counts when the force stays above ``release`` this long
    still_tol, still_s : a rest: every joint within ``still_tol`` for ``still_s``
    min_dwell : a rest counts when it lasts this long in all (default ``still_s``)
    max_gap : no touch between joint samples further apart
    max_speed, speed_window : no touch while a joint moves faster than ``max_speed`` at
        the event or in the ``speed_window`` s before it
    min_gap : no touch sooner than this after the previous kept one
    window : joint samples kept behind the newest one, for events stamped before they
        were received (trigger and wrench latency); older events are rejected
    plane : a fixed plane label for every touch (else the plane topic's, else none)
    """

    mode: str
    axis: str = "z"
    threshold: float = 5.0
    release: float | None = None
    min_contact: float = 0.05
    still_tol: float = float(np.radians(0.01))
    still_s: float = 0.5
    min_dwell: float | None = None
    max_gap: float = 0.1
    max_speed: float = float(np.radians(10.0))
    speed_window: float = 0.1
    min_gap: float = 0.5
    window: float = 10.0
    plane: str | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InputError(f"touch mode {self.mode!r}: use one of {', '.join(MODES)}")
        if self.axis not in AXES:
            raise InputError(f"force axis {self.axis!r}: use one of {', '.join(AXES)}")
        for name in ("threshold", "still_tol", "still_s", "max_gap", "max_speed", "window"):
            v = getattr(self, name)
            if not (np.isfinite(v) or name == "window") or not v > 0:
                raise InputError(f"{name} {v!r}: must be a positive number")
        for name in ("min_contact", "speed_window", "min_gap", "min_dwell", "release"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name} {v!r}: must be a non-negative number")
        if self.release is not None and self.release > self.threshold:
            raise InputError(f"release {self.release:g} N is above the threshold "
                             f"{self.threshold:g} N")

    @property
    def dwell(self) -> float:
        return self.still_s if self.min_dwell is None else self.min_dwell

    def kind(self) -> str:
        if self.mode == "trigger":
            return "trigger messages"
        if self.mode == "wrench":
            return (f"force rising above {self.threshold:g} N along {self.axis} for at least "
                    f"{self.min_contact:g} s")
        return (f"rests within {np.degrees(self.still_tol):g} deg for {self.still_s:g} s, "
                f"dwell at least {self.dwell:g} s")


@dataclass(frozen=True)
class TouchEvents:
    """Every touch event found, kept or rejected (times s from the bag start).

    Attributes
    ----------
    t : (m,) event times
    theta : (m, n) joint positions at the events, rad (NaN where unknown)
    reasons : (m,) '' for a kept touch, else why it was rejected
    plane : (m,) plane labels (None where unknown), or None without plane labels
    names : the joint names, in the column order of ``theta``
    kind : how the events were found ('trigger messages', ...)
    notes : what else the reader saw (skipped messages, the force range, ...)
    times : one line per topic: which time was used for its messages
    """

    t: FloatArray
    theta: FloatArray
    reasons: tuple[str, ...]
    plane: tuple[str | None, ...] | None
    names: tuple[str, ...]
    kind: str
    notes: tuple[str, ...] = field(default=())
    times: tuple[str, ...] = field(default=())

    @property
    def kept(self) -> BoolArray:
        return np.array([r == "" for r in self.reasons], dtype=bool)

    def touches(self, source: str = "") -> Touches:
        """The kept touches; pose labels 't<seconds from the bag start>'."""
        k = np.flatnonzero(self.kept)
        plane = None if self.plane is None else tuple(str(self.plane[i]) for i in k)
        return Touches(theta=self.theta[k], plane=plane,
                       pose=tuple(f"t{self.t[i]:.3f}" for i in k), source=source)


class _Finder:
    """Touch events from joint, wrench, trigger and label pieces fed in receive order."""

    def __init__(self, rules: EventRules, n: int, plane_topic: bool = False) -> None:
        self.rules = rules
        self.n = n
        self.plane_topic = plane_topic
        self.t = np.zeros(0)
        self.q = np.zeros((0, n))
        self.first_t: float | None = None
        self.ev_t: list[float] = []
        self.ev_q: list[FloatArray | None] = []
        self.ev_gap: list[float] = []
        self.ev_speed: list[float] = []
        self.ev_pre: list[str] = []
        self.ev_contact: list[float | None] = []
        self.ev_dwell: list[float | None] = []
        self.pending: list[int] = []
        self.edges = _Edges(rules.threshold, rules.release)
        self.rests = _Rests(rules.still_tol, rules.still_s)
        self.open_edge: int | None = None
        self.open_rest: dict[float, int] = {}
        self.label_t: list[float] = []
        self.labels: list[str] = []
        self.force_range = [np.inf, -np.inf]

    def _event(self, te: float) -> int:
        check_limit(MAX_TOUCHES, len(self.ev_t) + 1, "touch events in the bag")
        self.ev_t.append(te)
        self.ev_q.append(None)
        self.ev_gap.append(np.inf)
        self.ev_speed.append(0.0)
        self.ev_pre.append("")
        self.ev_contact.append(None)
        self.ev_dwell.append(None)
        self.pending.append(len(self.ev_t) - 1)
        return len(self.ev_t) - 1

    def joints(self, t: FloatArray, q: FloatArray) -> None:
        if t.size == 0:
            return
        if self.first_t is None:
            self.first_t = float(t[0])
        self.t = np.r_[self.t, t]
        self.q = np.vstack([self.q, q])
        if self.rules.mode == "still":
            for onset, dwell, ended in self.rests.feed(t, q):
                if onset is not None:
                    self.open_rest[onset] = self._event(onset)
                elif ended is not None and ended in self.open_rest:
                    self.ev_dwell[self.open_rest.pop(ended)] = dwell

    def wrench(self, t: FloatArray, x: FloatArray, component: FloatArray) -> None:
        if component.size:
            self.force_range = [min(self.force_range[0], float(component.min())),
                                max(self.force_range[1], float(component.max()))]
        for te, dur in self.edges.feed(t, x):
            if self.open_edge is not None and dur is not None and \
                    self.ev_t[self.open_edge] == te:
                self.ev_contact[self.open_edge] = dur
                self.open_edge = None
                continue
            k = self._event(te)
            self.ev_contact[k] = dur
            if dur is None:
                self.open_edge = k

    def triggers(self, t: FloatArray) -> None:
        for te in np.asarray(t, float):
            self._event(float(te))

    def plane_labels(self, t: FloatArray, labels: list[str]) -> None:
        for tt, lab in zip(np.asarray(t, float), labels, strict=True):
            if not self.labels or lab != self.labels[-1]:
                self.label_t.append(float(tt))
                self.labels.append(lab)

    def resolve(self, final: bool = False) -> None:
        """Interpolate the pending events that the joint samples now cover; keep only the
        window of joint samples behind the newest one."""
        if self.t.size:
            t_new = float(self.t[-1])
            ready = [k for k in self.pending if self.ev_t[k] <= t_new or final]
            done = set(ready)
            self.pending = [k for k in self.pending if k not in done]
            self._interpolate(ready)
            keep = self.t >= t_new - self.rules.window
            keep[-2:] = True
            self.t, self.q = self.t[keep], self.q[keep]
        elif final:
            self.pending = []

    def _interpolate(self, ready: list[int]) -> None:
        if not ready:
            return
        assert self.first_t is not None
        te = np.array([self.ev_t[k] for k in ready])
        if self.t.size < 2:
            for k in ready:
                self.ev_pre[k] = "the joint topic has fewer than 2 usable messages"
            return
        old = (te >= self.first_t) & (te < self.t[0])
        q_e, gap, speed = interpolate_joints(self.t, self.q, te)
        before = speed_before(self.t, self.q, te, self.rules.speed_window)
        for j, k in enumerate(ready):
            if old[j]:
                self.ev_pre[k] = (f"stamped {self.t[0] - te[j]:.3f} s before the oldest joint "
                                  f"sample kept (window {self.rules.window:g} s); the message "
                                  "came late: raise the window")
            elif te[j] < self.first_t:
                self.ev_pre[k] = f"before the first joint message ({self.first_t - te[j]:.3f} s)"
            elif te[j] > self.t[-1]:
                self.ev_pre[k] = f"after the last joint message ({te[j] - self.t[-1]:.3f} s)"
            else:
                self.ev_q[k] = q_e[j]
                self.ev_gap[k] = float(gap[j])
                self.ev_speed[k] = max(float(speed[j]), float(before[j]))

    def finish(self, names: tuple[str, ...], notes: list[str], times: list[str]
               ) -> TouchEvents:
        rules = self.rules
        if rules.mode == "still":
            for onset, dwell, ended in self.rests.feed(np.zeros(0), np.zeros((0, self.n)),
                                                       final=True):
                if onset is not None:
                    self.open_rest[onset] = self._event(onset)
                elif ended is not None and ended in self.open_rest:
                    self.ev_dwell[self.open_rest.pop(ended)] = dwell
        self.resolve(final=True)
        if self.open_edge is not None and self.edges.prev is not None:  # in contact at the end
            self.ev_contact[self.open_edge] = self.edges.prev[0] - self.ev_t[self.open_edge]
        end = self.rests.finish()
        if end is not None and end[0] in self.open_rest:
            self.ev_dwell[self.open_rest.pop(end[0])] = end[1]
        if rules.mode == "wrench" and not self.ev_t and np.isfinite(self.force_range[0]):
            notes.append(f"the force along {rules.axis[-1]} ranges from "
                         f"{self.force_range[0]:.3g} to {self.force_range[1]:.3g} N")
        order = np.argsort(np.asarray(self.ev_t, float), kind="stable")
        te = np.asarray(self.ev_t, float)[order]
        theta = np.full((te.size, self.n), np.nan)
        for j, k in enumerate(order):
            qk = self.ev_q[k]
            if qk is not None:
                theta[j] = qk
        labels: list[str | None] | None = None
        if rules.plane is not None:
            labels = [rules.plane] * te.size
        elif self.label_t or self.plane_topic:
            labels = latest_labels(np.asarray(self.label_t), tuple(self.labels), te)
        first = self.first_t if self.first_t is not None else np.inf
        last = float(self.t[-1]) if self.t.size else -np.inf
        reasons = reject(
            te, np.array([first, last]), np.asarray(self.ev_gap)[order],
            np.asarray(self.ev_speed)[order], max_gap=rules.max_gap,
            max_speed=rules.max_speed, min_gap=rules.min_gap, plane=labels,
            pre=[self.ev_pre[k] for k in order],
            contact=[self.ev_contact[k] for k in order], min_contact=rules.min_contact,
            dwell=[self.ev_dwell[k] for k in order], min_dwell=rules.dwell)
        return TouchEvents(t=te, theta=theta, reasons=tuple(reasons),
                           plane=None if labels is None else tuple(labels), names=names,
                           kind=rules.kind(), notes=tuple(notes), times=tuple(times))


def drop_far(ev: TouchEvents, robot: Model | RobotDescription, robot_name: str = "",
             remove: bool = True) -> TouchEvents:
    """The events with each kept touch scored by its distance to its plane under the
    nominal model of ``robot`` (``validate.far_from_planes``, per plane label): far
    outliers become rejected events, with the distance as the reason (``remove``), or
    stay kept and are listed in the notes."""
    kept = np.flatnonzero(ev.kept)
    if kept.size < 5:
        return ev
    labels = None if ev.plane is None else [str(ev.plane[i]) for i in kept]
    far = far_from_planes(nominal_tips(robot, ev.theta[kept]), labels)
    reasons = list(ev.reasons)
    notes = list(ev.notes)
    who = f" of {robot_name}" if robot_name else ""
    for j in far.index:
        why = (f"{far.distance[j]:+.1f} mm from its plane under the nominal model{who}: a far "
               f"outlier (beyond {far.bound[j]:.1f} mm: {FAR_PLANE_Z:g} robust std of the "
               f"plane's touches and at least {FAR_PLANE_MIN_MM:g} mm)")
        if remove:
            reasons[kept[j]] = why
        else:
            notes.append(f"kept, far from its plane: the touch at t = {ev.t[kept[j]]:.3f} s: "
                         f"{why}")
    for lab in far.not_outliers:
        plane = f"plane '{lab}'" if lab else "the plane"
        notes.append(f"warning: more than {FAR_PLANE_MAX_FRACTION:.0%} of the touches of "
                     f"{plane} lie far from it under the nominal model: not outliers; check "
                     "the plane labels, the joint order and the robot (they are kept)")
    groups = labels or [""] * kept.size
    spread = []
    for lab in dict.fromkeys(groups):
        s = far.scale[groups.index(lab)]
        if np.isfinite(s):
            spread.append(f"{lab or 'the plane'} {s:.2f} mm")
    if spread:
        notes.append("plane check under the nominal model: robust spread of the touches "
                     + ", ".join(spread))
    return dataclasses.replace(ev, reasons=tuple(reasons), notes=tuple(notes))


# ---------------------------------------------------------------------------------------
# the bag: files, reader, topics
# ---------------------------------------------------------------------------------------
def bag_files(path: str | os.PathLike) -> tuple[Path, list[Path]]:
    """The bag to open (a ROS 1 file or a ROS 2 directory) and every file it consists of.

    A ``.db3``, ``.mcap`` or ``metadata.yaml`` path names its ROS 2 directory. Refused in
    one line: a missing path, and a FIFO, device or socket as the bag or as a file of the
    directory (opening one would block or read forever)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as err:
        raise InputError(f"{p}: no such bag ({err.strerror}); give a ROS 1 .bag file or a "
                         "ROS 2 bag directory") from None
    if stat.S_ISREG(st.st_mode) and (p.suffix in (".db3", ".mcap") or p.name == "metadata.yaml"):
        p = p.parent
        st = p.stat()
    if stat.S_ISDIR(st.st_mode):
        files = []
        try:
            entries = sorted(p.iterdir())
        except OSError as err:
            raise InputError(f"{p}: cannot list the bag directory ({err.strerror})") from None
        for f in entries:
            try:
                fs = f.stat()
            except OSError:
                continue
            if stat.S_ISDIR(fs.st_mode):
                continue
            if not stat.S_ISREG(fs.st_mode):
                raise InputError(f"{f}: not a regular file (a pipe, device or socket) in the "
                                 "bag directory; a ROS 2 bag holds regular files only")
            files.append(f)
        meta = p / "metadata.yaml"
        if meta.is_file() and meta.stat().st_size > MAX_INPUT_MB.value * 2**20:
            raise InputError(f"{meta}: {meta.stat().st_size / 2**20:.0f} MB is no bag metadata "
                             f"(limit {MAX_INPUT_MB.value:g} MB, {MAX_INPUT_MB.env})")
        return p, files
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{p}: not a regular file (a pipe, device or socket); give a ROS 1 "
                         ".bag file or a ROS 2 bag directory on disk")
    if p.suffix != ".bag":
        raise InputError(f"{p}: a ROS 1 bag is a .bag file and a ROS 2 bag a directory (with "
                         "metadata.yaml); rename the file or give the directory")
    return p, [p]


def _open(path: Path) -> Any:
    try:
        from rosbags.highlevel import AnyReader  # optional dependency
        from rosbags.typesys import Stores, get_typestore  # optional dependency
    except ImportError:
        raise InputError("reading bags needs the rosbags package: pip install "
                         "'planecal[ros]' (or pip install rosbags)") from None
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as err:  # noqa: BLE001 - anything rosbags raises on a corrupt bag
        raise InputError(f"{path}: not a readable ROS 1 bag or ROS 2 bag directory "
                         f"({short_error(err)})") from err
    return reader


def _guarded(it: Iterator[Any], where: str) -> Iterator[Any]:
    """The items of a rosbags iterator; whatever it raises on a corrupt bag as one line."""
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as err:  # noqa: BLE001 - only rosbags' code runs in next()
            raise InputError(f"{where}: cannot read the bag: it is truncated or corrupt "
                             f"({short_error(err)})") from err
        yield item


@dataclass(frozen=True)
class _Topics:
    joints: list[Any]
    trigger: list[Any]
    wrench: list[Any]
    plane: list[Any]

    def all(self) -> list[Any]:
        return self.joints + self.trigger + self.wrench + self.plane


def _topics(reader: Any, where: str, joints: str, trigger: str | None, wrench: str | None,
            plane: str | None) -> _Topics:
    topics: dict[str, set[str]] = {}
    for c in reader.connections:
        topics.setdefault(c.topic, set()).add(c.msgtype)
    wanted = {"joints": (joints, (JOINT_STATE,)), "trigger": (trigger, None),
              "wrench": (wrench, (WRENCH_STAMPED, WRENCH)), "plane": (plane, (STRING,))}
    out: dict[str, list[Any]] = {}
    for what, (topic, types) in wanted.items():
        out[what] = []
        if topic is None:
            continue
        if topic not in topics:
            have = ", ".join(f"{k} ({', '.join(sorted(v))})"
                             for k, v in sorted(topics.items())) or "none"
            raise InputError(f"{where}: no topic {topic} (the {what} topic); the bag has "
                             f"{have[:400]}")
        if types is not None and not topics[topic] <= set(types):
            raise InputError(f"{where}: topic {topic} has type "
                             f"{', '.join(sorted(topics[topic]))}; the {what} topic must be "
                             f"{' or '.join(types)}")
        out[what] = [c for c in reader.connections if c.topic == topic]
    return _Topics(**out)


def chain_names(robot: Model | RobotDescription | None) -> tuple[str, ...] | None:
    """The joint names a robot description gives (URDF joints, DH ``name:`` keys)."""
    if isinstance(robot, RobotDescription):
        return joint_names(robot)
    return None


def _joint_sets(reader: Any, conns: list[Any], where: str) -> dict[tuple[str, ...], int]:
    """The joint name sets of the first ``_PEEK`` joint messages, with their counts."""
    sets: dict[tuple[str, ...], int] = {}
    dec = Decoder(reader, "joints", where=where)
    it = _guarded(iter(reader.messages(connections=conns)), where)
    for k, (conn, _, raw) in enumerate(it):
        if k >= _PEEK:
            break
        names = tuple(str(s) for s in dec.deserialize(raw, conn.msgtype).name)
        sets[names] = sets.get(names, 0) + 1
    return sets


def _choose_names(sets: dict[tuple[str, ...], int], names: tuple[str, ...] | None,
                  robot: Model | RobotDescription | None, where: str
                  ) -> tuple[tuple[str, ...], str]:
    """The joints to read, in chain order, and how they were chosen."""
    n = robot.n_joints if robot is not None else None
    if names:
        if len(set(names)) != len(names):
            raise InputError(f"--names {','.join(names)}: a joint is named twice")
        if n is not None and len(names) != n:
            raise InputError(f"--names gives {len(names)} joints, the robot has {n}")
        return tuple(names), "joints matched by name (--names)"
    from_robot = chain_names(robot)
    if from_robot:
        return from_robot, "joints matched by name (the robot's joint names)"

    def show(s: tuple[str, ...]) -> str:
        return "[" + ", ".join(printable(x) for x in s) + f"] ({sets[s]} messages)"

    cands = [s for s in sets if s and (n is None or len(s) == n)]
    if len(cands) == 1 and (len(sets) == 1 or n is not None):
        why = ("the robot names no joints" if robot is not None else "no --names or --robot")
        return cands[0], (f"joint order as published ({why}: check it, or give --names in "
                          "chain order)")
    seen = "; ".join(show(s) for s in sets) or "no joint names"
    if n is not None and not cands:
        raise InputError(f"{where}: no joint message has the robot's {n} joints; the "
                         f"messages name {seen[:400]}; give --names J1,...,J{n}")
    raise InputError(f"{where}: the joint topic carries several joint sets: {seen[:400]}; "
                     "give --names J1,...,Jn (in chain order) or a --robot that names its "
                     "joints")


@dataclass
class _Stream:
    """The time source of one topic, and what was seen on it."""

    topic: str
    mode: str  # 'header' or 'bag'
    monotone: bool
    count: int = 0
    unstamped: int = 0
    stamped: int = 0
    nonfinite: int = 0
    duplicates: int = 0
    last_ns: int | None = None
    last_kept: int | None = None
    latency: list[float] = field(default_factory=list)

    def times(self, stamps: IntArray, bag_ns: IntArray, where: str) -> IntArray:
        """The time (ns) of each used message; refuses stamps going backwards."""
        self.count += stamps.size
        if self.mode == "bag":
            t = bag_ns
        else:
            set_ = stamps != 0
            self.stamped += int(set_.sum())
            self.unstamped += int((~set_).sum())
            t = np.where(set_, stamps, bag_ns)
            if len(self.latency) < 4096 and set_.any():
                self.latency += ((bag_ns[set_] - stamps[set_]) * 1e-9).tolist()[:4096]
        if self.monotone and t.size:
            prev = np.r_[self.last_ns if self.last_ns is not None else t[0], t[:-1]]
            back = np.flatnonzero(t < prev)
            if back.size:
                i = int(back[0])
                raise InputError(
                    f"{where}: topic {self.topic}: the message times go back "
                    f"{(prev[i] - t[i]) * 1e-9:.6g} s in receive order ({back.size} time(s) "
                    "in this part of the bag): the stamps are not in time order (a clock jump "
                    "or several publishers); use --time bag for the receive times")
            self.last_ns = int(t[-1])
        return t

    def statement(self, msgtype: str, has_stamp: bool) -> str:
        if self.mode == "bag":
            return f"{self.topic}: bag (receive) times (--time bag)"
        if not has_stamp:
            return f"{self.topic}: bag (receive) times ({msgtype} has no stamp)"
        lat = (f", received {np.median(self.latency) * 1e3:.3g} ms after them (median)"
               if self.latency else "")
        line = f"{self.topic}: header stamps{lat}"
        if self.unstamped:
            line += (f"; {self.unstamped} of {self.count} messages had no stamp (zero): "
                     "their bag times were used")
        return line


# ---------------------------------------------------------------------------------------
# bag -> touches (streaming), bag -> arrays
# ---------------------------------------------------------------------------------------
def _count(topics: _Topics, where: str) -> int:
    total = int(sum(int(getattr(c, "msgcount", 0) or 0) for c in topics.all()))
    check_limit(MAX_BAG_MESSAGES, total, f"{where}: the topics read hold {total} messages")
    return total


def _batches(reader: Any, topics: _Topics, where: str, total: int,
             progress: Callable[[int], object] | None
             ) -> Iterator[dict[int, tuple[list[bytes], list[int]]]]:
    """Batches of raw messages per connection id, in receive order."""
    bufs: dict[int, tuple[list[bytes], list[int]]] = {}
    n = 0
    flushed = 0
    cap = MAX_BAG_MESSAGES.value
    try:  # (not _guarded: a generator per message costs 0.3 us; the loop body is plain)
        for conn, bag_ns, raw in reader.messages(connections=topics.all()):
            if len(raw) > MAX_MESSAGE_BYTES:
                raise InputError(f"{where}: a {len(raw)}-byte message on {conn.topic} (limit "
                                 f"{MAX_MESSAGE_BYTES} bytes): not a joint, force or trigger "
                                 "message")
            buf = bufs.get(conn.id)
            if buf is None:
                buf = bufs[conn.id] = ([], [])
            buf[0].append(raw)
            buf[1].append(bag_ns)
            n += 1
            if n - flushed >= BATCH:
                if n > cap:
                    check_limit(MAX_BAG_MESSAGES, n, f"{where}: the topics read hold more "
                                f"than {total} messages")
                if progress is not None:
                    progress(n - flushed)
                flushed = n
                yield bufs
                bufs = {}
    except PlanecalError:
        raise
    except Exception as err:  # noqa: BLE001 - what rosbags raises on a corrupt bag
        raise InputError(f"{where}: cannot read the bag: it is truncated or corrupt "
                         f"({short_error(err)})") from err
    if progress is not None and n > flushed:
        progress(n - flushed)
    yield bufs


@dataclass
class _Roles:
    """The decoders and time sources of the topics read, and the joint bookkeeping."""

    reader: Any
    topics: _Topics
    names: tuple[str, ...]
    time: str
    where: str
    joints: Decoder = field(init=False)
    others: dict[str, Decoder] = field(init=False)
    streams: dict[str, _Stream] = field(init=False)
    start: int = 0

    def __post_init__(self) -> None:
        self.joints = Decoder(self.reader, "joints", self.names, self.where)
        self.others = {"trigger": Decoder(self.reader, "stamp", where=self.where),
                       "wrench": Decoder(self.reader, "wrench", where=self.where),
                       "plane": Decoder(self.reader, "label", where=self.where)}
        self.streams = {}
        for role in ("joints", "trigger", "wrench", "plane"):
            conns = getattr(self.topics, role)
            if conns:
                self.streams[role] = _Stream(conns[0].topic, self.time,
                                             monotone=role in ("joints", "wrench"))
        self.start = int(self.reader.start_time)

    def secs(self, ns: IntArray) -> FloatArray:
        return (ns - self.start).astype(np.float64) * 1e-9

    def batch(self, bufs: dict[int, tuple[list[bytes], list[int]]]
              ) -> dict[str, tuple[FloatArray, Any]]:
        """The decoded batch: role -> (times s, values), in receive order per role."""
        out: dict[str, tuple[FloatArray, Any]] = {}
        for role in ("joints", "wrench", "trigger", "plane"):
            conns = [c for c in getattr(self.topics, role) if c.id in bufs]
            if not conns:
                continue
            stream = self.streams[role]
            parts = []
            for c in conns:
                raws, bag = bufs[c.id]
                parts.append(self._decode(role, c, raws, np.asarray(bag, dtype=np.int64)))
            vals: Any
            if len(parts) > 1:  # several connections (ROS 1 publishers): receive order
                bag_all = np.concatenate([p[0] for p in parts])
                order = np.argsort(bag_all, kind="stable")
                bag_ns = bag_all[order]
                stamps = np.concatenate([p[1] for p in parts])[order]
                if role == "plane":
                    flat = [v for p in parts for v in p[2]]
                    vals = [flat[i] for i in order]
                else:
                    vals = np.vstack([p[2] for p in parts])[order]
            else:
                bag_ns, stamps, vals = parts[0]
            t = stream.times(stamps, bag_ns, f"{self.where}")
            if role in ("joints", "wrench"):
                t, vals = self._clean(role, t, vals)
            out[role] = (self.secs(t), vals)
        return out

    def _decode(self, role: str, conn: Any, raws: list[bytes], bag_ns: IntArray
                ) -> tuple[IntArray, IntArray, Any]:
        stream = self.streams[role]
        if role == "plane":
            dec = self.others["plane"]
            labels = [str(dec.deserialize(r, conn.msgtype).data) for r in raws]
            return bag_ns, np.zeros(bag_ns.size, dtype=np.int64), labels
        if role == "trigger" and stream.mode == "bag":  # no need to decode a trigger
            return bag_ns, np.zeros(bag_ns.size, dtype=np.int64), np.zeros((bag_ns.size, 0))
        dec = self.joints if role == "joints" else self.others[role]
        stamps, values, used = dec.decode(conn, raws)
        return bag_ns[used], stamps[used], values[used]

    def _clean(self, role: str, t: IntArray, vals: FloatArray) -> tuple[IntArray, FloatArray]:
        """Leave out non-finite (and, for joints, absurd) values and repeated times."""
        stream = self.streams[role]
        ok = np.all(np.isfinite(vals), axis=1)
        if role == "joints":
            ok &= np.all(np.abs(np.where(np.isfinite(vals), vals, 0.0)) <= MAX_ABS_POSITION,
                         axis=1)
        stream.nonfinite += int((~ok).sum())
        t, vals = t[ok], vals[ok]
        last = -(2**62) if stream.last_kept is None else stream.last_kept
        fresh = t != np.r_[last, t[:-1]]
        stream.duplicates += int((~fresh).sum())
        if t.size:
            stream.last_kept = int(t[-1])
        return t[fresh], vals[fresh]

    def notes(self) -> list[str]:
        out = []
        j = self.streams["joints"]
        if self.joints.other_sets:
            sets = "; ".join("[" + ", ".join(printable(x) for x in s) + f"] ({k})"
                             for s, k in list(self.joints.other_sets.items())[:4])
            out.append(f"{sum(self.joints.other_sets.values())} joint messages without the "
                       f"chain's joints skipped (they name {sets})")
        if j.nonfinite:
            out.append(f"{j.nonfinite} joint messages with a non-finite position or one beyond "
                       f"+-{MAX_ABS_POSITION:g} left out")
        if j.duplicates:
            out.append(f"{j.duplicates} joint messages repeating the time of the previous one "
                       "left out")
        w = self.streams.get("wrench")
        if w is not None and w.nonfinite:
            out.append(f"{w.nonfinite} wrench messages with a non-finite force left out")
        if w is not None and w.duplicates:
            out.append(f"{w.duplicates} wrench messages repeating the time of the previous "
                       "one left out")
        return out

    def times(self) -> list[str]:
        out = []
        for role, s in self.streams.items():
            conns = getattr(self.topics, role)
            dec = self.joints if role == "joints" else self.others[role]
            stampless = role == "plane" or all(c.id in dec.stampless for c in conns)
            out.append(s.statement(conns[0].msgtype, not stampless))
        return out


def touches_from_bag(path: str | os.PathLike, joints: str, rules: EventRules, *,
                     names: tuple[str, ...] | None = None,
                     robot: Model | RobotDescription | None = None,
                     trigger: str | None = None, wrench: str | None = None,
                     plane: str | None = None, time: str = "header",
                     progress: Callable[[int], object] | None = None,
                     total: Callable[[int], object] | None = None,
                     outliers: str = "remove") -> TouchEvents:
    """Stream a ROS 1 or ROS 2 bag and find its touch events (module docstring).

    Parameters
    ----------
    path : a ROS 1 .bag file, a ROS 2 bag directory (or a file of it)
    joints : the sensor_msgs/JointState topic
    rules : EventRules (mode and limits)
    names : the joints to read, in chain order (default: the robot's joint names, else the
        one joint set on the topic)
    robot : Model or RobotDescription: names its joints (a description) and, with 5 or more
        touches per plane, drops far outliers under its nominal model (``drop_far``;
        ``outliers='report'`` keeps them and lists them in the notes)
    trigger, wrench, plane : the trigger, wrench and plane-label topics
    time : 'header' (stamps where set) or 'bag' (receive times)
    progress : called with the number of messages read since the last call
    total : called once with the number of messages to read (before reading)
    """
    if time not in ("header", "bag"):
        raise InputError(f"time source {time!r}: use 'header' or 'bag'")
    if outliers not in ("remove", "report"):
        raise InputError(f"outliers {outliers!r}: use 'remove' or 'report'")
    if rules.mode == "trigger" and trigger is None:
        raise InputError("mode 'trigger' needs a trigger topic")
    if rules.mode == "wrench" and wrench is None:
        raise InputError("mode 'wrench' needs a wrench topic")
    src, _ = bag_files(path)
    where = str(path)
    reader = _open(src)
    try:
        topics = _topics(reader, where, joints, trigger, wrench, plane)
        if rules.mode != "trigger":
            topics = dataclasses.replace(topics, trigger=[])
        if rules.mode != "wrench":
            topics = dataclasses.replace(topics, wrench=[])
        count = _count(topics, where)
        if total is not None:
            total(count)
        sets = _joint_sets(reader, topics.joints, f"{where}: {joints}")
        if not sets:
            raise InputError(f"{where}: {joints}: the joint topic has no messages")
        chosen, how = _choose_names(sets, names, robot, f"{where}: {joints}")
        roles = _Roles(reader, topics, chosen, time, where)
        finder = _Finder(rules, len(chosen), plane_topic=plane is not None)
        got = 0
        for bufs in _batches(reader, topics, where, count, progress):
            batch = roles.batch(bufs)
            if "joints" in batch:
                t, q = batch["joints"]
                got += t.size
                finder.joints(t, q)
            if "wrench" in batch:
                t, f = batch["wrench"]
                finder.wrench(t, axis_component(f, rules.axis),
                              f[:, "xyz".index(rules.axis[-1])])
            if "trigger" in batch:
                finder.triggers(batch["trigger"][0])
            if "plane" in batch:
                t, labels = batch["plane"]
                finder.plane_labels(t, [str(s).strip() for s in labels])
            finder.resolve()
    finally:
        reader.close()
    if got == 0:
        seen = ", ".join(sorted({printable(nm) for s in [*sets, *roles.joints.other_sets]
                                 for nm in s})) or "none"
        raise InputError(f"{where}: {joints}: no joint message has all of the joints "
                         f"{', '.join(map(printable, chosen))}; the messages name "
                         f"{seen[:400]}")
    notes = [how + ": " + ", ".join(map(printable, chosen))] + roles.notes()
    if rules.mode == "still" and robot is None:
        notes.append("rests are not checked against a plane without --robot: a pause that "
                     "is not a touch is kept (give --robot)")
    ev = finder.finish(chosen, notes, roles.times())
    if robot is not None:
        ev = drop_far(ev, robot, getattr(robot, "name", ""), remove=outliers == "remove")
    return ev


# ---------------------------------------------------------------------------------------
# arrays in memory (small bags, the Python API)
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
    notes, times : what the reader saw, and which time each topic's messages have.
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
    notes: tuple[str, ...] = ()
    times: tuple[str, ...] = ()


def read_bag(path: str | os.PathLike, joints: str, *, names: tuple[str, ...] | None = None,
             trigger: str | None = None, wrench: str | None = None, plane: str | None = None,
             time: str = "header", robot: Model | RobotDescription | None = None
             ) -> BagStreams:
    """Read the joint, trigger, wrench and plane topics of a ROS 1 or ROS 2 bag into
    arrays (the whole bag in memory: for long sessions use ``touches_from_bag``).

    ``names``: the joints wanted, in this order (default: the robot's joint names, else
    the one joint set on the topic); messages name their joints and are matched by name.
    ``time``: 'header' (a message's stamp when set, else its bag time) or 'bag'.
    """
    if time not in ("header", "bag"):
        raise InputError(f"time source {time!r}: use 'header' or 'bag'")
    src, _ = bag_files(path)
    where = str(path)
    reader = _open(src)
    parts: dict[str, list[tuple[FloatArray, Any]]] = {}
    try:
        topics = _topics(reader, where, joints, trigger, wrench, plane)
        count = _count(topics, where)
        sets = _joint_sets(reader, topics.joints, f"{where}: {joints}")
        if not sets:
            raise InputError(f"{where}: {joints}: the joint topic has no messages")
        chosen, how = _choose_names(sets, names, robot, f"{where}: {joints}")
        roles = _Roles(reader, topics, chosen, time, where)
        for bufs in _batches(reader, topics, where, count, None):
            for role, item in roles.batch(bufs).items():
                parts.setdefault(role, []).append(item)
    finally:
        reader.close()

    def cat(role: str) -> tuple[FloatArray, Any] | None:
        if role not in parts:
            return None
        t = np.concatenate([p[0] for p in parts[role]])
        if role == "plane":
            return t, [s for p in parts[role] for s in p[1]]
        return t, np.vstack([p[1] for p in parts[role]])

    jt = cat("joints")
    if jt is None or jt[0].size == 0:
        raise InputError(f"{where}: {joints}: no joint message has all of the joints "
                         f"{', '.join(map(printable, chosen))}")
    out = BagStreams(t=jt[0], q=jt[1], names=chosen,
                     skipped=sum(roles.joints.other_sets.values()), start_ns=roles.start,
                     notes=tuple([how] + roles.notes()), times=tuple(roles.times()))
    if trigger is not None:
        tr = cat("trigger")
        out = dataclasses.replace(out, trigger_t=np.sort(tr[0]) if tr else np.zeros(0))
    if wrench is not None:
        wr = cat("wrench")
        out = dataclasses.replace(out, wrench_t=wr[0] if wr else np.zeros(0),
                                  force=wr[1] if wr else np.zeros((0, 3)))
    if plane is not None:
        pl = cat("plane")
        out = dataclasses.replace(
            out, plane_t=pl[0] if pl else np.zeros(0),
            plane_labels=tuple(str(s).strip() for s in pl[1]) if pl else ())
    return out


def touch_events(s: BagStreams, *, mode: str, axis: str = "z", threshold: float = 5.0,
                 still_tol: float = np.radians(0.01), still_s: float = 0.5,
                 plane: str | None = None, max_gap: float = 0.1,
                 max_speed: float = np.radians(10.0), min_gap: float = 0.5,
                 rules: EventRules | None = None) -> TouchEvents:
    """Find the touch events of ``mode`` ('trigger', 'wrench', 'still') in the streams.

    ``still_tol`` and ``max_speed`` in rad and rad/s; ``plane`` a fixed label, else the
    plane topic's latest label (when read), else none. ``rules`` (EventRules) replaces the
    keyword options with every rule (minimum contact and dwell, the speed window, ...).
    """
    if rules is None:
        rules = EventRules(mode=mode, axis=axis, threshold=threshold, still_tol=still_tol,
                           still_s=still_s, plane=plane, max_gap=max_gap,
                           max_speed=max_speed, min_gap=min_gap)
    if s.t.size < 2:
        raise InputError("the joint topic has fewer than 2 usable messages")
    if rules.mode == "trigger" and s.trigger_t is None:
        raise InputError("mode 'trigger' needs the trigger topic read")
    if rules.mode == "wrench":
        if s.wrench_t is None or s.force is None:
            raise InputError("mode 'wrench' needs the wrench topic read")
        if s.wrench_t.size < 2:
            raise InputError("the wrench topic has fewer than 2 messages")
    finder = _Finder(dataclasses.replace(rules, window=np.inf), s.q.shape[1],
                     plane_topic=s.plane_t is not None)
    finder.joints(s.t, s.q)
    if rules.mode == "wrench" and s.wrench_t is not None and s.force is not None:
        finder.wrench(s.wrench_t, axis_component(s.force, rules.axis),
                      s.force[:, "xyz".index(rules.axis[-1])])
    if rules.mode == "trigger" and s.trigger_t is not None:
        finder.triggers(s.trigger_t)
    if s.plane_t is not None and s.plane_labels is not None:
        finder.plane_labels(s.plane_t, list(s.plane_labels))
    return finder.finish(s.names, list(s.notes), list(s.times))
