"""Touches from ROS bags: event detection, interpolation, bags written with rosbags itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bagtools import Bag
from planecal.cli import main
from planecal.data import rosbag as rb
from planecal.data.io import load_model, load_robot, read_touches
from planecal.data.rosbag import (
    axis_component,
    interpolate_joints,
    latest_labels,
    reject,
    rising_edges,
    still_onsets,
)
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.data.validate import nominal_tips
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.robot.builtin import builtin_text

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


# ---------------------------------------------------------------------------------------
# issue 23: the bags that real ROS drivers write
# ---------------------------------------------------------------------------------------

UR = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
      "wrist_2_joint", "wrist_3_joint")
EXACT_MRAD = 0.005  # the bound: touches within 0.005 mrad of exact interpolation


def _named_ur5(path: Path) -> Path:
    """The built-in UR5 DH table with the UR driver's joint names (``name:`` keys)."""
    out, k = [], 0
    for ln in builtin_text("ur5").splitlines():
        if ln.strip().startswith("- {theta_offset"):
            ln = ln.replace("{", f"{{name: {UR[k]}, ", 1)
            k += 1
        out.append(ln)
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.fixture(scope="module")
def ur(tmp_path_factory):
    """A UR5 that names its joints, and 24 touches of the floor planned on it (with 2e-5
    rad of reading noise, so that the touches are not exactly on the plane)."""
    d = tmp_path_factory.mktemp("ur")
    robot = _named_ur5(d / "robot.yaml")
    assert main(["plan", "--robot", str(robot), "--plane", "floor: z = -100", "--count", "24",
                 "--candidates", "120", "--out", str(d / "plan.csv"), "--quiet"]) == 0
    q = read_touches(d / "plan.csv", 6).theta
    q = q + np.random.default_rng(4).normal(scale=2e-5, size=q.shape)
    return robot, q


def _rests(poses, rate=250.0, dwell=0.8, move=1.5, dwell_of=None):
    """(t, q): the robot resting ``dwell`` s at each pose (``dwell_of[k]`` for pose k),
    moving ``move`` s (cosine blend) between them, and the start time of each rest."""
    ts, qs, starts = [], [], []
    t0, prev = 0.2, poses[0] + 0.1
    for k, pose in enumerate(poses):
        tm = np.arange(0, move, 1 / rate)
        s = 0.5 - 0.5 * np.cos(np.pi * tm / move)
        ts.append(t0 + tm)
        qs.append(prev + s[:, None] * (pose - prev))
        dw = (dwell_of or {}).get(k, dwell)
        td = np.arange(0, dw, 1 / rate)
        ts.append(t0 + move + td)
        qs.append(np.broadcast_to(pose, (td.size, pose.size)))
        starts.append(t0 + move)
        t0, prev = t0 + move + dw, pose
    tm = np.arange(0, move, 1 / rate)
    ts.append(t0 + tm)
    qs.append(prev + (0.5 - 0.5 * np.cos(np.pi * tm / move))[:, None] * (poses[0] - prev))
    return np.concatenate(ts), np.vstack(qs), np.array(starts)


def _exact(t, q, te):
    """The exact linear interpolation of the samples (t, q) at the times te."""
    return np.column_stack([np.interp(te, t, q[:, j]) for j in range(q.shape[1])])


def _joints(bag, t, q, names=UR, order=None, latency=0.01, caller=None):
    perm = [names.index(nm) for nm in (order or names)]
    for tt, qq in zip(t, q, strict=True):
        bag.add("/joint_states", tt + latency,
                bag.joint_state(tt, order or names, qq[perm]), callerid=caller)


def _times(touches) -> np.ndarray:
    return np.array([float(p[1:]) for p in touches.pose or ()])


