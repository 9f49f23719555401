"""planecal simulate: simulated plane touches of a true robot."""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from planecal.cli.common import parse_floats
from planecal.cli.posestudy import parse_region
from planecal.cli.select import tilt_of, touch_sides
from planecal.core.limits import MAX_TOUCHES, float_option, int_option, seed_option
from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.describesim import ErrorStd, perturb, simulate_description, simulate_plan
from planecal.data.io import (
    check_not_input,
    check_outputs,
    load_model,
    load_robot,
    read_touches,
    save_model,
    write_text,
    write_touches,
)
from planecal.data.pointsim import simulate_points, workspace_poses
from planecal.data.simulate import TouchPlan, check_simulation_size, simulate, true_robot
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription, description_to_yaml
from planecal.robot.urdf import description_to_urdf


def parse_errors(text: str) -> tuple[str, float | None, float | None]:
    """'table3' | 'none' | 'random' | 'random:STD_MM,STD_DEG'."""
    if text in ("table3", "none", "random"):
        return text, None, None
    if text.startswith("random:"):
        try:
            mm, deg = (float(v) for v in text[7:].split(","))
        except ValueError:
            raise InputError(f"--errors {text}: expected random:STD_MM,STD_DEG") from None
        if not (0 <= mm <= MAX_ERROR_MM and 0 <= deg <= MAX_ERROR_DEG):
            raise InputError(f"--errors {text}: stds must be finite, STD_MM in [0, "
                             f"{MAX_ERROR_MM:g}] and STD_DEG in [0, {MAX_ERROR_DEG:g}]")
        return "random", mm, deg
    raise InputError(f"--errors {text}: expected table3, none, random or random:STD_MM,STD_DEG")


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
    if args.random is not None:
        int_option(args.random, "--random", 0, top, MAX_TOUCHES)
    if args.points is not None:
        int_option(args.points, "--points", 1, top, MAX_TOUCHES)
    if args.plane_noise_mm is not None:
        float_option(args.plane_noise_mm, "--plane-noise-mm", 0.0, MAX_NOISE_MM)
    if args.tilt_max_deg is not None and not 0 <= args.tilt_max_deg < 90:
        raise InputError(f"--tilt-max-deg {args.tilt_max_deg}: must be in [0, 90)")
    parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", high=MAX_NOISE_MRAD)
    parse_floats(args.point_noise_mm, "--point-noise-mm", high=MAX_NOISE_MM)
    if not args.true and args.errors:
        parse_errors(args.errors)
    if args.measure == "plane" and not args.poses:
        r, c = parse_grid(args.grid) if args.grid else (0, 0)
        if args.grid is not None and r * c + (args.random or 0) == 0:
            raise InputError("no touches: give --grid RxC and/or --random K")
        check_simulation_size(r * c + (args.random or 0), "plane")
    elif not args.poses and args.points is not None:
        check_simulation_size(args.points, "points")


