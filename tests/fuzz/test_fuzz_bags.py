"""Fuzzing ``touches-from-bag`` (issue 26, item 3): corrupt bytes and hostile contents.

Two kinds of examples, each run in-process through ``harness.run_cli`` (exit 0 or 2, no
traceback, one line on exit 2, no warning text, bounded time and memory, every input file
unchanged):

- ``test_fuzz_bag_bytes``: a good ROS 1 bag, ROS 2 sqlite3 or MCAP bag with its bytes
  mutated (truncated, flipped, zeroed, spliced) or, for ROS 2, its ``metadata.yaml``
  mutated line by line;
- ``test_fuzz_bag_contents``: bags written with rosbags from drawn contents: non-finite
  and absurd joint positions and forces, duplicate, empty, hostile (newline, comma,
  control, long) joint names and plane labels, stamps unset, out of order or huge, and
  hostile option values.

A run that exits 0 must have written a touch CSV that planecal reads back, with finite
joints and pose labels that are times. The byte mutations bound the resident memory (the
process's peak RSS may not grow by more than ``MAX_MB``), not the traced one: a corrupt
length field makes rosbags call ``file.read(n)`` with n in gigabytes, which CPython
allocates up front and shrinks to the bytes that are there (7 GB traced, 10 MB resident
for ``read(7e9)`` of a 3 KB file), and which fails with a ``MemoryError`` (one line) where
the system refuses the allocation. ``make test`` runs a fixed small budget
(derandomized); ``make fuzz`` sets ``PLANECAL_FUZZ_EXAMPLES``.
"""

from __future__ import annotations

import resource
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from harness import fuzz, run_cli, warm
from hypothesis import given
from hypothesis import strategies as st
from strategies import FLOAT_VALUES, mutated_lines

from bagtools import Bag
from planecal.data.io import read_touches

pytest.importorskip("rosbags", reason="rosbags not installed (pip install rosbags)")

MAX_SECONDS = 300.0
"""Wall time of one run: a hang guard only (a run takes about 1 s of CPU; the machine may
be loaded many times over)."""
MAX_MB = 400.0


NAMES = ("j1", "j2", "j3", "j4", "j5", "j6")
MODES = {
    "trigger": ["--trigger", "/trigger"],
    "wrench": ["--wrench", "/ft", "--axis=-z"],
    "still": ["--still-deg", "0.01", "--still-s", "0.3"],
}


def _good(ros) -> Bag:
    rng = np.random.default_rng(0)
    poses = np.radians(rng.uniform(-60, 60, size=(3, 6)))
    bag = Bag(ros=ros)
    t0, prev = 0.0, poses[0] + 0.1
    for p in poses:
        for tt in np.arange(0, 1.0, 0.02):
            q = prev + (0.5 - 0.5 * np.cos(np.pi * tt)) * (p - prev)
            bag.add("/joint_states", t0 + tt + 0.005, bag.joint_state(t0 + tt, NAMES, q))
        for tt in np.arange(1.0, 2.0, 0.02):
            bag.add("/joint_states", t0 + tt + 0.005, bag.joint_state(t0 + tt, NAMES, p))
        bag.add("/trigger", t0 + 1.5, bag.trigger("Header", t0 + 1.49))
        for tt in np.arange(0, 2.0, 0.01):
            f = -20.0 if 1.2 <= tt < 1.8 else 0.0
            bag.add("/ft", t0 + tt + 0.001, bag.wrench(t0 + tt, (0.0, 0.0, f)))
        t0, prev = t0 + 2.0, p
    bag.add("/plane", 0.0, bag.string("table"))
    return bag


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    warm()
    d = tmp_path_factory.mktemp("bags")
    _good(1).write(d / "good.bag")
    _good(2).write(d / "good_r2")
    _good("mcap").write(d / "good_mcap")
    for name in ("good.bag", "good_r2", "good_mcap"):  # each works before it is mutated
        o = run_cli(["touches-from-bag", d / name, "--joints", "/joint_states",
                     *MODES["trigger"], "--out", d / f"{name}.csv"], [d / name])
        assert o.code == 0 and read_touches(d / f"{name}.csv", 6).count == 3, o.err
    return d