@pytest.mark.parametrize("kind", ["Header", "Time", "PointStamped"])
@pytest.mark.parametrize("ros", [1, 2, "mcap"])
def test_stamped_trigger_between_samples(tmp_path, ros, kind, capsys):
    """Done-when: a std_msgs/Header trigger (and a Time, a message with a header) between
    250 Hz joint samples, received 22 ms late: its stamp is used, and said; the joints are
    within 0.005 mrad of the exact interpolation; --time bag uses the receive time and
    says so."""
    rate, speed = 250.0, np.radians(3.0)  # a guarded move at 3 deg/s in every joint
    t = np.arange(0, 12, 1 / rate)
    q = np.radians([10, -40, 60, 5, 30, -20]) + speed * t[:, None] * np.array([1, -1, 1, 1, -1, 1])
    te = np.arange(0.5, 11.5, 1.0) + 0.0013  # between samples
    bag = Bag(ros=ros)
    _joints(bag, t, q)
    for tt in te:
        bag.add("/probe/contact", tt + 0.022, bag.trigger(kind, tt))
    path = bag.write(tmp_path / ("b.bag" if ros == 1 else "b"))
    out = tmp_path / "t.csv"
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--trigger",
                "/probe/contact", "--out", out) == 0
    text = capsys.readouterr().out
    assert "/probe/contact: header stamps, received 22 ms after them" in text, text
    assert "/joint_states: header stamps, received 10 ms after them" in text
    got = read_touches(out, 6)
    assert got.count == te.size
    err = np.abs(got.theta - _exact(t, q, te)).max() * 1e3
    assert err < EXACT_MRAD, err
    # the receive times (trigger 22 ms, joints 10 ms late): 12 ms x 3 deg/s = 0.63 mrad
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--trigger",
                "/probe/contact", "--time", "bag", "--out", tmp_path / "b.csv") == 0
    assert "/probe/contact: bag (receive) times (--time bag)" in capsys.readouterr().out
    late = read_touches(tmp_path / "b.csv", 6).theta
    np.testing.assert_allclose(np.abs(late - _exact(t, q, te)) * 1e3, 0.012 * speed * 1e3,
                               rtol=1e-6)


def test_unstamped_trigger_says_bag_time(tmp_path, capsys):
    t = np.arange(0, 6, 0.004)
    q = np.zeros((t.size, 6)) + np.radians(1.0) * t[:, None]
    bag = Bag(ros=2)
    _joints(bag, t, q, latency=0.0)
    for tt in (1.0, 3.0):
        bag.add("/probe/contact", tt, bag.trigger("Bool", None))
    path = bag.write(tmp_path / "b")
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--trigger",
                "/probe/contact", "--out", tmp_path / "t.csv") == 0
    text = capsys.readouterr().out
    assert "/probe/contact: bag (receive) times (std_msgs/msg/Bool has no stamp)" in text
    # a zero (unset) header stamp is no stamp: the bag time is used and counted
    bag = Bag(ros=2)
    _joints(bag, t, q, latency=0.0)
    bag.add("/probe/contact", 1.0, bag.trigger("Header", None))
    bag.add("/probe/contact", 3.0, bag.trigger("Header", 2.99))
    path = bag.write(tmp_path / "z")
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--trigger",
                "/probe/contact", "--out", tmp_path / "z.csv") == 0
    assert "1 of 2 messages had no stamp (zero): their bag times were used" in \
        capsys.readouterr().out
    np.testing.assert_allclose(_times(read_touches(tmp_path / "z.csv", 6)), [1.0, 2.99],
                               atol=1e-3)


