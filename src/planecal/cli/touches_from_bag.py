"""planecal touches-from-bag: a touch CSV from a ROS 1 or ROS 2 bag (no ROS needed)."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.data.io import check_not_input, split_list, write_touches
from planecal.data.rosbag import AXES, read_bag, touch_events
from planecal.errors import InputError

HELP = ("read a ROS 1 or ROS 2 bag (rosbags package, no ROS installation) and write the "
        "joint positions at each touch as a touch CSV (deg)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", metavar="BAG", help="ROS 1 .bag file or ROS 2 bag directory")
    p.add_argument("--joints", required=True, metavar="TOPIC",
                   help="sensor_msgs/JointState topic, e.g. /joint_states")
    p.add_argument("--names", metavar="J1,J2,...",
                   help="joints to write as q1..qn, in this order (default: the order of the "
                        "first joint message); messages are matched by name")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--trigger", metavar="TOPIC",
                   help="a touch is a message on this topic (any type; its header stamp, "
                        "else its bag time)")
    g.add_argument("--wrench", metavar="TOPIC",
                   help="a touch is the force of this geometry_msgs/WrenchStamped topic "
                        "rising above --threshold-n along --axis")
    g.add_argument("--still-deg", type=float, metavar="DEG",
                   help="a touch is the robot coming to rest: every joint within DEG for "
                        "--still-s seconds")
    p.add_argument("--axis", default="z", choices=AXES,
                   help="probe axis in the force sensor frame (default z: the magnitude of "
                        "the z force; --axis=-z or --axis=+z: that signed component)")
    p.add_argument("--threshold-n", type=float, default=5.0, metavar="N",
                   help="contact force threshold, N (default 5; re-armed below half of it)")
    p.add_argument("--still-s", type=float, default=0.5, metavar="S",
                   help="rest duration of a --still-deg touch, s (default 0.5)")
    pl = p.add_mutually_exclusive_group()
    pl.add_argument("--plane", metavar="LABEL", help="plane label of every touch")
    pl.add_argument("--plane-topic", metavar="TOPIC",
                    help="std_msgs/String topic; a touch gets the latest label before it")
    p.add_argument("--time", choices=("header", "bag"), default="header",
                   help="message times: header stamps where set (default) or bag times")
    p.add_argument("--max-gap-s", type=float, default=0.1, metavar="S",
                   help="refuse a touch between joint messages further apart (default 0.1)")
    p.add_argument("--max-speed-deg-s", type=float, default=0.5, metavar="DEG_S",
                   help="refuse a touch while a joint moves faster, deg/s (default 0.5)")
    p.add_argument("--min-gap-s", type=float, default=0.5, metavar="S",
                   help="refuse a touch sooner than this after the previous one (default 0.5)")
    p.add_argument("--out", required=True, metavar="TOUCHES.csv")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _positive(value: float, option: str, zero_ok: bool = False) -> None:
    if not np.isfinite(value) or value < 0 or (value == 0 and not zero_ok):
        kind = "non-negative" if zero_ok else "positive"
        raise InputError(f"{option} {value:g}: must be a {kind} number")


def run(args: argparse.Namespace) -> int:
    check_not_input(args.out, [args.bag])
    _positive(args.threshold_n, "--threshold-n")
    _positive(args.still_s, "--still-s")
    _positive(args.max_gap_s, "--max-gap-s")
    _positive(args.max_speed_deg_s, "--max-speed-deg-s")
    _positive(args.min_gap_s, "--min-gap-s", zero_ok=True)
    if args.still_deg is not None:
        _positive(args.still_deg, "--still-deg")
    if args.plane is not None and (not args.plane.strip() or "," in args.plane):
        raise InputError(f"--plane {args.plane!r}: give a non-empty label without commas")
    names = tuple(split_list(args.names)) or None
    mode = "trigger" if args.trigger else "wrench" if args.wrench else "still"
    streams = read_bag(args.bag, args.joints, names=names, trigger=args.trigger,
                       wrench=args.wrench, plane=args.plane_topic, time=args.time)
    ev = touch_events(streams, mode=mode, axis=args.axis, threshold=args.threshold_n,
                      still_tol=np.radians(args.still_deg or 0.0), still_s=args.still_s,
                      plane=args.plane, max_gap=args.max_gap_s,
                      max_speed=np.radians(args.max_speed_deg_s), min_gap=args.min_gap_s)
    source = {"trigger": f"--trigger {args.trigger}", "wrench": f"--wrench {args.wrench}",
              "still": f"--still-deg {args.still_deg:g} --still-s {args.still_s:g}"
              if args.still_deg is not None else ""}[mode]
    kept = ev.kept
    lines = [f"{args.bag}: {ev.t.size} touch event(s) ({ev.kind}, {source}), "
             f"{int(kept.sum())} kept, {int((~kept).sum())} rejected; joints "
             f"{', '.join(ev.names)} from {args.joints}"
             + (f" ({streams.skipped} joint messages without them skipped)"
                if streams.skipped else "")]
    lines += [f"  rejected touch at t = {ev.t[i]:.3f} s: {ev.reasons[i]}"
              for i in np.flatnonzero(~kept)]
    lines += [f"  note: {n}" for n in ev.notes]
    if not kept.any():
        detail = "; ".join(lines[1:])[:300] if len(lines) > 1 else "no events"
        raise InputError(f"{args.bag}: no touches found with {source} ({detail}); check the "
                         "topic and the options")
    if ev.plane is not None:
        for i in np.flatnonzero(kept):
            lab = str(ev.plane[i])
            if not lab or "," in lab:
                raise InputError(f"{args.bag}: plane label {lab!r} at t = {ev.t[i]:.3f} s "
                                 "must be non-empty and without commas")
    touches = ev.touches(source=args.bag)
    planes = sorted(set(touches.plane)) if touches.plane is not None else []
    write_touches(args.out, touches, comments=(
        f"planecal touches-from-bag {args.bag}: {touches.count} touches ({ev.kind}), joints "
        f"{', '.join(ev.names)} from {args.joints}",
        "pose = t<seconds from the bag start>; q1..qn = joint positions (deg) interpolated "
        "linearly to the touch time" + (f"; planes {', '.join(planes)}" if planes else ""),
    ))
    if not args.quiet:
        print("\n".join(lines))
        if planes:
            counts = {lab: touches.plane.count(lab) for lab in planes} if touches.plane else {}
            print("planes: " + ", ".join(f"{k} ({v})" for k, v in counts.items()))
        print(f"wrote {args.out}")
    return 0
