"""planecal posestudy: the paper's Figure 3, NAI of random pose subsets, grid versus random."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from planecal.cli.common import check_dir_output, parse_fix
from planecal.cli.progress import progress
from planecal.core.limits import MAX_SECONDS, MAX_TOUCHES, check_limit, int_option, seed_option
from planecal.data.io import check_outputs, load_model, write_text
from planecal.data.simulate import TouchPlan, true_robot
from planecal.design.poses import DEFAULT_GRIDS, pose_study, study_steps
from planecal.errors import InputError
from planecal.output.posefigures import plot_study
from planecal.output.text import pose_study_csv

HELP = "pose study (paper Figure 3): NAI of random subsets of random touch poses; PNG + CSV"

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="puma560", help="built-in name or model YAML")
    p.add_argument("--errors", choices=("none", "table3"), default="none",
                   help="touching robot = nominal (default) or nominal + seed Table 3")
    p.add_argument("--candidates", type=int, default=5000, metavar="M",
                   help="how many random reachable touch poses to generate; the subsets are "
                        "drawn from them (a count; default 5000)")
    p.add_argument("--sizes", default="50,300,10", metavar="MIN,MAX,STEP")
    p.add_argument("--draws", type=int, default=100, help="random subsets per size")
    p.add_argument("--grid-draws", type=int, default=10, help="tilt draws per grid shape")
    p.add_argument("--fix", action="append", metavar="NAME", default=None,
                   help="parameters held (default a2)")
    p.add_argument("--region-mm", metavar="XMIN,XMAX,YMIN,YMAX")
    p.add_argument("--tilt-max-deg", type=float)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the draws on a dask.distributed scheduler (pip install "
                        "'planecal[dask]'); same numbers as --jobs")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quiet", action="store_true")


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
    out = Path(args.out)
    write_text(out / "posestudy.csv", pose_study_csv(study))
    plot_study(study, out / "posestudy.png")
    if not args.quiet:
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
    return 0