@pytest.mark.parametrize("ros", [1, 2])
def test_joint_order_from_the_robot(tmp_path, ur, ros, capsys):
    """Done-when: joints published alphabetically (the UR ROS 1 driver), no --names, a
    --robot that names its joints: q1..q6 in chain order, exact; a robot whose names the
    bag does not have is refused, listing what the bag has."""
    robot, theta = ur
    t, q, starts = _rests(theta)
    bag = Bag(ros=ros)
    _joints(bag, t, q, order=tuple(sorted(UR)))  # elbow_joint first
    for s in starts:
        bag.add("/probe/contact", s + 0.45, bag.trigger("Header", s + 0.4))
    path = bag.write(tmp_path / ("b.bag" if ros == 1 else "b"))
    out = tmp_path / "t.csv"
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--robot", robot,
                "--trigger", "/probe/contact", "--out", out) == 0
    text = capsys.readouterr().out
    assert "joints matched by name (the robot's joint names): shoulder_pan_joint" in text
    got = read_touches(out, 6)
    assert got.count == 24
    assert np.abs(got.theta - theta).max() * 1e3 < EXACT_MRAD
    assert "24 kept, 0 rejected" in text  # the plane check keeps every real touch
    # without --robot or --names the published order is used, and the output says so
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--trigger",
                "/probe/contact", "--out", tmp_path / "alpha.csv") == 0
    assert "joint order as published (no --names or --robot: check it" in \
        capsys.readouterr().out
    # a robot with other joint names: refused, with the names the bag has
    other = tmp_path / "other.yaml"
    other.write_text(robot.read_text().replace("shoulder_pan_joint", "base_joint"))
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--robot", other,
                "--trigger", "/probe/contact", "--out", tmp_path / "x.csv") == 2
    err = capsys.readouterr().err
    assert "no joint message has all of the joints base_joint" in err
    assert "the messages name elbow_joint, shoulder_lift_joint, shoulder_pan_joint" in err
    assert err.count("\n") == 1 and not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("ros", [1, 2])
def test_two_joint_state_publishers(tmp_path, ur, ros, capsys):
    """Done-when: an arm and a gripper publish on /joint_states, the gripper first. Without
    names: refused, both sets listed. With --robot: the arm's joints, exact; the gripper's
    messages are counted as skipped."""
    robot, theta = ur
    t, q, starts = _rests(theta[:8])
    bag = Bag(ros=ros)
    for tt in np.arange(0.0, t[-1], 0.05):  # the gripper, 20 Hz, from before the arm
        bag.add("/joint_states", tt, bag.joint_state(tt, ["finger_joint"], [0.02]),
                callerid="/gripper")
    _joints(bag, t, q, caller="/arm")
    for s in starts:
        bag.add("/probe/contact", s + 0.4, bag.trigger("PointStamped", s + 0.4))
    path = bag.write(tmp_path / ("b.bag" if ros == 1 else "b"))
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--trigger",
                "/probe/contact", "--out", tmp_path / "x.csv") == 2
    err = capsys.readouterr().err
    assert "carries several joint sets: [finger_joint]" in err and "[shoulder_pan_joint" in err
    assert "give --names" in err and not (tmp_path / "x.csv").exists()
    out = tmp_path / "t.csv"
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--robot", robot,
                "--trigger", "/probe/contact", "--out", out) == 0
    text = capsys.readouterr().out
    assert "joint messages without the chain's joints skipped (they name [finger_joint]" in text
    got = read_touches(out, 6)
    assert got.count == 8 and np.abs(got.theta - theta[:8]).max() * 1e3 < EXACT_MRAD


def test_choose_names_rules():
    sets = {("finger_joint",): 3, tuple(f"j{i}" for i in range(1, 7)): 40}
    # a model without names: the one set with its 6 joints, said to be as published
    names, how = rb._choose_names(sets, None, load_model("puma560"), "b")
    assert names == tuple(f"j{i}" for i in range(1, 7)) and "as published" in how
    with pytest.raises(Exception, match="several joint sets"):
        rb._choose_names(sets, None, None, "b")
    with pytest.raises(Exception, match="named twice"):
        rb._choose_names(sets, ("j1", "j1"), None, "b")
    with pytest.raises(Exception, match="gives 2 joints, the robot has 6"):
        rb._choose_names(sets, ("j1", "j2"), load_model("puma560"), "b")


