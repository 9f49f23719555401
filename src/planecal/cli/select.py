"""planecal select: choose the N touches of a candidate set that maximise an index."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.fixing import parse_robot_fix
from planecal.cli.posestudy import parse_region
from planecal.cli.progress import progress
from planecal.core.limits import MAX_TOUCHES, float_option, int_option, seed_option
from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.describesim import TouchSide, robot_side
from planecal.data.io import (
    check_outputs,
    load_robot,
    read_touches,
    write_touches,
)
from planecal.data.planespec import planes_from_options
from planecal.design.clearance import (
    MAX_CLEARANCE_MM,
    KeepOut,
    description_keep_out,
    model_keep_out,
)
from planecal.design.plan import default_tilt, generate_candidates
from planecal.design.poses import IntArray
from planecal.design.select import select_touches
from planecal.errors import InputError
from planecal.output.text import selection_lines
from planecal.robot.describe import RobotDescription


def touch_sides(robot: RobotDescription, args: argparse.Namespace,
                rng: np.random.Generator) -> tuple[TouchSide, ...]:
    """The planes of --planes/--plane as the robot touches them (a description)."""
    planes = planes_from_options(args.planes, args.plane)
    if not planes:
        raise InputError(f"{robot.name} is a robot description: give the touch planes in its "
                         "base frame, --planes PLANES.yaml or --plane 'LABEL: z = MM'")
    if args.region_mm:
        raise InputError("--region-mm is for an identification model (frame -1); for a robot "
                         "description give region: [U, V] (mm) in the planes file")
    tilt = tilt_of(args, robot)
    return tuple(robot_side(robot, pl, tilt, rng) for pl in planes)


def check_clearance_options(args: argparse.Namespace) -> None:
    float_option(args.clearance_mm, "--clearance-mm", 0.0, MAX_CLEARANCE_MM)
    float_option(args.plane_clearance_mm, "--plane-clearance-mm", 0.0, MAX_CLEARANCE_MM)


def tilt_of(args: argparse.Namespace, robot: Model | RobotDescription) -> float:
    if args.tilt_max_deg is None:
        return default_tilt(robot)
    if not 0.0 <= args.tilt_max_deg < 90.0:
        raise InputError(f"--tilt-max-deg {args.tilt_max_deg:g}: must be in [0, 90)")
    return float(args.tilt_max_deg)


def keep_out_of(robot: Model | RobotDescription, args: argparse.Namespace,
                rng: np.random.Generator) -> tuple[tuple[TouchSide, ...], KeepOut]:
    """The planes as touched (a description) and what generated touches keep clear of."""
    clear = {"body_mm": args.clearance_mm, "plane_mm": args.plane_clearance_mm}
    if isinstance(robot, RobotDescription):
        sides = touch_sides(robot, args, rng)
        return sides, description_keep_out(robot, sides, **clear)
    if args.planes or args.plane:
        raise InputError("--planes/--plane are for a robot description; an identification "
                         "model's plane is p_z = 0 of frame -1 (use --region-mm)")
    return (), model_keep_out(robot, **clear)


def generate(robot: Model | RobotDescription, count: int, args: argparse.Namespace,
             rng: np.random.Generator,
             where: tuple[tuple[TouchSide, ...], KeepOut] | None = None) -> Touches:
    """``design.plan.generate_candidates`` with the planes, region, tilt and clearances of
    the options (``where``: ``keep_out_of``'s result, computed here when None)."""
    if count < 1:
        raise InputError("--generate/--candidates count must be >= 1")
    sides, keep_out = where if where is not None else keep_out_of(robot, args, rng)
    if isinstance(robot, RobotDescription):
        return generate_candidates(robot, count, rng, sides=sides,
                                   tilt_max_deg=tilt_of(args, robot), keep_out=keep_out)
    return generate_candidates(robot, count, rng, tilt_max_deg=tilt_of(args, robot),
                               region_mm=parse_region(args.region_mm).get("region_mm"),
                               keep_out=keep_out)


def choose(robot: Model | RobotDescription, fix: list[str] | None, touches: Touches,
           count: int, index: str, rng: np.random.Generator, quiet: bool = False
           ) -> tuple[IntArray, list[str]]:
    """Selected row numbers and the report lines (``design.select.select_touches``).

    ``fix``: the --fix items (an identification model's names; a description's DH-table
    entries in the user's terms, or names); None: auto-fix."""
    fixed, entries, robot = parse_robot_fix(fix, robot)
    with progress(None, "select", quiet=quiet, unit="round") as update:
        sel = select_touches(robot, touches, count, index, fixed, rng, progress=update,
                             fixed_entries=entries or None)
    return sel.indices, selection_lines(sel)


def run(args: argparse.Namespace) -> int:
    top = int(MAX_TOUCHES.value)
    int_option(args.count, "--count", 1, top, MAX_TOUCHES)
    if args.generate is not None:
        int_option(args.generate, "--generate", 1, top, MAX_TOUCHES)
    seed_option(args.seed)
    check_clearance_options(args)
    inputs = [args.candidates, args.robot, args.planes]
    check_outputs([("--out", args.out)], inputs)
    model = load_robot(args.robot)
    rng = np.random.default_rng(args.seed)
    if args.candidates:
        touches = read_touches(args.candidates, model.n_joints)
        src = args.candidates
    else:
        touches = generate(model, args.generate, args, rng)
        src = f"{args.generate} generated poses (seed {args.seed})"
    sel, lines = choose(model, args.fix, touches, args.count, args.index, rng,
                        quiet=args.quiet)
    write_touches(args.out, touches.subset(sel), comments=(
        f"planecal select: {args.count} of {src}, robot {model.name}, index {args.index}",
        "joint readings q1..qn in degrees" + ("; x,y,z = probe tip point on the plane (mm)"
                                              if touches.points is not None else ""),
    ))
    if not args.quiet:
        print("\n".join(lines))
        print(f"wrote {args.out}")
    return 0
