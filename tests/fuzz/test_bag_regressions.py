"""Regressions of issue 26, bags (``touches-from-bag``): each case that broke, and what is right.

Every run goes through ``harness.run_cli``: exit 0 or 2, no traceback, one line on exit 2,
no warning text, inputs byte-for-byte unchanged (every file of a ROS 2 bag directory).
"""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from harness import run_cli, warm

from bagtools import Bag
from planecal.data.io import read_touches

pytest.importorskip("rosbags", reason="rosbags not installed (pip install rosbags)")

NAMES = ("j1", "j2", "j3", "j4", "j5", "j6")
HANG_S = 300.0  # wall time of one run: a hang guard only (a run is about 1 s of CPU)


def run(argv, inputs):
    """``harness.run_cli`` with the hang guard (the machine may be loaded many times over)."""
    return run_cli(argv, inputs, max_seconds=HANG_S)


def _session(ros=2, n_touch=4, joint=None, force=None, names=NAMES, label="table",
             stamps=None):
    """A small bag: rests at 4 poses (100 Hz joints), a Header trigger and a 200 Hz force
    contact in each rest, plane labels. ``joint(k, q)``, ``force(k, f)`` may spoil sample
    k; ``stamps(k, t)`` may change the joint stamps."""
    rng = np.random.default_rng(0)
    poses = np.radians(rng.uniform(-60, 60, size=(n_touch, 6)))
    bag = Bag(ros=ros)
    t0, k = 0.0, 0
    rests = []
    prev = poses[0] + 0.1
    for p in poses:
        for tt in np.arange(0, 1.0, 0.01):  # move
            q = prev + (0.5 - 0.5 * np.cos(np.pi * tt)) * (p - prev)
            ts = t0 + tt if stamps is None else stamps(k, t0 + tt)
            q = q if joint is None else joint(k, q)
            bag.add("/joint_states", t0 + tt + 0.005, bag.joint_state(ts, names, q))
            k += 1
        for tt in np.arange(1.0, 2.0, 0.01):  # rest
            ts = t0 + tt if stamps is None else stamps(k, t0 + tt)
            q = p if joint is None else joint(k, p.copy())
            bag.add("/joint_states", t0 + tt + 0.005, bag.joint_state(ts, names, q))
            k += 1
        rests.append(t0 + 1.0)
        bag.add("/trigger", t0 + 1.5, bag.trigger("Header", t0 + 1.49))
        t0, prev = t0 + 2.0, p
    bag.add("/plane", 0.0, bag.string(label))
    tw = np.arange(0.0, t0, 0.005)
    for j, tt in enumerate(tw):
        on = any(r + 0.2 <= tt < r + 0.8 for r in rests)
        f = np.array([0.0, 0.0, -20.0 if on else 0.0])
        f = f if force is None else force(j, f)
        bag.add("/ft", tt + 0.001, bag.wrench(tt, f))
    return bag, poses


def _write(bag: Bag, tmp: Path, name="b") -> Path:
    return bag.write(tmp / (f"{name}.bag" if bag.ros == 1 else name))


WRENCH = ["--joints", "/joint_states", "--wrench", "/ft", "--axis=-z"]
TRIGGER = ["--joints", "/joint_states", "--trigger", "/trigger"]


def refused(argv, inputs, *text):
    o = run(argv, inputs)
    assert o.code == 2, (o.code, o.out[-2000:], o.err)
    for t in text:
        assert t in o.err, (t, o.err)
    return o


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm()


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    d = tmp_path_factory.mktemp("good")
    bag, poses = _session(ros=2)
    _write(bag, d, "good_r2")
    bag1, _ = _session(ros=1)
    _write(bag1, d, "good")
    bagm, _ = _session(ros="mcap")
    _write(bagm, d, "good_mcap")
    return d, poses


def _copy(src: Path, tmp: Path) -> Path:
    dst = tmp / src.name
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copy(src, dst)
    return dst


def test_good_bags_work(good, tmp_path):
    d, poses = good
    for name in ("good_r2", "good.bag", "good_mcap"):
        for mode in (WRENCH, TRIGGER):
            out = tmp_path / f"{name}.csv"
            o = run(["touches-from-bag", d / name, *mode, "--out", out], [d / name])
            assert o.code == 0, o.err
            got = read_touches(out, 6)
            assert got.count == 4
            np.testing.assert_allclose(got.theta, poses, atol=1e-9)
            out.unlink()