@pytest.mark.parametrize("ros", [2, "mcap"])
def test_force_spike_during_a_dwell(tmp_path, ur, ros, capsys):
    """Done-when: a 2 ms force spike while the robot rests off the plane is listed as
    rejected (too short a contact); the real contacts are kept, exact."""
    robot, theta = ur
    poses = np.vstack([theta[:5], theta[5] + np.radians([0, 0, -25, 0, 0, 0]), theta[5:10]])
    t, q, starts = _rests(poses)
    tw = np.arange(0.0, t[-1], 0.001)  # 1 kHz F/T
    fz = np.zeros_like(tw)
    for k, s in enumerate(starts):
        if k == 5:  # the dwell that is no touch: a 2 ms spike
            fz += -30.0 * ((tw >= s + 0.4) & (tw < s + 0.402))
        else:  # contact 0.2 s into the rest, 20 N, 0.4 s
            fz += np.clip((tw - s - 0.2) / 0.02, 0, 1) * (tw < s + 0.6) * -20.0
    bag = Bag(ros=ros)
    _joints(bag, t, q)
    for tt, f in zip(tw, fz, strict=True):
        bag.add("/ft", tt + 0.002, bag.wrench(tt, (0.1, 0.0, f)))
    path = bag.write(tmp_path / "b")
    out = tmp_path / "w.csv"
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--robot", robot,
                "--wrench", "/ft", "--axis=-z", "--plane", "floor", "--out", out) == 0
    text = capsys.readouterr().out
    assert "11 touch event(s)" in text and "10 kept, 1 rejected" in text, text
    line = next(ln for ln in text.splitlines() if "rejected touch" in ln)
    assert f"t = {starts[5] + 0.4 - 0.2:.3f}" in line or "a contact of only 0.00" in line
    assert "a contact of only 0.00" in line and "(minimum contact 0.05 s)" in line
    got = read_touches(out, 6)
    assert got.count == 10
    assert np.abs(got.theta - np.delete(poses, 5, axis=0)).max() * 1e3 < EXACT_MRAD


def test_non_touch_pause(tmp_path, ur, capsys):
    """Done-when: a 1.2 s pause that is not a touch (over 100 mm off the floor) is dropped with
    its bag time when the robot is given; without it the pause is kept, with a note, and
    calibrate names it in its refusal; calibrate --outliers remove drops it first."""
    robot, theta = ur
    desc = load_robot(robot)
    # the elbow moved from touch 5 until the tip is over 100 mm off the floor (z = -100)
    for step in (25, -25, 40, -40):
        pause = theta[5] + np.radians([0, 0, step, 0, 0, 0])
        off = nominal_tips(desc, pause[None])[0, 2] + 100.0
        if abs(off) > 100.0:
            break
    assert abs(off) > 100.0
    poses = np.vstack([theta[:6], pause, theta[6:]])
    t, q, starts = _rests(poses, dwell_of={6: 1.2})
    bag = Bag(ros=2)
    _joints(bag, t, q)
    path = bag.write(tmp_path / "b")
    out = tmp_path / "s.csv"
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--robot", robot,
                "--still-deg", "0.01", "--out", out) == 0
    text = capsys.readouterr().out
    assert "25 touch event(s)" in text and "24 kept, 1 rejected" in text
    line = next(ln for ln in text.splitlines() if "rejected touch" in ln)
    assert f"{abs(off):.1f} mm from its plane under the nominal model of UR5" in line
    t_pause = float(line.split("t = ")[1].split(" s")[0])
    assert starts[6] < t_pause < starts[6] + 1.2  # its bag time
    got = read_touches(out, 6)
    assert got.count == 24 and np.abs(got.theta - theta).max() * 1e3 < EXACT_MRAD
    # without the robot: kept, and the output says that rests are not checked
    raw = tmp_path / "raw.csv"
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--still-deg", "0.01",
                "--out", raw) == 0
    assert "rests are not checked against a plane without --robot" in capsys.readouterr().out
    touches = read_touches(raw, 6)
    assert touches.count == 25
    line_no = touches.lines[int(np.argmin(np.abs(_times(touches) - t_pause)))]
    # calibrate refuses the file and blames that touch; --outliers remove drops it first
    assert _cli("calibrate", "--robot", robot, "--data", raw, "--out",
                tmp_path / "r.json") == 2
    err = capsys.readouterr().err
    assert "no plausible robot made these touches" in err
    assert f"the touch farthest from its plane is line {line_no} (" in err
    assert f"{abs(off):.1f} mm, the plane's robust spread" in err
    assert "--outliers remove drops the touches this far" in err
    assert _cli("calibrate", "--robot", robot, "--data", raw, "--outliers", "remove",
                "--out", tmp_path / "r.json") == 0
    err = capsys.readouterr().err
    assert (f"1 touch(es) far from their plane under the nominal model removed before the "
            f"fit: line {line_no} (") in err and f"{abs(off):.1f} mm, bound 10.0 mm)" in err