def run(args: argparse.Namespace) -> int:
    check_options(args)
    robot = load_robot(args.robot)
    if isinstance(robot, RobotDescription):
        return _run_description(args, robot)
    nominal = load_model(args.robot)
    check_outputs([("--out", args.out), ("--true-out", args.true_out)],
                  [args.robot, args.true, args.poses])
    if args.planes or args.plane:
        raise InputError("--planes/--plane are for a robot description; an identification "
                         "model's plane is p_z = 0 of frame -1 (use --region-mm)")
    rng = np.random.default_rng(args.seed)
    errors = args.errors or "table3"
    if args.true:
        true = true_robot(nominal, load_model(args.true))
    else:
        kind, mm, deg = parse_errors(errors)
        if kind == "random" and mm is None:
            raise InputError("--errors random: for an identification model give the stds, "
                             "random:STD_MM,STD_DEG")
        true = true_robot(nominal, kind, std_mm=mm or 0.0, std_deg=deg or 0.0, rng=rng)
    random = 24 if args.random is None else args.random
    grid_text = args.grid or "8x12"
    if random < 0:
        raise InputError("--random must be >= 0")
    if args.plane_noise_mm < 0:
        raise InputError("--plane-noise-mm must be >= 0")
    joint = parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", nominal.n_joints,
                         high=MAX_NOISE_MRAD)
    assert joint is not None  # the option has a default
    if args.measure == "points":
        args.errors = errors
        return _run_points(args, nominal, true, joint * 1e-3, rng)
    if args.poses:
        raise InputError("--poses with plane touches needs a robot description (the plan of "
                         "'planecal plan --robot DESCRIPTION')")
    kw: dict[str, Any] = parse_region(args.region_mm)  # TouchPlan keywords
    if args.tilt_max_deg is not None:
        kw["tilt_max_deg"] = args.tilt_max_deg
    s = args.plane_noise_mm
    plan = TouchPlan(grid=parse_grid(grid_text), random=random, plane_noise_mm=(s, s, s),
                     joint_noise_rad=tuple(joint * 1e-3), **kw)
    if plan.grid[0] * plan.grid[1] + plan.random == 0:
        raise InputError("no touches: give --grid RxC and/or --random K")
    sim = simulate(true, plan, rng, nominal=nominal)
    touches = Touches(theta=sim.theta_read)
    write_touches(args.out, touches, comments=(
        f"planecal simulate: robot {nominal.name}, true robot {args.true or errors}, "
        f"grid {grid_text}, random {random}, seed {args.seed}",
        f"plane noise {s} mm (x, y, z), joint noise {args.joint_noise_mrad} mrad",
        "joint readings q1..qn in degrees; the touched plane is p_z = 0 of frame -1",
    ))
    if args.true_out:
        save_model(args.true_out, true, header="true robot of planecal simulate")
    if not args.quiet:
        print(f"simulated {sim.count} touches of the true robot ({args.true or errors}): grid "
              f"{plan.grid[0]}x{plan.grid[1]} ({plan.grid[0] * plan.grid[1]}) + {random} "
              f"random, probe tilt <= {plan.tilt_max_deg:g} deg; added noise: tip {s:g} mm, "
              f"joints {args.joint_noise_mrad} mrad")
        print(f"wrote {sim.theta_read.shape[0]} touches to {args.out}"
              + (f" and the true robot to {args.true_out}" if args.true_out else ""))
    return 0


def _true_description(args: argparse.Namespace, nominal: RobotDescription,
                      rng: np.random.Generator) -> tuple[RobotDescription, str]:
    """The true robot of a description and how it was made (one phrase)."""
    if args.true:
        true = load_robot(args.true)
        if not isinstance(true, RobotDescription) or true.n_joints != nominal.n_joints:
            raise InputError(f"--true {args.true}: expected a robot description with "
                             f"{nominal.n_joints} joints, like --robot {args.robot}")
        return true, args.true
    kind, mm, deg = parse_errors(args.errors or "random")
    if kind == "table3":
        raise InputError("--errors table3 is the seed paper's PUMA 560 (identification "
                         "model); for a robot description use random or none")
    if not (args.error_scale >= 0 and math.isfinite(args.error_scale)):
        raise InputError(f"--error-scale {args.error_scale:g}: must be finite and >= 0")
    if kind == "none":
        return nominal, "none (the nominal robot)"
    std = ErrorStd() if mm is None or deg is None else ErrorStd(deg, mm, deg, mm)
    std = std.scaled(args.error_scale)
    return perturb(nominal, std, rng), f"random errors: {std.describe()}, seed {args.seed}"