def _check_output(o, out: Path) -> None:
    """Exit 0 wrote a CSV that reads back with finite joints and time pose labels."""
    if o.code != 0:
        assert not out.exists(), f"exit {o.code} but {out} was written"
        return
    got = read_touches(out, None)
    assert got.count >= 1 and np.isfinite(got.theta).all()
    for p in got.pose or ():
        assert p.startswith("t") and np.isfinite(float(p[1:])), p


@st.composite
def mutated_bytes(draw, raw: bytes) -> bytes:
    b = bytearray(raw)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "flip", "zero", "splice", "insert"]))
        if not b:
            break
        i = draw(st.integers(0, len(b) - 1))
        if op == "truncate":
            del b[i:]
        elif op == "flip":
            for _ in range(draw(st.integers(1, 8))):
                j = draw(st.integers(0, len(b) - 1))
                b[j] = draw(st.integers(0, 255))
        elif op == "zero":
            n = draw(st.integers(1, 64))
            b[i:i + n] = bytes(len(b[i:i + n])) if draw(st.booleans()) \
                else b"\xff" * len(b[i:i + n])
        elif op == "splice":  # a copy of another span over this one
            j = draw(st.integers(0, len(b) - 1))
            n = draw(st.integers(1, 256))
            b[i:i + n] = b[j:j + n]
        else:
            b[i:i] = draw(st.binary(min_size=1, max_size=32))
    return bytes(b)


def test_fuzz_bag_bytes(base):
    raws = {"good.bag": (base / "good.bag").read_bytes()}
    for name in ("good_r2", "good_mcap"):
        f = next(p for p in (base / name).iterdir() if p.suffix in (".db3", ".mcap"))
        raws[name] = f.read_bytes()
    meta = (base / "good_r2" / "metadata.yaml").read_text()

    @fuzz(10)
    @given(st.sampled_from(["good.bag", "good_r2", "good_mcap", "metadata"]), st.data(),
           st.sampled_from(sorted(MODES)))
    def check(which, data, mode):
        d = Path(tempfile.mkdtemp(prefix="case_", dir=base))
        if which == "good.bag":
            bag = d / "run.bag"
            bag.write_bytes(data.draw(mutated_bytes(raws[which])))
        else:
            src = base / ("good_r2" if which == "metadata" else which)
            bag = d / "run_r2"
            shutil.copytree(src, bag)
            if which == "metadata":
                (bag / "metadata.yaml").write_text(data.draw(mutated_lines(meta)))
            else:
                f = next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))
                f.write_bytes(data.draw(mutated_bytes(raws[which])))
        out = d / "t.csv"
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        o = run_cli(["touches-from-bag", bag, "--joints", "/joint_states", *MODES[mode],
                     "--out", out], [bag], max_seconds=MAX_SECONDS, trace=False)
        grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
        assert grown <= MAX_MB, f"{o.argv}: the peak RSS grew by {grown:.0f} MB"
        _check_output(o, out)
        shutil.rmtree(d, ignore_errors=True)

    check()


HOSTILE_NAMES = ["", " ", "j\n1", "a,b", "j\r", "\x00", "\u2028", "é", "x" * 300, "#",
                 '"q"', "j1", "q1", "plane"]
HOSTILE_LABELS = ["table", "", "ta,ble", "t\nq1,q2", "\t", "#x", "é", "x" * 500, " shelf "]
NUMBERS = [0.0, 0.5, -0.5, 3.0, np.nan, np.inf, -np.inf, 1e300, -1e300, 1e-320, 999.0,
           1001.0, 2 * np.pi]