def test_planned_speeds_are_accepted(tmp_path, capsys):
    """Done-when: the project's own programme (plan --program json: 5 mm/s guarded moves)
    run by a robot that stops on contact, a Header trigger at each contact: every touch
    kept, within 0.005 mrad of the exact interpolation; the old 0.5 deg/s gate rejects
    them all."""
    prog = tmp_path / "prog.json"
    assert main(["plan", "--robot", "puma560", "--count", "30", "--fix", "a2", "--out",
                 str(tmp_path / "plan.csv"), "--program", "json", "--program-out",
                 str(prog), "--quiet"]) == 0
    import json

    doc = json.loads(prog.read_text())
    s = doc["settings"]
    q_t = np.array([x["joints_rad"] for x in doc["touches"]])
    q_a = np.array([x["approach_joints_rad"] for x in doc["touches"]])
    q_b = np.array([x["guarded_end_joints_rad"] for x in doc["touches"]])
    v = (q_b - q_a) / ((s["approach_mm"] + s["overshoot_mm"]) / s["contact_speed_mm_s"])
    rate, ts, qs, contact = 250.0, [], [], []
    t0, prev = 0.3, q_t[0] - 3.0 * v[0]
    for k in range(q_t.shape[0]):
        start = q_t[k] - 2.0 * v[k]  # 10 mm above the plane at 5 mm/s
        tm = np.arange(0, 1.5, 1 / rate)  # free move to it
        ts.append(t0 + tm)
        qs.append(prev + (0.5 - 0.5 * np.cos(np.pi * tm / 1.5))[:, None] * (start - prev))
        tc = t0 + 1.5 + 2.0 + 0.0017  # contact between samples
        tg = np.arange(t0 + 1.5, tc + 0.5, 1 / rate)  # guarded move, stop, record 0.5 s
        ts.append(tg)
        qs.append(start + np.clip(tg - (t0 + 1.5), 0, tc - t0 - 1.5)[:, None] * v[k])
        contact.append(tc)
        t0, prev = tg[-1] + 1 / rate, q_t[k]
    t, q = np.concatenate(ts), np.vstack(qs)
    speeds = np.degrees(np.abs(v).max(axis=1))
    assert speeds.max() > 2.0 and speeds.min() > 0.5  # the guarded moves of the plan
    bag = Bag(ros=2)
    _joints(bag, t, q, names=NAMES)
    for tc in contact:
        bag.add("/tool_contact", tc + 0.022, bag.trigger("Header", tc))
    path = bag.write(tmp_path / "b")
    out = tmp_path / "t.csv"
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--robot", "puma560",
                "--trigger", "/tool_contact", "--plane", "table", "--out", out) == 0
    text = capsys.readouterr().out
    n = q_t.shape[0]
    assert f"{n} kept, 0 rejected" in text, text
    got = read_touches(out, 6)
    assert np.abs(got.theta - _exact(t, q, np.array(contact))).max() * 1e3 < EXACT_MRAD
    # the physical joints at contact, within speed x dt / 4 of the interpolation
    assert np.abs(got.theta - q_t).max() <= np.abs(v).max() / rate / 4 + 1e-9
    assert _cli("touches-from-bag", path, "--joints", "/joint_states", "--trigger",
                "/tool_contact", "--max-speed-deg-s", "0.5", "--out", tmp_path / "x.csv") == 2
    err = capsys.readouterr().err
    assert "no touches found" in err and "moving" in err


