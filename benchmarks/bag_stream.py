"""planecal touches-from-bag on long sessions: speed and peak memory (issue 23, item 6).

    python benchmarks/bag_stream.py                       # 1e6 messages, every format
    python benchmarks/bag_stream.py --minutes 30          # a 30-minute session (2.7e6)
    python benchmarks/bag_stream.py --messages 2e5 --formats mcap --keep /tmp/bags

A session is written with rosbags (not timed): a 6-joint arm publishing sensor_msgs/
JointState at 500 Hz and an F/T sensor publishing geometry_msgs/WrenchStamped at 1 kHz. The
arm moves between random poses (2 s, cosine blend) and rests 1 s at each; 0.2 s into each
rest the force ramps to -20 N along z in 20 ms and holds for 0.6 s. Each format (ROS 2
sqlite3, ROS 2 MCAP, ROS 1) is read by ``planecal touches-from-bag --wrench`` in a child
process; the table gives its wall time, CPU time (user + sys) and peak resident memory
(``os.wait4``), the touches found against those written, and the largest joint error
against the exact poses. The load average (``/proc/loadavg``) is printed before and after
each run: on a busy machine the wall time exceeds the CPU time.

Target (issue 23): under 20 s and 300 MB for a 30-minute session at 500 Hz joints and 1 kHz
F/T (2.7 million messages).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

JOINT_HZ, FT_HZ = 500, 1000
MOVE_S, REST_S = 2.0, 1.0
T0_NS = 1_700_000_000 * 10**9
FORMATS = ("sqlite3", "mcap", "ros1")


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def touches(seconds: float, seed: int = 1):
    """The poses (k + 1, 6) rad of a session and its touch times (k,) s."""
    rng = np.random.default_rng(seed)
    period = MOVE_S + REST_S
    k = int(seconds // period)
    poses = np.radians(rng.uniform(-90, 90, size=(k + 1, 6)))
    return poses, np.arange(k) * period + MOVE_S + 0.2 + 0.005  # the 5 N ramp crossing


def session(seconds: float, seed: int = 1):
    """Joint samples, forces and the touch poses of a session (times s from its start)."""
    period = MOVE_S + REST_S
    k = int(seconds // period)
    poses, touch_t = touches(seconds, seed)
    tj = np.arange(int(seconds * JOINT_HZ)) / JOINT_HZ
    cyc = np.minimum((tj // period).astype(int), k - 1)
    ph = tj - cyc * period
    s = np.where(ph < MOVE_S, 0.5 - 0.5 * np.cos(np.pi * np.minimum(ph, MOVE_S) / MOVE_S), 1.0)
    q = poses[cyc] + s[:, None] * (poses[cyc + 1] - poses[cyc])
    tw = np.arange(int(seconds * FT_HZ)) / FT_HZ
    cw = np.minimum((tw // period).astype(int), k - 1)
    pw = tw - cw * period - MOVE_S - 0.2
    fz = -20.0 * np.clip(pw / 0.02, 0, 1) * (pw < 0.6)
    force = np.column_stack([np.zeros_like(tw), np.zeros_like(tw), fz])
    return tj, q, tw, force, poses[1:k + 1], touch_t


def _templates(ros: int):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    T = ts.types
    ser = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    stamp = T["builtin_interfaces/msg/Time"](sec=0x01020304, nanosec=0x05060708)
    hdr = (T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="base")
           if ros == 1 else T["std_msgs/msg/Header"](stamp=stamp, frame_id="base"))
    JS = T["sensor_msgs/msg/JointState"]
    marks = np.array([1.25, 2.25, 3.25, 4.25, 5.25, 6.25])
    js = bytes(ser(JS(header=hdr, name=[f"joint_{i}" for i in range(1, 7)], position=marks,
                      velocity=np.zeros(0), effort=np.zeros(0)), JS.__msgtype__))
    V = T["geometry_msgs/msg/Vector3"]
    ws = bytes(ser(T["geometry_msgs/msg/WrenchStamped"](
        header=hdr, wrench=T["geometry_msgs/msg/Wrench"](
            force=V(x=7.25, y=8.25, z=9.25), torque=V(x=0.0, y=0.0, z=0.0))),
        "geometry_msgs/msg/WrenchStamped"))
    return ts, (js, marks[0]), (ws, 7.25)


def _fill(template: tuple[bytes, float], t_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Rows of message bytes: the template with each row's stamp and values put at the
    template's offsets (the serialized marker values)."""
    raw, first = template
    a = np.tile(np.frombuffer(raw, np.uint8), (t_ns.size, 1))
    o = raw.find(np.uint32(0x01020304).tobytes())
    a[:, o:o + 4] = (t_ns // 10**9).astype("<u4").view(np.uint8).reshape(-1, 4)
    a[:, o + 4:o + 8] = (t_ns % 10**9).astype("<u4").view(np.uint8).reshape(-1, 4)
    v = raw.find(np.float64(first).tobytes())
    k = values.shape[1]
    a[:, v:v + 8 * k] = np.ascontiguousarray(values, "<f8").view(np.uint8).reshape(-1, 8 * k)
    return a


def write(path: Path, fmt: str, seconds: float) -> None:
    """Write the session as a bag (run in a child process: see ``main``)."""
    tj, q, tw, force, _, _ = session(seconds)
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.rosbag2.enums import StoragePlugin

    ros = 1 if fmt == "ros1" else 2
    ts, js, ws = _templates(ros)
    nj = (T0_NS + np.round(tj * 1e9)).astype(np.int64)
    nw = (T0_NS + np.round(tw * 1e9)).astype(np.int64)
    aj, aw = _fill(js, nj, q), _fill(ws, nw, force)
    # a check that the patched bytes are what rosbags reads back
    deser = ts.deserialize_ros1 if ros == 1 else ts.deserialize_cdr
    m = deser(aj[-1].tobytes(), "sensor_msgs/msg/JointState")
    assert np.array_equal(m.position, q[-1]) and m.header.stamp.nanosec == nj[-1] % 10**9
    if ros == 1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    latency = 2_000_000  # received 2 ms after the stamp
    with writer as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        cw = w.add_connection("/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped",
                              typestore=ts)
        every = np.r_[nj, nw]
        for k in np.argsort(every, kind="stable"):
            if k < nj.size:
                w.write(cj, int(nj[k]) + latency, aj[k].tobytes())
            else:
                w.write(cw, int(nw[k - nj.size]) + latency, aw[k - nj.size].tobytes())


def run_one(bag: Path, out: Path) -> dict:
    cmd = [str(Path(sys.executable).parent / "planecal"), "touches-from-bag", str(bag),
           "--joints", "/joint_states", "--wrench", "/ft_sensor/wrench", "--axis=-z",
           "--threshold-n", "5", "--plane", "table", "--out", str(out)]
    before = loadavg()
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    stdout, stderr = proc.stdout.read(), proc.stderr.read()  # type: ignore[union-attr]
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{stderr.decode()[-2000:]}")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "rss_mb": usage.ru_maxrss / 1024, "load": f"{before} -> {loadavg()}",
            "stdout": stdout.decode()}