def test_corrupt_truncated_and_empty_bags(good, tmp_path):
    """Was: a rosbags AssertionError or ReaderError traceback, exit 1."""
    d, _ = good
    rng = np.random.default_rng(1)
    cases = []
    src = d / "good.bag"
    raw = src.read_bytes()
    for cut in (0, 13, 200, len(raw) // 2, len(raw) - 7):
        p = tmp_path / f"cut{cut}.bag"
        p.write_bytes(raw[:cut])
        cases.append(p)
    for k in range(6):
        b = bytearray(raw)
        for i in rng.choice(len(b), 20, replace=False):
            b[i] = int(rng.integers(256))
        p = tmp_path / f"flip{k}.bag"
        p.write_bytes(bytes(b))
        cases.append(p)
    for name in ("good_r2", "good_mcap"):
        for k, cut in enumerate((0, 40, 0.5, -9)):
            dst = tmp_path / f"{name}_{k}"
            shutil.copytree(d / name, dst)
            data = next(f for f in dst.iterdir() if f.suffix in (".db3", ".mcap"))
            raw2 = data.read_bytes()
            n = int(len(raw2) * cut) if isinstance(cut, float) else cut
            data.write_bytes(raw2[:n])
            cases.append(dst)
    empty = tmp_path / "empty"
    empty.mkdir()
    cases.append(empty)
    meta = tmp_path / "badmeta"
    shutil.copytree(d / "good_r2", meta)
    (meta / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    cases.append(meta)
    for case in cases:
        for mode in (WRENCH, TRIGGER):
            o = run(["touches-from-bag", case, *mode, "--out", tmp_path / "x.csv"],
                        [case])
            assert o.code in (0, 2), (case, o.err)
            if o.code == 0:  # a flip that spared what is read: a correct result
                assert read_touches(tmp_path / "x.csv", 6).count >= 1
                (tmp_path / "x.csv").unlink()
            else:
                assert "x.csv" not in os.listdir(tmp_path)


def _fifo_writer(path: Path) -> threading.Thread:
    """A writer at the other end of a FIFO, so that a reader that opens it (the bug) gets
    data instead of blocking the test; ``_release`` ends it when nobody read."""
    def write():
        with open(path, "wb") as f:
            f.write(b"#ROSBAG V2.0\n" + b"\0" * 64)

    th = threading.Thread(target=write, daemon=True)
    th.start()
    return th


def _release(path: Path, th: threading.Thread) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        th.join(timeout=5)
    finally:
        os.close(fd)


def test_fifo_as_the_bag_or_in_the_folder(good, tmp_path):
    """Was: a FIFO as the bag blocked in open() forever."""
    d, _ = good
    fifo = tmp_path / "run.bag"
    os.mkfifo(fifo)
    th = _fifo_writer(fifo)
    try:
        refused(["touches-from-bag", fifo, *TRIGGER, "--out", tmp_path / "x.csv"], [],
                "not a regular file")
    finally:
        _release(fifo, th)
    folder = _copy(d / "good_r2", tmp_path)
    (folder / "metadata.yaml").unlink()
    os.mkfifo(folder / "metadata.yaml")
    th = _fifo_writer(folder / "metadata.yaml")
    try:
        refused(["touches-from-bag", folder, *TRIGGER, "--out", tmp_path / "x.csv"], [],
                "metadata.yaml: not a regular file")
    finally:
        _release(folder / "metadata.yaml", th)
    refused(["touches-from-bag", "/dev/zero", *TRIGGER, "--out", tmp_path / "x.csv"], [],
            "not a regular file")


@pytest.mark.parametrize("target", ["metadata.yaml", "db3", "folder-link", "dotdot",
                                    "hardlink"])
def test_out_inside_the_ros2_bag_folder(good, tmp_path, target):
    """Was: --out good_r2/metadata.yaml or good_r2/good_r2.db3 replaced a file of the input
    bag with the CSV, exit 0."""
    d, _ = good
    bag = _copy(d / "good_r2", tmp_path)
    db3 = next(bag.glob("*.db3"))
    if target == "metadata.yaml":
        out = bag / "metadata.yaml"
    elif target == "db3":
        out = db3
    elif target == "folder-link":
        (tmp_path / "link").symlink_to(bag, target_is_directory=True)
        out = tmp_path / "link" / db3.name
    elif target == "dotdot":
        out = bag / ".." / bag.name / "metadata.yaml"
    else:
        os.link(db3, tmp_path / "hard.db3")
        out = tmp_path / "hard.db3"
    for given in (bag, db3, bag / "metadata.yaml"):  # the bag named by its folder or a file
        refused(["touches-from-bag", given, *TRIGGER, "--out", out], [bag], "input file")


def test_non_finite_and_absurd_joints(tmp_path):
    """Was: a NaN or 1e300 joint position was written into the CSV, exit 0."""
    def spoil(k, q):
        if k in (150, 151):
            q[2] = np.nan
        if k in (350,):
            q[0] = 1e300
        if k == 555:
            q[4] = -np.inf
        return q

    bag, poses = _session(joint=spoil)
    path = _write(bag, tmp_path)
    out = tmp_path / "t.csv"
    o = run(["touches-from-bag", path, *TRIGGER, "--out", out], [path])
    assert o.code == 0, o.err
    assert "4 joint messages with a non-finite position or one beyond +-1000 left out" in o.out
    got = read_touches(out, 6)
    assert got.count == 4 and np.isfinite(got.theta).all()
    np.testing.assert_allclose(got.theta, poses, atol=1e-9)


def test_non_finite_forces(tmp_path):
    """Was: an inf force gave a touch named tnan with NaN joints; NaN forces silently lost
    1 of 4 contacts."""
    def spoil(j, f):
        if j in (40, 41, 442, 843):  # inside the first and later contacts, at an edge
            f[2] = np.inf if j == 40 else np.nan
        if j == 1240:  # the edge of the fourth contact itself
            f[:] = np.nan
        return f

    bag, poses = _session(force=spoil)
    path = _write(bag, tmp_path)
    out = tmp_path / "t.csv"
    o = run(["touches-from-bag", path, *WRENCH, "--out", out], [path])
    assert o.code == 0, o.err
    assert "wrench messages with a non-finite force left out" in o.out
    got = read_touches(out, 6)
    assert got.count == 4 and "tnan" not in (out.read_text())
    np.testing.assert_allclose(got.theta, poses, atol=1e-9)


def test_duplicate_joint_name(tmp_path):
    """Was: a joint name twice in one JointState gave q1 and q2 the same value, exit 0."""
    bag, _ = _session(names=("j1", "j1", "j3", "j4", "j5", "j6"))
    path = _write(bag, tmp_path)
    refused(["touches-from-bag", path, *TRIGGER, "--names", "j1,j3,j4,j5,j6", "--out",
             tmp_path / "x.csv"], [path], "names the joint j1 more than once")
    refused(["touches-from-bag", path, *TRIGGER, "--out", tmp_path / "x.csv"], [path],
            "names the joint j1 more than once")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("bad", ["j\nq9", "j,2", "j\r2", " j2"])
def test_hostile_joint_names_travel_quoted(tmp_path, bad):
    """Was: a joint name with a newline or comma gave a CSV planecal could not read."""
    names = ("j1", bad, "j3", "j4", "j5", "j6")
    bag, poses = _session(names=names)
    path = _write(bag, tmp_path)
    out = tmp_path / "t.csv"
    o = run(["touches-from-bag", path, *TRIGGER, "--out", out], [path])
    assert o.code == 0, o.err
    got = read_touches(out, 6)  # the CSV reads back: the name is quoted in the comment
    assert got.count == 4
    np.testing.assert_allclose(got.theta, poses, atol=1e-9)
    assert all(ln.startswith("#") for ln in out.read_text().splitlines()[:2])


@pytest.mark.parametrize("bad", ["table\nq1,q2", "ta,ble", "", "tab\tle"])
def test_hostile_plane_labels_are_refused(tmp_path, bad):
    """Was: a plane label with a newline or comma gave a CSV planecal could not read."""
    bag, _ = _session(label=bad)
    path = _write(bag, tmp_path)
    refused(["touches-from-bag", path, *TRIGGER, "--plane-topic", "/plane", "--out",
             tmp_path / "x.csv"], [path], "plane label")
    assert not (tmp_path / "x.csv").exists()
    refused(["touches-from-bag", path, *TRIGGER, "--plane", bad or " ", "--out",
             tmp_path / "x.csv"], [path], "--plane")


def test_stamps_backwards_in_receive_order(tmp_path):
    """Was: header stamps going backwards in receive order gave another pose's joints."""
    def jump(k, t):
        return t - 3.0 if 250 <= k < 400 else t  # a clock jump back for 1.5 s

    bag, poses = _session(stamps=jump)
    path = _write(bag, tmp_path)
    refused(["touches-from-bag", path, *TRIGGER, "--out", tmp_path / "x.csv"], [path],
            "go back", "--time bag")
    out = tmp_path / "t.csv"
    o = run(["touches-from-bag", path, *TRIGGER, "--time", "bag", "--out", out], [path])
    assert o.code == 0, o.err
    got = read_touches(out, 6)
    np.testing.assert_allclose(got.theta, poses, atol=1e-9)


def test_message_bound(good, tmp_path, monkeypatch):
    """Was: a 1e6-message bag took 90-100 s and 2 GB, and no limit was stated."""
    d, _ = good
    monkeypatch.setenv("PLANECAL_MAX_BAG_MESSAGES", "500")
    refused(["touches-from-bag", d / "good_r2", *WRENCH, "--out", tmp_path / "x.csv"],
            [d / "good_r2"], "above the limit of 500 messages", "PLANECAL_MAX_BAG_MESSAGES")
    assert not (tmp_path / "x.csv").exists()
