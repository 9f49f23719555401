"""planecal plan: propose N touch poses (joint angles and tip points) to teach the robot."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.select import check_clearance_options, choose, generate, keep_out_of
from planecal.cli.touch_program import (
    check_program_args,
    check_program_robot,
    program_text,
)
from planecal.core.limits import MAX_TOUCHES, int_option, seed_option
from planecal.core.problem import Touches
from planecal.data.io import check_outputs, load_robot, touches_to_csv, write_text
from planecal.design.sequential import NextTouches, next_touches, posterior_from_record
from planecal.errors import InputError
from planecal.output.htmlreport import load_result
from planecal.output.program import program_targets, touch_order
from planecal.robot.describe import RobotDescription, description_fk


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
    check_clearance_options(args)
    check_program_args(args)  # --program (issue 16.2)
    check_outputs([("--out", args.out), ("--program-out", args.program_out)],
                  [args.robot, args.planes, args.after])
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
    check_program_robot(args, robot)  # URScript for a UR arm only, before any work
    rng = np.random.default_rng(args.seed)
    where = keep_out_of(robot, args, rng)
    touches = generate(robot, args.candidates, args, rng, where)
    targets = None
    if args.program is not None:  # plan only touches whose programme keeps clear
        targets = program_targets(robot, touches, where[1])
        ok = targets.ok
        if ok.sum() < args.count:
            example = next(r for r in targets.reasons if r)
            raise InputError(f"only {int(ok.sum())} of {touches.count} candidates can be "
                             f"programmed (the others: e.g. {example}); give more "
                             "--candidates, planes the robot reaches better, or fewer --count")
        touches, targets = touches.subset(ok), targets.subset(ok)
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
    if targets is not None:  # the programme's order: plane by plane, short joint moves
        chosen = touches.subset(sel)
        sel = np.asarray(sel)[touch_order(targets.subset(sel).q_above, chosen.plane)]
    plan = touches.subset(sel)
    names = tuple(f"P{i + 1:03d}" for i in range(plan.count))
    plan = Touches(theta=plan.theta, pose=names, plane=plan.plane, points=plan.points)
    head = (f"planecal plan: {args.count} touch poses for robot {robot.name}, chosen from "
            f"{touches.count} random reachable poses (seed {args.seed}) {how}; "
            f"{where[1].describe()}")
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
    csv = touches_to_csv(plan, comments=comments)
    program = None
    if targets is not None:  # both texts made before either file is written
        program = program_text(args, robot, plan, targets.subset(sel), where[1])
    write_text(args.out, csv)
    if program is not None:
        write_text(args.program_out, program[0])
    if not args.quiet:
        print("\n".join(lines))
        print(f"wrote {args.count} poses to {args.out}")
        if program is not None:
            print(program[1])
    return 0
