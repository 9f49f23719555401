"""planecal plan: propose N touch poses (joint angles and tip points) to teach the robot."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.select import add_common, choose, generate
from planecal.cli.touch_program import add_program_arguments, check_program_args, write_program
from planecal.core.limits import MAX_TOUCHES, int_option, seed_option
from planecal.core.problem import Touches
from planecal.data.io import check_outputs, load_robot, write_touches
from planecal.design.sequential import NextTouches, next_touches, posterior_from_record
from planecal.errors import InputError
from planecal.output.htmlreport import load_result
from planecal.robot.describe import RobotDescription, description_fk

HELP = ("propose N touch poses on one or several planes (joint angles and probe tip points) "
        "chosen for observability on the nominal robot; any robot")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument("--candidates", type=int, default=5000, metavar="M",
                   help="how many random reachable candidate poses to generate and choose "
                        "from (a count; default 5000)")
    p.add_argument("--out", required=True, metavar="PLAN.csv",
                   help="the plan: a touch CSV (pose, plane for a description, q1..qn in "
                        "degrees; identification model: x,y,z tip points in frame -1; "
                        "description: tip points in the base frame as '#' comment lines)")
    p.add_argument("--after", metavar="RESULT.json",
                   help="sequential design: choose the touches (on the planes given) that most "
                        "reduce what that calibration could not determine (its predicted "
                        "frame-free 3-D error), instead of an index on the nominal robot")
    add_program_arguments(p)  # --program, --program-out (issue 16.2)


def sequential_lines(nxt: NextTouches, source: str) -> list[str]:
    """What ``--after`` chose, and its predicted effect."""
    lines = [f"sequential design on the posterior of {source}: predicted frame-free 3-D "
             f"error (the calibration's part, without the unmodelled error) "
             f"{nxt.frame_free_before:.3f} mm now, {nxt.frame_free_after:.3f} mm with these "
             f"{nxt.indices.size} touches"]
    if nxt.new_planes:
        lines.append(f"new plane(s) {', '.join(nxt.new_planes)}: seeded with their widest-"
                     "spread candidates (a plane's own 3 parameters must be learnt first)")
    for nm, (a, b) in nxt.at_fault.items():
        lines.append(f"  at fault {nm}: posterior/prior std {a:.2f} now, {b:.2f} after")
    return lines


def run(args: argparse.Namespace) -> int:
    int_option(args.count, "--count", 1, int(MAX_TOUCHES.value), MAX_TOUCHES)
    int_option(args.candidates, "--candidates", 1, int(MAX_TOUCHES.value), MAX_TOUCHES)
    seed_option(args.seed)
    check_outputs([("--out", args.out)], [args.robot, args.planes, args.after])
    check_program_args(args, [args.robot, args.planes, args.after])  # --program (issue 16.2)
    if args.candidates < args.count:
        raise InputError(f"--candidates {args.candidates} must be >= --count {args.count}")
    post = None
    if args.after:
        record = load_result(args.after)
        post = posterior_from_record(record, args.after)
        if args.fix:
            raise InputError("--fix is for a plan on the nominal robot; --after uses the "
                             "calibration's own free parameters")
    robot = load_robot(args.robot)
    rng = np.random.default_rng(args.seed)
    touches = generate(robot, args.candidates, args, rng)
    if post is None:
        sel, lines = choose(robot, args.fix, touches, args.count, args.index, rng,
                            quiet=args.quiet)
        how = f"by {args.index}"
    else:
        labels = touches.plane or (post.reference,) * touches.count
        nxt = next_touches(post, touches.theta, tuple(labels), args.count,
                           prior_std=record["posterior"].get("prior_std") or {})
        sel, lines = nxt.indices, sequential_lines(nxt, args.after)
        how = f"by sequential design on the posterior of {args.after}"
    plan = touches.subset(sel)
    names = tuple(f"P{i + 1:03d}" for i in range(plan.count))
    plan = Touches(theta=plan.theta, pose=names, plane=plan.plane, points=plan.points)
    head = (f"planecal plan: {args.count} touch poses for robot {robot.name}, chosen from "
            f"{args.candidates} random reachable poses (seed {args.seed}) {how}")
    if isinstance(robot, RobotDescription):
        tips = description_fk(robot, plan.theta)
        comments = (head, "q1..qn: joint readings (deg) of the nominal robot; plane: the "
                    "plane touched. Teach the robot to touch each tip point (below, base "
                    "frame, mm); record the joint readings.",
                    *(f"tip {nm} {lab}: {x:.3f}, {y:.3f}, {z:.3f}"
                      for nm, lab, (x, y, z) in zip(names, plan.plane or (), tips,
                                                    strict=True)))
    else:
        comments = (head, "q1..qn: joint angles (deg) of the nominal model; x,y,z: probe tip "
                    "point on the plane, frame -1 (mm). Teach the robot to touch each point; "
                    "record the joint readings.")
    write_touches(args.out, plan, comments=comments)
    program_line = write_program(args, robot, plan)  # --program (issue 16.2)
    if not args.quiet:
        print("\n".join(lines))
        print(f"wrote {args.count} poses to {args.out}")
        if program_line:
            print(program_line)
    return 0