def _run_description(args: argparse.Namespace, nominal: RobotDescription) -> int:
    """Plane touches of a robot description on the planes of --planes/--plane."""
    check_not_input(args.out, [args.robot, args.true, args.planes, args.poses])
    check_not_input(args.true_out, [args.robot, args.true, args.planes, args.poses])
    if args.measure == "points":
        raise InputError("--measure points needs an identification model; simulate plane "
                         "touches of a robot description")
    if args.plane_noise_mm < 0 or not math.isfinite(args.plane_noise_mm):
        raise InputError("--plane-noise-mm must be finite and >= 0")
    joint = parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", nominal.n_joints)
    assert joint is not None  # the option has a default
    rng = np.random.default_rng(args.seed)
    true, how = _true_description(args, nominal, rng)
    sides = touch_sides(nominal, args, rng)
    s = args.plane_noise_mm
    noise: dict[str, Any] = {"plane_noise_mm": (s, s, s), "joint_noise_rad": joint * 1e-3}
    if args.poses:
        if args.grid or args.random is not None:
            raise InputError("give either --poses PLAN.csv or --grid/--random")
        planned = read_touches(args.poses, nominal.n_joints)
        if planned.plane is None:
            if len(sides) != 1:
                raise InputError(f"{args.poses}: no plane column, but {len(sides)} planes "
                                 "are given; which plane does each pose touch?")
            labels = (sides[0].plane.label,) * planned.count
        else:
            labels = planned.plane
        sim = simulate_plan(true, nominal, sides, planned.theta, labels, rng, **noise)
        what = f"the {planned.count} planned poses of {args.poses}"
    else:
        grid = parse_grid(args.grid or "0x0")
        random = 24 if args.random is None else args.random
        if random < 0:
            raise InputError("--random must be >= 0")
        if grid[0] * grid[1] + random == 0:
            raise InputError("no touches: give --grid RxC and/or --random K")
        sim = simulate_description(true, sides, rng, grid=grid, random=random,
                                   tilt_max_deg=tilt_of(args, nominal), **noise)
        what = (f"grid {grid[0]}x{grid[1]} + {random} random per plane, probe tilt <= "
                f"{tilt_of(args, nominal):g} deg"
                + (f" ({sim.replaced} unreachable random targets replaced)" if sim.replaced
                   else ""))
    counts = ", ".join(f"'{sd.plane.label}' {sim.plane.count(sd.plane.label)}" for sd in sides)
    write_touches(args.out, Touches(theta=sim.theta_read, plane=sim.plane), comments=(
        f"planecal simulate: robot {nominal.name}, true robot {how}",
        f"{what}; seed {args.seed}",
        f"tip noise {s:g} mm per axis, joint noise {args.joint_noise_mrad} mrad",
        "planes (base frame): " + "; ".join(sd.describe() for sd in sides),
        "joint readings q1..qn in degrees; plane: the plane touched",
    ))
    if args.true_out:
        _write_true(args.true_out, true, f"true robot of planecal simulate ({how})")
    if not args.quiet:
        print(f"simulated {sim.count} touches of the true robot ({how}) on planes {counts}: "
              f"{what}; added noise: tip {s:g} mm per axis, joints {args.joint_noise_mrad} mrad")
        print(f"wrote {sim.count} touches to {args.out}"
              + (f" and the true robot to {args.true_out}" if args.true_out else ""))
    return 0


def _write_true(path: str, true: RobotDescription, header: str) -> None:
    if path.endswith(".urdf"):
        write_text(path, description_to_urdf(true))
    elif true.table is not None and true.convention in ("standard_dh", "modified_dh"):
        write_text(path, description_to_yaml(true, header=header))
    else:
        raise InputError(f"--true-out {path}: this robot has no DH table; write a URDF "
                         "(TRUE.urdf)")


def _run_points(args: argparse.Namespace, nominal: Model, true: Model,
                joint: npt.NDArray[np.float64], rng: np.random.Generator) -> int:
    """--measure points: marker points x,y,z (mm) in a random instrument frame."""

    check_not_input(args.out, [args.poses])
    noise = parse_floats(args.point_noise_mm, "--point-noise-mm", 3, high=MAX_NOISE_MM)
    assert noise is not None  # the option has a default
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
    if not args.quiet:
        print(f"wrote {len(theta)} measured points to {args.out}"
              + (f" and the true robot to {args.true_out}" if args.true_out else ""))
    return 0
