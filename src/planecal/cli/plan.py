"""planecal plan: propose N touch poses (joint angles and tip points) to teach the robot."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.select import add_common, choose, generate
from planecal.cli.touch_program import add_program_arguments, check_program_args, write_program
from planecal.data.io import check_not_input, load_model, write_touches
from planecal.errors import InputError

HELP = ("propose N touch poses on a plane region (joint angles and probe tip points) chosen "
        "for observability on the nominal model")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument("--candidates", type=int, default=5000, metavar="M",
                   help="random reachable candidate poses generated (default 5000)")
    p.add_argument("--out", required=True, metavar="PLAN.csv")
    add_program_arguments(p)  # --program, --program-out (issue 16.2)


def run(args: argparse.Namespace) -> int:
    check_not_input(args.out, [args.robot])
    check_program_args(args, [args.robot])  # --program (issue 16.2)
    if args.candidates < args.count:
        raise InputError(f"--candidates {args.candidates} must be >= --count {args.count}")
    model = load_model(args.robot)
    rng = np.random.default_rng(args.seed)
    touches = generate(model, args.candidates, args.region_mm, args.tilt_max_deg, rng)
    sel, lines = choose(model, args.fix, touches, args.count, args.index, rng,
                        quiet=args.quiet)
    plan = touches.subset(sel)
    plan = type(plan)(theta=plan.theta, pose=tuple(f"P{i + 1:03d}" for i in range(plan.count)),
                      points=plan.points)
    write_touches(args.out, plan, comments=(
        f"planecal plan: {args.count} touch poses for robot {model.name}, chosen from "
        f"{args.candidates} random reachable poses (seed {args.seed}) by {args.index}",
        "q1..qn: joint angles (deg) of the nominal model; x,y,z: probe tip point on the "
        "plane, frame -1 (mm). Teach the robot to touch each point; record the joint "
        "readings.",
    ))
    program_line = write_program(args, model, plan)  # --program (issue 16.2)
    if not args.quiet:
        print("\n".join(lines))
        print(f"wrote {args.out}")
        if program_line:  # --program (issue 16.2)
            print(program_line)
    return 0
