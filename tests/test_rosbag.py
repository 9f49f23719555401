"""Touches from ROS bags: event detection, interpolation, bags written with rosbags itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planecal.cli import main
from planecal.data.io import load_model, read_touches
from planecal.data.rosbag import (
    axis_component,
    interpolate_joints,
    latest_labels,
    reject,
    rising_edges,
    still_onsets,
)
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions

rosbags = pytest.importorskip("rosbags", reason="rosbags not installed (pip install rosbags)")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

NAMES = ("j1", "j2", "j3", "j4", "j5", "j6")
T0_NS = 1_700_000_000_000_000_000  # an epoch time, like a real bag


# ---------------------------------------------------------------------------------------
# pure functions
# ---------------------------------------------------------------------------------------
def test_interpolation_is_linear_and_wraps():
    t = np.array([0.0, 1.0, 2.0, 4.0])
    q = np.array([[0.0, 3.1], [1.0, -3.1], [1.0, -3.0], [3.0, -3.0]])
    qe, gap, speed = interpolate_joints(t, q, np.array([0.5, 3.0, -1.0, 4.0]))
    np.testing.assert_allclose(qe[0], [0.5, np.pi], atol=1e-12)  # 3.1 -> -3.1 the short way
    np.testing.assert_allclose(qe[1], [2.0, -3.0])
    assert np.isnan(qe[2]).all() and np.isfinite(qe[3]).all()
    np.testing.assert_allclose(gap[:2], [1.0, 2.0])
    np.testing.assert_allclose(speed[1], 1.0)


def test_rising_edges_with_hysteresis():
    t = np.arange(12.0)
    x = np.array([0, 2, 6, 4.9, 6, 10, 2, 1, 8, 8, 0, 9.0])
    te = rising_edges(t, x, 5.0)
    # 4.9 -> 6 does not re-arm (not below 2.5); 1 -> 8 does; 0 -> 9 does
    np.testing.assert_allclose(te, [1 + 3 / 4, 7 + 4 / 7, 10 + 5 / 9])
    f = np.zeros((3, 3))
    f[:, 2] = [-1.0, 2.0, -3.0]
    np.testing.assert_allclose(axis_component(f, "z"), [1, 2, 3])
    np.testing.assert_allclose(axis_component(f, "-z"), [1, -2, 3])
    with pytest.raises(Exception, match="force axis"):
        axis_component(f, "w")


def test_still_onsets_need_motion_before():
    t = np.arange(0, 10, 0.01)
    q = np.zeros((t.size, 2))
    move = (t > 2) & (t < 5)
    q[move, 0] = np.sin(t[move])  # moves 2..5 s, then rests
    q[t >= 5, 0] = np.sin(5.0)
    te = still_onsets(t, q, tol=1e-4, duration=0.5)
    assert te.size == 1 and 5.45 < te[0] < 5.56  # rest from 5 s, confirmed 0.5 s later
    assert still_onsets(t, np.zeros((t.size, 2)), 1e-4, 0.5).size == 0  # at rest throughout


def test_reasons_and_labels():
    t = np.array([0.0, 1.0, 2.0, 5.0, 6.0])
    te = np.array([-1.0, 0.5, 0.6, 3.0, 5.5, 7.0])
    gap = np.array([1.0, 1.0, 1.0, 3.0, 1.0, 1.0])
    speed = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    labels = latest_labels(np.array([0.55]), ("table",), te)
    assert labels == [None, None, "table", "table", "table", "table"]
    r = reject(te, t, gap, speed, max_gap=2.0, max_speed=0.1, min_gap=0.5, plane=None)
    assert r[0].startswith("before the first") and r[1] == ""
    assert "after the previous touch" in r[2] and "gap of 3.000 s" in r[3]
    assert r[4].startswith("moving 57.3 deg/s") and r[5].startswith("after the last")
    r = reject(te, t, gap, speed, max_gap=2.0, max_speed=0.1, min_gap=0.0, plane=labels)
    assert r[1] == "no plane label was published before it" and r[2] == ""


# ---------------------------------------------------------------------------------------
# synthetic bags
# ---------------------------------------------------------------------------------------
DWELL = 0.8  # s at rest at each touch
MOVE = 1.0  # s of smooth motion between touches


def _trajectory(theta: np.ndarray, rate: float = 100.0):
    """Joint samples (t, q) moving smoothly between the touch poses, the touch instants
    (middle of each rest) and the rest intervals."""
    start = theta[0] + 0.2
    ts, qs, touch_t, rests = [], [], [], []
    t0, prev = 0.3, start
    for pose in theta:
        tm = np.arange(0, MOVE, 1 / rate)
        s = 0.5 - 0.5 * np.cos(np.pi * tm / MOVE)
        ts.append(t0 + tm)
        qs.append(prev + s[:, None] * (pose - prev))
        td = np.arange(0, DWELL, 1 / rate)
        ts.append(t0 + MOVE + td)
        qs.append(np.broadcast_to(pose, (td.size, pose.size)))
        rests.append((t0 + MOVE, t0 + MOVE + DWELL))
        touch_t.append(t0 + MOVE + 0.5 * DWELL)
        t0, prev = t0 + MOVE + DWELL, pose
    tm = np.arange(0, MOVE, 1 / rate)
    ts.append(t0 + tm)
    qs.append(prev + (0.5 - 0.5 * np.cos(np.pi * tm / MOVE))[:, None] * (start - prev))
    return np.concatenate(ts), np.vstack(qs), np.array(touch_t), rests


def _ns(t: float) -> int:
    return T0_NS + round(t * 1e9)


def write_bag(path: Path, ros: int, t: np.ndarray, q: np.ndarray, *, order=NAMES,
              extra_joint=False, trigger_t=None, trigger_type="std_msgs/msg/Bool",
              wrench=None, planes=None, latency=0.02) -> Path:
    """A ROS 1 (.bag) or ROS 2 (directory) bag: joint states with header stamps t (bag time
    ``latency`` later), optional trigger messages, wrench (t, force) and plane labels."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    T = ts.types
    ser = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr

    def header(tt: float):
        ns = _ns(tt)
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if ros == 1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="")
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="")

    perm = [NAMES.index(nm) for nm in order]
    names = list(order) + (["gripper"] if extra_joint else [])
    writer = Writer1(path) if ros == 1 else Writer2(path, version=9)
    with writer as w:
        def conn(topic, typ):
            return w.add_connection(topic, typ, typestore=ts)

        cj = conn("/joint_states", "sensor_msgs/msg/JointState")
        JS = T["sensor_msgs/msg/JointState"]
        msgs = []
        for tt, qq in zip(t, q, strict=True):
            pos = np.r_[qq[perm], [0.01] if extra_joint else []].astype(float)
            m = JS(header=header(tt), name=names, position=pos, velocity=np.zeros(0),
                   effort=np.zeros(0))
            msgs.append((_ns(tt + latency), cj, ser(m, JS.__msgtype__)))
        if trigger_t is not None:
            ct = conn("/probe/contact", trigger_type)
            for tt in trigger_t:
                if trigger_type == "std_msgs/msg/Bool":  # no header: the bag time counts
                    m = T["std_msgs/msg/Bool"](data=True)
                    msgs.append((_ns(tt), ct, ser(m, trigger_type)))
                else:  # stamped: the header counts, the bag time is later
                    P = T["geometry_msgs/msg/Point"]
                    m = T[trigger_type](header=header(tt), point=P(x=0.0, y=0.0, z=0.0))
                    msgs.append((_ns(tt + 0.2), ct, ser(m, trigger_type)))
        if wrench is not None:
            cw = conn("/ft", "geometry_msgs/msg/WrenchStamped")
            V = T["geometry_msgs/msg/Vector3"]
            for tt, f in zip(*wrench, strict=True):
                m = T["geometry_msgs/msg/WrenchStamped"](
                    header=header(tt), wrench=T["geometry_msgs/msg/Wrench"](
                        force=V(x=f[0], y=f[1], z=f[2]), torque=V(x=0.0, y=0.0, z=0.0)))
                msgs.append((_ns(tt + latency), cw, ser(m, "geometry_msgs/msg/WrenchStamped")))
        if planes is not None:
            cp = conn("/plane", "std_msgs/msg/String")
            for tt, lab in planes:
                msgs.append((_ns(tt), cp, ser(T["std_msgs/msg/String"](data=lab),
                                              "std_msgs/msg/String")))
        for ns, c, raw in sorted(msgs, key=lambda r: r[0]):
            w.write(c, ns, raw)
    return path


