"""planecal plan: propose N touch poses (joint angles and tip points) to teach the robot."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.select import add_common, choose, generate
from planecal.data.io import check_outputs, load_model, write_touches
from planecal.errors import InputError

HELP = ("propose N touch poses on a plane region (joint angles and probe tip points) chosen "
        "for observability on the nominal model")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument("--candidates", type=int, default=5000, metavar="M",
                   help="random reachable candidate poses generated (default 5000)")
    p.add_argument("--out", required=True, metavar="PLAN.csv")


def run(args: argparse.Namespace) -> int:
    from planecal.core.limits import MAX_TOUCHES, int_option, seed_option

    int_option(args.count, "--count", 1, int(MAX_TOUCHES.value), MAX_TOUCHES)
    int_option(args.candidates, "--candidates", 1, int(MAX_TOUCHES.value), MAX_TOUCHES)
    seed_option(args.seed)
    check_outputs([("--out", args.out)], [args.robot])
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
    if not args.quiet:
        print("\n".join(lines))
        print(f"wrote {args.out}")
    return 0
