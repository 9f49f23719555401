"""planecal touches-from-bag: a touch CSV from a ROS 1 or ROS 2 bag (no ROS needed)."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.progress import progress
from planecal.data.bagdecode import printable
from planecal.data.io import check_not_input, load_robot, split_list, write_touches
from planecal.data.rosbag import EventRules, bag_files, touches_from_bag
from planecal.errors import InputError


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
