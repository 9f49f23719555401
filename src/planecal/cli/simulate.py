"""planecal simulate: simulated plane touches of a true robot."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.common import parse_floats
from planecal.core.limits import MAX_TOUCHES, float_option, int_option, seed_option
from planecal.data.io import Touches, check_outputs, load_model, save_model, write_touches
from planecal.data.simulate import TouchPlan, check_simulation_size, simulate, true_robot
from planecal.errors import InputError

HELP = "simulate plane touches (joint readings) of a true robot"


def parse_errors(text: str) -> tuple[str, float, float]:
    """'table3' | 'none' | 'random:STD_MM,STD_DEG'."""
    if text in ("table3", "none"):
        return text, 0.0, 0.0
    if text.startswith("random:"):
        try:
            mm, deg = (float(v) for v in text[7:].split(","))
        except ValueError:
            raise InputError(f"--errors {text}: expected random:STD_MM,STD_DEG") from None
        if not (0 <= mm <= MAX_ERROR_MM and 0 <= deg <= MAX_ERROR_DEG):
            raise InputError(f"--errors {text}: stds must be finite, STD_MM in [0, "
                             f"{MAX_ERROR_MM:g}] and STD_DEG in [0, {MAX_ERROR_DEG:g}]")
        return "random", mm, deg
    raise InputError(f"--errors {text}: expected table3, none or random:STD_MM,STD_DEG")


MAX_NOISE_MM = 100.0
"""--plane-noise-mm, --point-noise-mm: at most this (mm)."""
MAX_NOISE_MRAD = 100.0
"""--joint-noise-mrad: at most this (mrad)."""
MAX_ERROR_MM, MAX_ERROR_DEG = 1000.0, 90.0
"""--errors random:STD_MM,STD_DEG: at most these."""
MAX_REGION_MM = 1e5


def parse_grid(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    if len(parts) != 2 or len(text) > 40:
        raise InputError(f"--grid {text[:40]}: expected RxC, e.g. 8x12")
    r, c = (int_option(v, "--grid", 0, int(MAX_TOUCHES.value), MAX_TOUCHES) for v in parts)
    return r, c


def check_options(args: argparse.Namespace) -> None:
    """Every number of the command line in its stated range, before anything is read."""
    seed_option(args.seed)
    top = int(MAX_TOUCHES.value)
    int_option(args.random, "--random", 0, top, MAX_TOUCHES)
    int_option(args.points, "--points", 1, top, MAX_TOUCHES)
    float_option(args.plane_noise_mm, "--plane-noise-mm", 0.0, MAX_NOISE_MM)
    if args.tilt_max_deg is not None and not 0 <= args.tilt_max_deg < 90:
        raise InputError(f"--tilt-max-deg {args.tilt_max_deg}: must be in [0, 90)")
    parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", high=MAX_NOISE_MRAD)
    parse_floats(args.point_noise_mm, "--point-noise-mm", high=MAX_NOISE_MM)
    if not args.true:
        parse_errors(args.errors)
    if args.measure == "plane":
        r, c = parse_grid(args.grid)
        if r * c + args.random == 0:
            raise InputError("no touches: give --grid RxC and/or --random K")
        check_simulation_size(r * c + args.random, "plane")
    elif not args.poses:
        check_simulation_size(args.points, "points")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, help="nominal model: built-in name or YAML")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--true", metavar="MODEL", help="the true robot as a model file")
    g.add_argument("--errors", default="table3", metavar="table3|none|random:STD_MM,STD_DEG",
                   help="true robot = nominal + these errors (default table3)")
    p.add_argument("--grid", default="8x12", metavar="RxC")
    p.add_argument("--random", type=int, default=24, metavar="K")
    p.add_argument("--region-mm", metavar="XMIN,XMAX,YMIN,YMAX",
                   help="plane region of the touches (default: the plan's)")
    p.add_argument("--tilt-max-deg", type=float, help="maximum probe tilt from the normal")
    p.add_argument("--plane-noise-mm", type=float, default=0.25, metavar="S")
    p.add_argument("--joint-noise-mrad", default="0.1", metavar="S")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="TOUCHES.csv")
    p.add_argument("--true-out", metavar="TRUE.yaml")
    p.add_argument("--measure", choices=("plane", "points"), default="plane",
                   help="plane touches (default) or 3-D marker points x,y,z in a random "
                        "instrument frame (open-loop calibration)")
    p.add_argument("--points", type=int, default=60, metavar="K",
                   help="--measure points: poses spread through the workspace (default 60)")
    p.add_argument("--poses", metavar="POSES.csv",
                   help="--measure points: true joint readings q1..qn (deg) instead")
    p.add_argument("--point-noise-mm", default="0.1", metavar="S",
                   help="--measure points: instrument noise per axis, S or SX,SY,SZ (mm)")


def run(args: argparse.Namespace) -> int:
    check_options(args)
    check_outputs([("--out", args.out), ("--true-out", args.true_out)],
                  [args.robot, args.true, args.poses])
    nominal = load_model(args.robot)
    rng = np.random.default_rng(args.seed)
    if args.true:
        true = true_robot(nominal, load_model(args.true))
    else:
        kind, mm, deg = parse_errors(args.errors)
        true = true_robot(nominal, kind, std_mm=mm, std_deg=deg, rng=rng)
    joint = parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", nominal.n_joints,
                         high=MAX_NOISE_MRAD)
    if args.measure == "points":
        return _run_points(args, nominal, true, joint * 1e-3, rng)
    kw = {}
    if args.region_mm:
        try:
            region = tuple(float(v) for v in args.region_mm.split(","))
        except ValueError:
            raise InputError(
                f"--region-mm {args.region_mm}: expected XMIN,XMAX,YMIN,YMAX") from None
        if len(region) != 4 or not all(abs(v) <= MAX_REGION_MM for v in region):
            raise InputError(f"--region-mm {args.region_mm}: expected four finite numbers "
                             f"XMIN,XMAX,YMIN,YMAX within +-{MAX_REGION_MM:g} mm")
        if region[0] >= region[1] or region[2] >= region[3]:
            raise InputError(f"--region-mm {args.region_mm}: expected XMIN<XMAX,YMIN<YMAX")
        kw["region_mm"] = region
    if args.tilt_max_deg is not None:
        kw["tilt_max_deg"] = args.tilt_max_deg
    s = args.plane_noise_mm
    plan = TouchPlan(grid=parse_grid(args.grid), random=args.random, plane_noise_mm=(s, s, s),
                     joint_noise_rad=tuple(joint * 1e-3), **kw)
    if plan.grid[0] * plan.grid[1] + plan.random == 0:
        raise InputError("no touches: give --grid RxC and/or --random K")
    sim = simulate(true, plan, rng, nominal=nominal)
    touches = Touches(theta=sim.theta_read)
    write_touches(args.out, touches, comments=(
        f"planecal simulate: robot {nominal.name}, true robot {args.true or args.errors}, "
        f"grid {args.grid}, random {args.random}, seed {args.seed}",
        f"plane noise {s} mm (x, y, z), joint noise {args.joint_noise_mrad} mrad",
        "joint readings q1..qn in degrees; the touched plane is p_z = 0 of frame -1",
    ))
    if args.true_out:
        save_model(args.true_out, true, header="true robot of planecal simulate")
    print(f"wrote {sim.theta_read.shape[0]} touches to {args.out}"
          + (f" and the true robot to {args.true_out}" if args.true_out else ""))
    return 0


def _run_points(args: argparse.Namespace, nominal, true, joint, rng) -> int:
    """--measure points: marker points x,y,z (mm) in a random instrument frame."""
    from planecal.data.io import read_touches
    from planecal.data.pointsim import simulate_points, workspace_poses

    noise = parse_floats(args.point_noise_mm, "--point-noise-mm", 3, high=MAX_NOISE_MM)
    if args.poses:
        theta = read_touches(args.poses, nominal.n_joints).theta
    else:
        theta = workspace_poses(true, args.points, rng)
    sim = simulate_points(true, theta, rng, noise_mm=tuple(noise), joint_noise_rad=joint)
    t = sim.instrument_from_base[:3, 3]
    write_touches(args.out, Touches(theta=sim.theta_read, points=sim.points), comments=(
        f"planecal simulate --measure points: robot {nominal.name}, true robot "
        f"{args.true or args.errors}, {len(theta)} poses "
        f"({'from ' + args.poses if args.poses else 'spread through the workspace'}), "
        f"seed {args.seed}",
        f"instrument noise {args.point_noise_mm} mm per axis, joint noise "
        f"{args.joint_noise_mrad} mrad; the marker is the tip of the last row",
        "q1..qn in degrees; x,y,z in mm in a random instrument frame (robot frame 0 at "
        f"{t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f} mm)",
    ))
    if args.true_out:
        save_model(args.true_out, true, header="true robot of planecal simulate")
    print(f"wrote {len(theta)} measured points to {args.out}"
          + (f" and the true robot to {args.true_out}" if args.true_out else ""))
    return 0
