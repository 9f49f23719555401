"""planecal posestudy: the paper's Figure 3, NAI of random pose subsets, grid versus random."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from planecal.cli.common import check_dir_output, parse_fix
from planecal.cli.fixing import parse_robot_fix
from planecal.cli.parsers.posestudy import (
    CANDIDATES,
    DESCRIPTION_CANDIDATES,
    DESCRIPTION_SIZES,
    SIZES,
)
from planecal.cli.progress import progress
from planecal.core.limits import MAX_SECONDS, MAX_TOUCHES, check_limit, int_option, seed_option
from planecal.data.describesim import TouchSide, robot_side
from planecal.data.io import check_outputs, load_model, load_robot, write_text
from planecal.data.planespec import planes_from_options
from planecal.data.simulate import TouchPlan, true_robot
from planecal.design.defaults import DESCRIPTION_TILT_DEG
from planecal.design.plan import description_pose_study
from planecal.design.poses import DEFAULT_GRIDS, PoseStudy, pose_study, study_steps
from planecal.errors import InputError
from planecal.output.posefigures import plot_study
from planecal.output.text import pose_study_csv
from planecal.robot.describe import RobotDescription


def parse_region(text: str | None) -> dict:
    """'--region-mm XMIN,XMAX,YMIN,YMAX' -> TouchPlan keyword (empty when not given)."""
    if not text:
        return {}
    try:
        region = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--region-mm {text}: expected XMIN,XMAX,YMIN,YMAX") from None
    if len(region) != 4 or region[0] >= region[1] or region[2] >= region[3]:
        raise InputError(f"--region-mm {text}: expected XMIN<XMAX,YMIN<YMAX")
    return {"region_mm": region}


def run(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    is_desc = isinstance(robot, RobotDescription)
    if args.candidates is None:
        args.candidates = DESCRIPTION_CANDIDATES if is_desc else CANDIDATES
    if args.sizes is None:
        args.sizes = DESCRIPTION_SIZES if is_desc else SIZES
    seed_option(args.seed)
    int_option(args.candidates, "--candidates", 1, int(MAX_TOUCHES.value), MAX_TOUCHES)
    int_option(args.draws, "--draws", 1, 100_000)
    int_option(args.grid_draws, "--grid-draws", 0, 100_000)
    check_dir_output("--out", args.out)
    check_outputs([("--out", args.out)], [args.robot],
                  folder_names=("posestudy.csv", "posestudy.png"))
    try:
        lo, hi, step = (int(v) for v in args.sizes.split(","))
    except ValueError:
        raise InputError(f"--sizes {args.sizes}: expected MIN,MAX,STEP integers") from None
    if not (0 < lo <= hi and step > 0):
        raise InputError(f"--sizes {args.sizes}: need 0 < MIN <= MAX and STEP > 0")
    if hi > args.candidates:
        raise InputError(f"--sizes {args.sizes}: MAX exceeds --candidates {args.candidates}")
    if args.draws < 1 or args.grid_draws < 0:
        raise InputError("--draws must be >= 1 and --grid-draws >= 0")
    if args.jobs < 1:
        raise InputError("--jobs must be at least 1")
    n_sizes = (hi - lo) // step + 1
    check_limit(MAX_SECONDS, 0.005 * args.candidates + 1e-5 * n_sizes * args.draws * hi,
                f"--candidates {args.candidates} --sizes {args.sizes} --draws {args.draws} "
                "(estimated time)")
    if isinstance(robot, RobotDescription):
        return _run_description(args, robot, (lo, hi, step))
    if args.planes or args.plane:
        raise InputError("--planes/--plane are for a robot description; an identification "
                         "model's plane is p_z = 0 of frame -1 (use --region-mm)")
    nominal = load_model(args.robot)
    fixed, nominal = parse_fix(args.fix or ["a2"], nominal)
    model = true_robot(nominal, args.errors)
    kw = parse_region(args.region_mm)
    if args.tilt_max_deg is not None:
        kw["tilt_max_deg"] = args.tilt_max_deg
    plan = TouchPlan(**kw)
    t0 = time.perf_counter()
    sizes = range(lo, hi + 1, step)
    with progress(study_steps(sizes, DEFAULT_GRIDS), "posestudy", quiet=args.quiet,
                  unit="step") as update:
        study = pose_study(model, plan, np.random.default_rng(args.seed),
                           candidates=args.candidates, sizes=sizes, draws=args.draws,
                           fixed=fixed, grid_draws=args.grid_draws, jacobian_model=nominal,
                           progress=update, jobs=args.jobs, scheduler=args.scheduler)
    dt = time.perf_counter() - t0
    _write(args, study, dt, lo, hi)
    return 0


def _write(args: argparse.Namespace, study: PoseStudy, dt: float, lo: int, hi: int,
           lines: tuple[str, ...] = ()) -> None:
    out = Path(args.out)
    write_text(out / "posestudy.csv", pose_study_csv(study))
    plot_study(study, out / "posestudy.png")
    if not args.quiet:
        for line in lines:
            print(line)
        med = np.median(study.nai, axis=1)
        t = study.trend
        print(f"planecal posestudy: {study.candidates} candidate poses, "
              f"{study.nai.size} random subsets of {lo}..{hi}, {dt:.1f} s")
        print(f"median NAI {med[0]:.3g} at {lo} poses, {med[-1]:.3g} at {hi}; all candidates "
              f"{study.full_nai:.3g}")
        print(f"trend {t.model}: a = {t.a:.3g}, b = {t.b:.3g} (relative RMS misfit "
              f"{100 * t.rms_relative:.1f}%)")
        for g, shape in enumerate(study.grids):
            if study.grid_nai.shape[1]:
                print(f"  grid {shape[0]}x{shape[1]} ({shape[0] * shape[1]} poses): median NAI "
                      f"{np.median(study.grid_nai[g]):.3g} vs random subsets "
                      f"{np.median(study.random_at_grid[g]):.3g}")
        if study.paper_nai.size:
            print(f"  8x12 grid + 24 random: median NAI {np.median(study.paper_nai):.3g}")
        print(f"wrote {out / 'posestudy.csv'} and {out / 'posestudy.png'}")


def _sides(robot: RobotDescription, args: argparse.Namespace, tilt: float,
           rng: np.random.Generator) -> tuple[TouchSide, ...]:
    planes = planes_from_options(args.planes, args.plane)
    if not planes:
        raise InputError(f"{robot.name} is a robot description: give the touch planes in its "
                         "base frame, --planes PLANES.yaml or --plane 'LABEL: z = MM'")
    return tuple(robot_side(robot, pl, tilt, rng) for pl in planes)


def _run_description(args: argparse.Namespace, robot: RobotDescription,
                     sizes_spec: tuple[int, int, int]) -> int:
    """The pose study of a robot description: candidates on its planes (numerical IK)."""
    check_outputs([("--out", args.out)], [args.robot, args.planes],
                  folder_names=("posestudy.csv", "posestudy.png"))
    if args.region_mm:
        raise InputError("--region-mm is for an identification model (frame -1); for a robot "
                         "description give region: [U, V] (mm) in the planes file")
    if args.errors != "none":
        raise InputError("--errors table3 is the seed paper's PUMA 560 (identification "
                         "model); a description's candidates are poses of its nominal robot")
    tilt = DESCRIPTION_TILT_DEG if args.tilt_max_deg is None else float(args.tilt_max_deg)
    if not 0.0 <= tilt < 90.0:
        raise InputError(f"--tilt-max-deg {tilt:g}: must be in [0, 90)")
    fixed, entries, _ = parse_robot_fix(args.fix, robot)
    lo, hi, step = sizes_spec
    rng = np.random.default_rng(args.seed)
    sides = _sides(robot, args, tilt, rng)
    sizes = range(lo, hi + 1, step)
    t0 = time.perf_counter()
    with progress(len(sizes), "posestudy", quiet=args.quiet, unit="size") as update:
        study, reasons = description_pose_study(
            robot, sides, rng, candidates=args.candidates, sizes=sizes, draws=args.draws,
            fixed=fixed, tilt_max_deg=tilt, progress=update,
            jobs=args.jobs,
            scheduler=args.scheduler, fixed_entries=entries or None)
    dt = time.perf_counter() - t0
    lines = [f"robot {robot.name} on planes " + "; ".join(s.describe() for s in sides),
             f"{len(study.free)} free parameters"
             + (("; auto-fix holds: " + " ".join(reasons)) if reasons else "")]
    _write(args, study, dt, lo, hi, tuple(lines))
    return 0