@pytest.fixture(scope="module")
def two_planes():
    """30 simulated touches of the PUMA 560 with Table 3 errors: 15 on the table, 15 on a
    parallel shelf 150 mm nearer the base."""
    puma = load_model("puma560")
    true = true_robot(puma, "table3")
    rng = np.random.default_rng(3)
    plan = TouchPlan(grid=(0, 0), random=15, region_mm=(-400, 400, -300, 300),
                     plane_noise_mm=(0.05, 0.05, 0.05), joint_noise_rad=0.0)
    shelf = true.with_values({"d0": true.value("d0") - 150.0})
    theta = np.vstack([simulate(r, plan, rng, nominal=puma).theta_read for r in (true, shelf)])
    return puma, true, theta


def _bag_path(tmp_path: Path, ros: int, name: str = "touches") -> Path:
    return tmp_path / (f"{name}.bag" if ros == 1 else name)


def _cli(*args) -> int:
    return main([str(a) for a in args])


def _check_calibrates(puma, true, csv: Path, planes=("table", "shelf")):
    touches = read_touches(csv, 6)
    assert touches.count == 30 and touches.plane is not None
    assert touches.plane[:15] == (planes[0],) * 15 and touches.plane[15:] == (planes[1],) * 15
    run = calibrate(puma, touches, CalibrationOptions(fixed=("a2",), plane_sigma=0.05,
                                                     parallel=(planes[1],)))
    cal = run.calibration
    z = [abs(cal.values[nm] - true.value(nm)) / cal.std[nm] for nm in cal.free if "." not in nm]
    assert len(z) >= 20 and max(z) < 4.0, max(z)