# ---------------------------------------------------------------------------------------
# streaming: pieces give the same events as the whole; the fast decoder equals rosbags
# ---------------------------------------------------------------------------------------
def test_edges_and_rests_in_pieces():
    rng = np.random.default_rng(2)
    t = np.arange(0, 60, 0.001)
    x = 3.0 * np.sin(t * 2.1) + 4.0 * np.sin(t * 0.37) + rng.normal(scale=0.4, size=t.size)
    whole = rb._Edges(2.0).feed(t, x)
    cuts = np.sort(rng.choice(t.size, 40, replace=False))
    edges, got = rb._Edges(2.0), []
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, t.size], strict=True):
        got += edges.feed(t[a:b], x[a:b])
    closed = {te: d for te, d in got if d is not None}
    assert [te for te, _ in whole] == sorted({te for te, _ in got})
    assert all(closed.get(te, d) == d for te, d in whole if d is not None)
    tq = np.arange(0, 40, 0.01)
    q = np.where((tq % 4) < 2, 0.0, np.sin(tq))[:, None] * np.ones(3)
    once = rb.still_onsets(tq, q, 1e-6, 0.3)
    rests, found = rb._Rests(1e-6, 0.3), []
    for a, b in zip(np.r_[0, cuts // 15], np.r_[cuts // 15, tq.size], strict=True):
        found += [te for te, _, _ in rests.feed(tq[a:b], q[a:b]) if te is not None]
    assert once.size == 9 and np.array_equal(once, np.array(found))


@pytest.mark.parametrize("mode", ["wrench", "still", "trigger"])
def test_streaming_equals_arrays(tmp_path, two_planes, monkeypatch, mode):
    """The streamed bag (batches of 50 messages, a 3 s joint window) gives the events of
    the whole bag in memory (``read_bag`` + ``touch_events``)."""
    puma, true, theta = two_planes
    t, q, touch_t, rests = _trajectory(theta[:10])
    tw = np.arange(0.0, t[-1], 0.005)
    fz = np.zeros_like(tw)
    for a, b in rests:
        fz += np.clip((tw - a - 0.1) / 0.05, 0, 1) * (tw < b - 0.1) * -20.0
    bag = write_bag(tmp_path / "s", 2, t, q, trigger_t=touch_t,
                    trigger_type="geometry_msgs/msg/PointStamped",
                    wrench=(tw, np.column_stack([0 * tw, 0 * tw, fz])))
    rules = rb.EventRules(mode=mode, axis="-z", still_tol=np.radians(0.001), window=3.0,
                          min_gap=0.2)
    topics = {"trigger": "/probe/contact", "wrench": "/ft"}
    whole = rb.touch_events(rb.read_bag(bag, "/joint_states", trigger="/probe/contact",
                                        wrench="/ft"), mode=mode, rules=rules)
    monkeypatch.setattr(rb, "BATCH", 50)
    stream = rb.touches_from_bag(bag, "/joint_states", rules,
                                 **{k: v for k, v in topics.items() if k == mode})
    assert whole.t.size == 10 and whole.kept.all()
    np.testing.assert_array_equal(stream.t, whole.t)
    np.testing.assert_array_equal(stream.theta, whole.theta)
    assert stream.reasons == whole.reasons
    np.testing.assert_allclose(whole.theta, theta[:10], atol=1e-9)


@pytest.mark.parametrize("ros", [1, 2, "mcap"])
def test_fast_decoding_equals_rosbags(tmp_path, ros):
    """Messages of many layouts (frame ids, name orders, with and without velocities,
    unset stamps, a publisher with other joints) decode as rosbags decodes them."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    rng = np.random.default_rng(8)
    bag = Bag(ros=ros)
    names = ("a", "b", "c")
    want = {}
    for k in range(600):
        tt = 0.01 * k
        order = [names[i] for i in rng.permutation(3)] if k % 7 == 0 else list(names)
        pos = rng.normal(size=3)
        vel = rng.normal(size=3) if k % 3 == 0 else ()
        frame = ["", "base", "base_link_0"][k % 3]
        stamp = None if k % 50 == 17 else tt - 0.003
        bag.add("/js", tt, bag.joint_state(stamp, order, pos, velocity=vel, frame=frame))
        want[bag.msgs[-1][2]] = dict(zip(order, pos, strict=True))
        if k % 9 == 0:
            bag.add("/js", tt + 0.001, bag.joint_state(tt, ["g"], [1.0]))
    path = bag.write(tmp_path / ("b.bag" if ros == 1 else "b"))
    got = rb.read_bag(path, "/js", names=names)
    ref_t, ref_q = [], []
    with AnyReader([path], default_typestore=get_typestore(Stores.LATEST)) as r:
        start = r.start_time
        for c, bag_ns, raw in r.messages(connections=r.connections):
            m = r.deserialize(raw, c.msgtype)
            if list(m.name) == ["g"]:
                continue
            s = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            ref_t.append(((s or bag_ns) - start) * 1e-9)
            ref_q.append([dict(zip(m.name, m.position, strict=True))[nm] for nm in names])
    np.testing.assert_array_equal(got.t, np.array(ref_t))
    np.testing.assert_array_equal(got.q, np.array(ref_q))
    assert got.skipped == 67
    # the fast path decoded most of them (a handful of layouts, not 600 deserializations)
    assert any("repeating" not in n for n in got.notes)


# ---------------------------------------------------------------------------------------
# the README's bag examples, as written, against bags made here
# ---------------------------------------------------------------------------------------
def _readme_bag_lines() -> list[list[str]]:
    """The planecal command lines of the README's bag block (continuations joined)."""
    import shlex

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text.split("With your own bags")[1].split("```text\n")[1].split("```")[0]
    joined = block.replace("\\\n", " ").splitlines()
    return [shlex.split(c)[1:] for c in joined if c.startswith("planecal ")]


def test_readme_bag_examples_run_as_written(tmp_path, ur, monkeypatch, capsys):
    robot, theta = ur
    monkeypatch.chdir(tmp_path)
    _named_ur5(tmp_path / "robot.yaml")
    t, q, starts = _rests(theta[:12])
    labels = [(0.05, "table")]
    for ros, name in ((1, "run.bag"), (2, "run_ros2")):
        bag = Bag(ros=ros)
        _joints(bag, t, q, order=tuple(sorted(UR)))
        for s in starts:
            bag.add("/probe/contact", s + 0.4, bag.trigger("Header", s + 0.38))
        for tt, lab in labels:
            bag.add("/plane", tt, bag.string(lab))
        tw = np.arange(0.0, t[-1], 0.002)
        fz = sum(np.clip((tw - s - 0.2) / 0.02, 0, 1) * (tw < s + 0.6) * -20.0 for s in starts)
        for tt, f in zip(tw, fz, strict=True):
            bag.add("/ft", tt + 0.001, bag.wrench(tt, (0.0, 0.0, f)))
        bag.write(tmp_path / name)
    lines = _readme_bag_lines()
    assert len(lines) == 3
    for argv in lines:
        (tmp_path / "touches.csv").unlink(missing_ok=True)
        assert main(argv) == 0, argv
        got = read_touches(tmp_path / "touches.csv", 6)
        assert got.count == 12 and set(got.plane or ()) == {"table"}, argv
        assert np.abs(got.theta - theta[:12]).max() * 1e3 < EXACT_MRAD
    capsys.readouterr()