def main() -> None:
    if sys.argv[1:2] == ["--write"]:  # the child that writes one bag
        write(Path(sys.argv[2]), sys.argv[3], float(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--messages", type=float, default=1e6,
                   help="messages in the bag (joints and forces; default 1e6)")
    g.add_argument("--minutes", type=float, help="session length instead (1500 messages/s)")
    ap.add_argument("--formats", default=",".join(FORMATS),
                    help=f"comma-separated, of {', '.join(FORMATS)}")
    ap.add_argument("--keep", metavar="DIR", help="write the bags here and keep them")
    args = ap.parse_args()
    seconds = args.minutes * 60 if args.minutes else args.messages / (JOINT_HZ + FT_HZ)
    # this process stays small: a child's peak RSS (wait4) counts the memory it was
    # forked with, so the bags are written by another child and only the poses kept here
    poses, touch_t = touches(seconds)
    poses = poses[1:]
    n = int(seconds * JOINT_HZ) + int(seconds * FT_HZ)
    tj_size, tw_size = int(seconds * JOINT_HZ), int(seconds * FT_HZ)
    print(f"session {seconds / 60:.1f} min: {tj_size} joint + {tw_size} wrench messages = "
          f"{n} ({n / 1e6:.2f}e6), {touch_t.size} touches; load {loadavg()}")
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bagbench_"))
    root.mkdir(parents=True, exist_ok=True)
    from planecal.data.io import read_touches

    rows = []
    try:
        for fmt in args.formats.split(","):
            bag = root / (f"session_{fmt}.bag" if fmt == "ros1" else f"session_{fmt}")
            if not bag.exists():
                t0 = time.perf_counter()
                subprocess.run([sys.executable, __file__, "--write", str(bag), fmt,
                                repr(seconds)], check=True)
                print(f"  wrote {bag} in {time.perf_counter() - t0:.1f} s (not timed)")
            tiny = root / (f"tiny_{fmt}.bag" if fmt == "ros1" else f"tiny_{fmt}")
            if not tiny.exists():
                subprocess.run([sys.executable, __file__, "--write", str(tiny), fmt, "6.0"],
                               check=True)
            r0 = run_one(tiny, root / f"tiny_{fmt}.csv")  # the fixed cost: imports, open
            r = run_one(bag, root / f"touches_{fmt}.csv")
            r["startup"] = r0["cpu"]
            got = read_touches(root / f"touches_{fmt}.csv", 6)
            times = np.array([float(p[1:]) for p in got.pose or ()])
            k = np.searchsorted(touch_t, times - 0.01)
            err = np.abs(got.theta - poses[np.clip(k, 0, poses.shape[0] - 1)]).max() \
                if got.count else np.nan
            size = sum(f.stat().st_size for f in ([bag] if bag.is_file() else bag.iterdir()))
            rows.append((fmt, size / 2**20, r, got.count, err))
            print(f"  {fmt}: {r['wall']:.1f} s wall, {r['cpu']:.1f} s CPU, {r['rss_mb']:.0f} MB "
                  f"peak RSS, {got.count}/{touch_t.size} touches, load {r['load']} (a 6 s bag: "
                  f"{r0['cpu']:.2f} s CPU, {r0['rss_mb']:.0f} MB)")
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print()
    print("| format | bag MB | messages | wall s | CPU s | startup CPU s | CPU us/msg | "
          "peak RSS MB | touches | max joint error mrad |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for fmt, mb, r, count, err in rows:
        per = (r["cpu"] - r["startup"]) / n
        print(f"| {fmt} | {mb:.0f} | {n} | {r['wall']:.1f} | {r['cpu']:.1f} | "
              f"{r['startup']:.2f} | {per * 1e6:.2f} | {r['rss_mb']:.0f} | "
              f"{count}/{touch_t.size} | {err * 1e3:.2g} |")
    print("\ntarget: 30 min at 500 Hz + 1 kHz (2.7e6 messages) in < 20 s and < 300 MB; "
          "startup + 2.7e6 x (CPU per message): "
          + ", ".join(f"{fmt} {r['startup'] + 2.7e6 * (r['cpu'] - r['startup']) / n:.1f} s"
                      for fmt, _, r, _, _ in rows))
    print(f"load average at the end: {loadavg()}")


if __name__ == "__main__":
    main()