@pytest.mark.parametrize("ros", [1, 2])
def test_triggered_bag_calibrates(tmp_path, two_planes, ros, capsys):
    """Done-when: 30 triggered touches on 2 planes -> touch CSV -> calibration within
    4 sigma of the true robot, for ROS 1 and ROS 2; joint names in another order, an
    extra joint, plane labels from a topic."""
    puma, true, theta = two_planes
    t, q, touch_t, _ = _trajectory(theta)
    order = ("j3", "j1", "j2", "j6", "j5", "j4")
    planes = [(0.1, "table"), (0.5 * (touch_t[14] + touch_t[15]), "shelf")]
    kind = "std_msgs/msg/Bool" if ros == 1 else "geometry_msgs/msg/PointStamped"
    bag = write_bag(_bag_path(tmp_path, ros), ros, t, q, order=order, extra_joint=True,
                    trigger_t=touch_t, trigger_type=kind, planes=planes)
    out = tmp_path / "touches.csv"
    assert _cli("touches-from-bag", bag, "--joints", "/joint_states", "--names",
                ",".join(NAMES), "--trigger", "/probe/contact", "--plane-topic", "/plane",
                "--out", out) == 0
    text = capsys.readouterr().out
    assert "30 touch event(s)" in text and "30 kept, 0 rejected" in text
    np.testing.assert_allclose(read_touches(out, 6).theta, theta, atol=1e-9)
    _check_calibrates(puma, true, out)


