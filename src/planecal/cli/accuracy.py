"""planecal accuracy: 3-D accuracy of a robot model against external points (laser tracker)."""

from __future__ import annotations

import argparse

from planecal.data.io import check_not_input, load_robot, read_touch_files, write_json
from planecal.errors import InputError
from planecal.identification.accuracy import AccuracyReport, accuracy
from planecal.identification.trust import outside_span


def _row(name: str, r: AccuracyReport) -> str:
    ax = r.per_axis_rms_mm
    return (f"{name:28}{r.rms_mm:>9.4f}{r.max_mm:>9.4f}   {ax[0]:.3f} {ax[1]:.3f} {ax[2]:.3f}"
            f"{r.interdistance_rms_mm:>12.4f}{r.interdistance_max_mm:>9.4f}")


def _outside(robot, theta) -> int | None:
    """Points outside the span the model was calibrated on, or None when it records none."""
    span = getattr(robot, "meta", {}).get("calibrated_span")
    if span is None:
        return None
    return outside_span(theta, {**span, "joints": [f"joint{j + 1}"
                                                   for j in range(theta.shape[1])]})[0]


def run(args: argparse.Namespace) -> int:
    paths = [p for p in (args.points or "").split(",") if p.strip()]
    check_not_input(args.out, [*paths, args.robot, *(args.model or [])])
    nominal = load_robot(args.robot)
    touches, paths = read_touch_files(paths, nominal.n_joints)
    if touches.points is None:
        raise InputError(f"{args.points}: no x,y,z columns; give measured points")
    robots = {f"nominal ({args.robot})": nominal}
    for m in args.model or []:
        robots[m] = load_robot(m)
    reports = {name: accuracy(rb, touches.theta, touches.points, source=",".join(paths))
               for name, rb in robots.items()}
    if args.out:
        write_json(args.out, {"points": paths, "count": touches.count, "models": {
            name: {"rms_mm": r.rms_mm, "max_mm": r.max_mm,
                   "per_axis_rms_mm": r.per_axis_rms_mm.tolist(),
                   "interdistance_rms_mm": r.interdistance_rms_mm,
                   "interdistance_max_mm": r.interdistance_max_mm,
                   "marker_mm": r.fit.marker.tolist(),
                   "residuals_mm": r.residuals.tolist(),
                   "outside_calibrated_span": _outside(robots[name], touches.theta)}
            for name, r in reports.items()}})
    if not args.quiet:
        print(f"planecal accuracy: {touches.count} points, instrument frame and marker fitted "
              "per model (mm)")
        print(f"{'model':28}{'3-D RMS':>9}{'max':>9}   {'x, y, z RMS':17}{'dist RMS':>12}"
              f"{'max':>9}")
        for name, r in reports.items():
            print(_row(name, r))
        for name, rb in robots.items():
            span = getattr(rb, "meta", {}).get("calibrated_span")
            if span is None:
                continue
            count, joints = outside_span(touches.theta, {**span, "joints": [
                f"joint{j + 1}" for j in range(touches.theta.shape[1])]})
            if count:
                print(f"note: {count} of {touches.count} points lie outside the span of "
                      f"readings {name} was calibrated on (joint(s) {', '.join(joints)}): "
                      "it is claimed only inside it")
        if args.out:
            print(f"wrote {args.out}")
    return 0
