"""planecal touches-from-bag: a touch CSV from a ROS 1 or ROS 2 bag (no ROS needed)."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.progress import progress
from planecal.core.limits import MAX_BAG_MESSAGES
from planecal.data.bagdecode import printable
from planecal.data.io import check_not_input, load_robot, split_list, write_touches
from planecal.data.rosbag import AXES, EventRules, bag_files, touches_from_bag
from planecal.errors import InputError

HELP = ("read a ROS 1 or ROS 2 bag (rosbags package, no ROS installation) and write the "
        "joint positions at each touch as a touch CSV (deg). The bag is streamed in receive "
        f"order with bounded memory (at most {MAX_BAG_MESSAGES.default:.0f} messages on the "
        f"topics read: {MAX_BAG_MESSAGES.env} raises it). Every event that is not kept is "
        "listed with its time and reason.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", metavar="BAG", help="ROS 1 .bag file or ROS 2 bag directory")
    p.add_argument("--joints", required=True, metavar="TOPIC",
                   help="sensor_msgs/JointState topic, e.g. /joint_states")
    p.add_argument("--names", metavar="J1,J2,...",
                   help="joints to write as q1..qn, in chain order; messages are matched by "
                        "name (default: the --robot's joint names, else the one joint set "
                        "the topic carries; refused when it carries several)")
    p.add_argument("--robot", metavar="ROBOT",
                   help="built-in name or robot YAML (DH table with name: keys, or a URDF): "
                        "its joint names set the order, and each touch is scored by its "
                        "distance to its plane under the nominal model (far outliers "
                        "dropped, see --outliers)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--trigger", metavar="TOPIC",
                   help="a touch is a message on this topic (any type; its stamp: a Header, "
                        "a message with a header, a Time; else its bag time)")
    g.add_argument("--wrench", metavar="TOPIC",
                   help="a touch is the force of this geometry_msgs/WrenchStamped topic "
                        "rising above --threshold-n along --axis for --min-contact-s")
    g.add_argument("--still-deg", type=float, metavar="DEG",
                   help="a touch is the robot coming to rest: every joint within DEG for "
                        "--still-s seconds, in a rest of at least --min-dwell-s")
    p.add_argument("--axis", default="z", choices=AXES,
                   help="probe axis in the force sensor frame (default z: the magnitude of "
                        "the z force; --axis=-z or --axis=+z: that signed component)")
    p.add_argument("--threshold-n", type=float, default=5.0, metavar="N",
                   help="contact force threshold, N (default 5; re-armed below half of it)")
    p.add_argument("--min-contact-s", type=float, default=0.05, metavar="S",
                   help="a force edge counts when the force stays above half the threshold "
                        "this long, s (default 0.05: a spike is no contact)")
    p.add_argument("--still-s", type=float, default=0.5, metavar="S",
                   help="rest duration of a --still-deg touch, s (default 0.5)")
    p.add_argument("--min-dwell-s", type=float, metavar="S",
                   help="a rest counts when it lasts this long in all, s (default: --still-s)")
    pl = p.add_mutually_exclusive_group()
    pl.add_argument("--plane", metavar="LABEL", help="plane label of every touch")
    pl.add_argument("--plane-topic", metavar="TOPIC",
                    help="std_msgs/String topic; a touch gets the latest label before it")
    p.add_argument("--time", choices=("header", "bag"), default="header",
                   help="message times: header stamps where set, else the bag time "
                        "(default), or bag (receive) times for every message")
    p.add_argument("--max-gap-s", type=float, default=0.1, metavar="S",
                   help="refuse a touch between joint messages further apart (default 0.1)")
    p.add_argument("--max-speed-deg-s", type=float, default=10.0, metavar="DEG_S",
                   help="refuse a touch while a joint moves faster at it or in the "
                        "--speed-window-s before it, deg/s (default 10: accepts guarded moves "
                        "of a few mm/s, such as plan --program's 5 mm/s)")
    p.add_argument("--speed-window-s", type=float, default=0.1, metavar="S",
                   help="the approach window of the speed gate, s (default 0.1)")
    p.add_argument("--min-gap-s", type=float, default=0.5, metavar="S",
                   help="refuse a touch sooner than this after the previous one (default 0.5)")
    p.add_argument("--window-s", type=float, default=10.0, metavar="S",
                   help="joint history kept while streaming, s: an event stamped longer "
                        "before the newest joint message is refused (default 10)")
    p.add_argument("--outliers", choices=("remove", "report"), default="remove",
                   help="with --robot: 'remove' drops touches far from their plane under the "
                        "nominal model (listed with their times), 'report' only lists them "
                        "(default remove)")
    p.add_argument("--out", required=True, metavar="TOUCHES.csv")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _positive(value: float, option: str, zero_ok: bool = False) -> None:
    if not np.isfinite(value) or value < 0 or (value == 0 and not zero_ok):
        kind = "non-negative" if zero_ok else "positive"
        raise InputError(f"{option} {value:g}: must be a {kind} number")


def _label_problem(label: str) -> str | None:
    if not label:
        return "is empty"
    if "," in label:
        return "has a comma"
    if not label.isprintable():
        return "has a control character (a newline, tab, ...)"
    return None


def _options(args: argparse.Namespace) -> EventRules:
    _positive(args.threshold_n, "--threshold-n")
    _positive(args.min_contact_s, "--min-contact-s", zero_ok=True)
    _positive(args.still_s, "--still-s")
    _positive(args.max_gap_s, "--max-gap-s")
    _positive(args.max_speed_deg_s, "--max-speed-deg-s")
    _positive(args.speed_window_s, "--speed-window-s", zero_ok=True)
    _positive(args.min_gap_s, "--min-gap-s", zero_ok=True)
    _positive(args.window_s, "--window-s")
    if args.min_dwell_s is not None:
        _positive(args.min_dwell_s, "--min-dwell-s", zero_ok=True)
    if args.still_deg is not None:
        _positive(args.still_deg, "--still-deg")
    if args.plane is not None:
        bad = _label_problem(args.plane.strip())
        if bad:
            raise InputError(f"--plane {printable(args.plane)}: the label {bad}; give a "
                             "non-empty label without commas or control characters")
    if args.window_s < args.max_gap_s + args.speed_window_s:
        raise InputError(f"--window-s {args.window_s:g}: must be at least --max-gap-s plus "
                         "--speed-window-s")
    mode = "trigger" if args.trigger else "wrench" if args.wrench else "still"
    return EventRules(
        mode=mode, axis=args.axis, threshold=args.threshold_n,
        min_contact=args.min_contact_s, still_tol=float(np.radians(args.still_deg or 1.0)),
        still_s=args.still_s, min_dwell=args.min_dwell_s, max_gap=args.max_gap_s,
        max_speed=float(np.radians(args.max_speed_deg_s)), speed_window=args.speed_window_s,
        min_gap=args.min_gap_s, window=args.window_s,
        plane=args.plane.strip() if args.plane is not None else None)


def run(args: argparse.Namespace) -> int:
    rules = _options(args)
    _, files = bag_files(args.bag)  # refuses a FIFO, a device, a missing bag
    check_not_input(args.out, [args.robot, files])
    robot = load_robot(args.robot) if args.robot is not None else None
    names = tuple(split_list(args.names)) or None
    bag = printable(args.bag)
    with progress(None, "touches-from-bag", quiet=args.quiet, unit="msg") as update:
        bar = getattr(update, "__self__", None)

        def total(n: int) -> None:
            if bar is not None:
                bar.total = n
                bar.refresh()

        ev = touches_from_bag(args.bag, args.joints, rules, names=names, robot=robot,
                              trigger=args.trigger, wrench=args.wrench,
                              plane=args.plane_topic, time=args.time, progress=update,
                              total=total, outliers=args.outliers)
    source = {"trigger": f"--trigger {args.trigger}", "wrench": f"--wrench {args.wrench}",
              "still": f"--still-deg {args.still_deg:g} --still-s {args.still_s:g}"
              if args.still_deg is not None else ""}[rules.mode]
    kept = ev.kept
    names_used = ", ".join(printable(nm) for nm in ev.names)
    lines = [f"{bag}: {ev.t.size} touch event(s) ({ev.kind}, {source}), "
             f"{int(kept.sum())} kept, {int((~kept).sum())} rejected; joints "
             f"{names_used} from {args.joints}"]
    lines += [f"  times: {t}" for t in ev.times]
    lines += [f"  rejected touch at t = {ev.t[i]:.3f} s: {ev.reasons[i]}"
              for i in np.flatnonzero(~kept)]
    lines += [f"  note: {n}" for n in ev.notes]
    if not kept.any():
        detail = "; ".join(x.strip() for x in lines[1:])[:400] if len(lines) > 1 \
            else "no events"
        raise InputError(f"{bag}: no touches found with {source} ({detail}); check the "
                         "topic and the options")
    if ev.plane is not None:
        for i in np.flatnonzero(kept):
            lab = str(ev.plane[i])
            bad = _label_problem(lab)
            if bad:
                raise InputError(f"{bag}: plane label {printable(lab)} at t = {ev.t[i]:.3f} s "
                                 f"{bad}; a label must be non-empty, without commas or "
                                 "control characters")
    touches = ev.touches(source=str(args.bag))
    planes = sorted(set(touches.plane)) if touches.plane is not None else []
    write_touches(args.out, touches, comments=(
        f"planecal touches-from-bag {bag}: {touches.count} touches ({ev.kind}), joints "
        f"{names_used} from {printable(args.joints)}",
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