@pytest.mark.parametrize("ros", [1, 2])
def test_wrench_and_still_touches(tmp_path, two_planes, ros, capsys):
    puma, true, theta = two_planes
    t, q, touch_t, rests = _trajectory(theta)
    tw = np.arange(0.0, t[-1], 0.01)
    fz = np.zeros_like(tw)
    for a, b in rests:  # contact 0.1 s into each rest, 20 N pushing along -z
        fz += np.clip((tw - a - 0.1) / 0.05, 0, 1) * (tw < b - 0.1) * -20.0
    force = np.column_stack([np.full_like(tw, 0.3), np.zeros_like(tw), fz])
    bag = write_bag(_bag_path(tmp_path, ros), ros, t, q, wrench=(tw, force))
    out = tmp_path / "w.csv"
    assert _cli("touches-from-bag", bag, "--joints", "/joint_states", "--wrench", "/ft",
                "--axis=-z", "--threshold-n", "5", "--plane", "table", "--out", out) == 0
    got = read_touches(out, 6)
    assert got.count == 30 and set(got.plane or ()) == {"table"}
    np.testing.assert_allclose(got.theta, theta, atol=1e-9)
    # the wrong sign finds nothing and says what the force did
    assert _cli("touches-from-bag", bag, "--joints", "/joint_states", "--wrench", "/ft",
                "--axis=+z", "--out", tmp_path / "none.csv") == 2
    err = capsys.readouterr().err
    assert "no touches found" in err and "ranges from -20 to 0" in err
    # robot at rest: the same touches, the default joint order (the first message's)
    out = tmp_path / "s.csv"
    assert _cli("touches-from-bag", bag, "--joints", "/joint_states", "--still-deg", "0.001",
                "--still-s", "0.5", "--out", out) == 0
    got = read_touches(out, 6)
    assert got.count == 30 and got.plane is None
    np.testing.assert_allclose(got.theta, theta, atol=1e-9)
    times = np.array([float(p[1:]) for p in got.pose or ()])
    starts = np.array([a for a, _ in rests]) - 0.02  # the bag starts at the first wrench
    assert np.all((times > starts) & (times < starts + DWELL))


def test_rejected_touches_are_flagged(tmp_path, two_planes, capsys):
    puma, true, theta = two_planes
    t, q, touch_t, rests = _trajectory(theta[:6])
    keep = ~((t > touch_t[2] - 0.3) & (t < touch_t[2] + 0.3))  # a gap around touch 3
    trig = np.r_[touch_t, touch_t[4] + 0.2, rests[0][0] - 0.5, -0.2]  # too soon; moving; early
    bag = write_bag(tmp_path / "r.bag", 1, t[keep], q[keep], trigger_t=np.sort(trig))
    out = tmp_path / "r.csv"
    assert _cli("touches-from-bag", bag, "--joints", "/joint_states", "--trigger",
                "/probe/contact", "--time", "bag", "--out", out) == 0
    text = capsys.readouterr().out
    assert "9 touch event(s)" in text and "5 kept, 4 rejected" in text
    assert "in a gap of 0.6" in text and "s after the previous touch" in text
    assert "moving" in text and "before the first joint message" in text
    assert read_touches(out, 6).count == 5


def test_bag_errors_are_one_line(tmp_path, two_planes, capsys):
    puma, true, theta = two_planes
    t, q, touch_t, _ = _trajectory(theta[:3])
    bag = write_bag(tmp_path / "e", 2, t, q, trigger_t=touch_t)
    cases = [
        (["--joints", "/js", "--trigger", "/probe/contact"], "no topic /js"),
        (["--joints", "/joint_states", "--trigger", "/nope"], "no topic /nope"),
        (["--joints", "/joint_states", "--wrench", "/probe/contact"], "must be geometry_msgs"),
        (["--joints", "/joint_states", "--names", "j1,j9", "--trigger", "/probe/contact"],
         "no joint message has all of the joints j1, j9"),
    ]
    for extra, msg in cases:
        assert _cli("touches-from-bag", bag, *extra, "--out", tmp_path / "x.csv") == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1, err
    (tmp_path / "junk.bag").write_text("not a bag")
    assert _cli("touches-from-bag", tmp_path / "junk.bag", "--joints", "/j", "--trigger",
                "/t", "--out", tmp_path / "x.csv") == 2
    assert "not a readable ROS 1 bag" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