@st.composite
def bag_contents(draw):
    ros = draw(st.sampled_from([1, 2, "mcap"]))
    bag = Bag(ros=ros)
    n = draw(st.integers(0, 250))
    names = list(NAMES)
    if draw(st.booleans()):
        for _ in range(draw(st.integers(1, 3))):
            names[draw(st.integers(0, 5))] = draw(st.sampled_from(HOSTILE_NAMES))
    rate = draw(st.sampled_from([0.004, 0.01, 0.05, 0.2]))
    spoil = draw(st.floats(0, 0.2))
    stamp_mode = draw(st.sampled_from(["ok", "ok", "zero", "jump", "huge", "shuffle"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    t = np.arange(n) * rate
    q = np.cumsum(rng.normal(scale=0.002, size=(n, 6)), axis=0)
    if n:
        q[(t % 2) > 1.0] = q[0]  # rests
    for k in range(n):
        qq = q[k].copy()
        if rng.random() < spoil:
            qq[rng.integers(6)] = draw(st.sampled_from(NUMBERS))
        stamp = {"ok": t[k], "zero": None if rng.random() < 0.5 else t[k],
                 "jump": t[k] - (5.0 if n // 3 < k < n // 2 else 0.0),
                 "huge": t[k] + (1e8 if rng.random() < 0.1 else 0.0),
                 "shuffle": t[k] + rng.normal(scale=rate)}[stamp_mode]
        nm = names if rng.random() > 0.05 else names[:3]
        bag.add("/joint_states", t[k] + 0.003, bag.joint_state(stamp, nm, qq[:len(nm)]))
    for _ in range(draw(st.integers(0, 6))):
        tt = draw(st.floats(-1, max(1.0, n * rate + 1)))
        kind = draw(st.sampled_from(["Header", "Time", "PointStamped", "Bool"]))
        bag.add("/trigger", max(tt, 0.0), bag.trigger(kind, draw(
            st.sampled_from([tt, None, tt - 20.0, tt + 0.01]))))
    fs = draw(st.sampled_from([0.0, 0.005, 0.02]))
    if fs:
        tw = np.arange(0, n * rate, fs)
        fz = np.where((tw % 2) > 1.2, -20.0, 0.0)
        for j, tt in enumerate(tw):
            f = [0.0, 0.0, fz[j]]
            if rng.random() < spoil:
                f[rng.integers(3)] = draw(st.sampled_from(NUMBERS))
            bag.add("/ft", tt + 0.001, bag.wrench(tt, f))
    for _ in range(draw(st.integers(0, 3))):
        bag.add("/plane", draw(st.floats(0, max(1.0, n * rate))),
                bag.string(draw(st.sampled_from(HOSTILE_LABELS))))
    return bag


OPTION_VALUES = [("--threshold-n", FLOAT_VALUES), ("--max-gap-s", FLOAT_VALUES),
                 ("--max-speed-deg-s", FLOAT_VALUES), ("--min-gap-s", FLOAT_VALUES),
                 ("--window-s", FLOAT_VALUES), ("--min-contact-s", FLOAT_VALUES),
                 ("--min-dwell-s", FLOAT_VALUES), ("--speed-window-s", FLOAT_VALUES),
                 ("--names", ["j1,j2,j3,j4,j5,j6", "j6,j5,j4,j3,j2,j1", "j1", "", ",,",
                              "j1,j1,j2,j3,j4,j5"]),
                 ("--robot", ["puma560", "ur5", "kuka_kr16"]),
                 ("--plane", ["table", "", "a,b", " "]), ("--plane-topic", ["/plane"]),
                 ("--time", ["bag", "header"]), ("--outliers", ["report", "remove"])]


def test_fuzz_bag_contents(base):
    @fuzz(10)
    @given(bag_contents(), st.sampled_from(sorted(MODES)),
           st.lists(st.sampled_from(OPTION_VALUES), max_size=3, unique_by=lambda x: x[0]),
           st.data())
    def check(bag, mode, options, data):
        d = Path(tempfile.mkdtemp(prefix="case_", dir=base))
        try:
            path = bag.write(d / ("run.bag" if bag.ros == 1 else "run"))
        except Exception as err:  # noqa: BLE001 - rosbags cannot write this content
            raise AssertionError(f"rosbags cannot write it: {err!r}") from err  # a test bug
        argv = ["touches-from-bag", path, "--joints", "/joint_states", *MODES[mode]]
        given_opts = {opt for opt, _ in options}
        for opt, values in options:
            if opt == "--plane-topic" and "--plane" in given_opts:
                continue
            argv += [opt, data.draw(st.sampled_from(values))]
        out = d / "t.csv"
        o = run_cli([*argv, "--out", out], [path], max_seconds=MAX_SECONDS, max_mb=MAX_MB)
        _check_output(o, out)
        shutil.rmtree(d, ignore_errors=True)

    check()
