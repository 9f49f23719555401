"""planecal montecarlo: are the reported uncertainties true? Repeat simulate + calibrate."""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from planecal.cli.common import PLANE_NOISE_MM
from planecal.cli.progress import progress
from planecal.core.limits import MAX_SECONDS, check_limit, float_option, int_option, seed_option
from planecal.data.io import check_outputs, load_model, write_json
from planecal.errors import InputError
from planecal.output.text import montecarlo_lines
from planecal.studies.experiment import default_jobs, montecarlo, paper_setup

HELP = "Monte Carlo of simulate -> calibrate: bias, std, coverage and chi-square per method"


MAX_TRIALS, MAX_JOBS = 100_000, 256
SECONDS_PER_TRIAL = 0.5
"""Measured wall time of one trial (NLS and ILM, 120 touches), rounded up."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="puma560")
    p.add_argument("--trials", type=int, default=200)
    p.add_argument("--jobs", type=int, default=default_jobs(), help="worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the trials on a dask.distributed scheduler (pip install "
                        "'planecal[dask]'); same numbers as --jobs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plane-noise-mm", type=float, default=0.25, metavar="S")
    p.add_argument("--joint-noise-mrad", type=float, default=0.1, metavar="S")
    p.add_argument("--methods", default="nls,ilm")
    p.add_argument("--out", "--json", dest="json", metavar="OUT.json",
                   help="write the summary as JSON (--json is an alias)")
    p.add_argument("--quiet", action="store_true")


def run(args: argparse.Namespace) -> int:
    int_option(args.trials, "--trials", 2, MAX_TRIALS)
    int_option(args.jobs, "--jobs", 1, MAX_JOBS)
    seed_option(args.seed)
    float_option(args.plane_noise_mm, "--plane-noise-mm", *PLANE_NOISE_MM)
    float_option(args.joint_noise_mrad, "--joint-noise-mrad", 0.0, 100.0)
    check_limit(MAX_SECONDS, args.trials * SECONDS_PER_TRIAL / args.jobs,
                f"--trials {args.trials} --jobs {args.jobs} (estimated time)")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if not methods or set(methods) - {"nls", "ilm"}:
        raise InputError(f"--methods {args.methods}: choose from nls, ilm")
    check_outputs([("--json", args.json)], [args.robot])
    nominal = load_model(args.robot)
    setup = paper_setup(nominal, methods=methods)
    s = args.plane_noise_mm
    setup = replace(setup, plan=replace(setup.plan, plane_noise_mm=(s, s, s),
                                        joint_noise_rad=args.joint_noise_mrad * 1e-3))
    with progress(args.trials, "montecarlo", quiet=args.quiet, unit="trial") as update:
        mc = montecarlo(setup, args.trials, np.random.default_rng(args.seed), jobs=args.jobs,
                        scheduler=args.scheduler, progress=update)
    lines = [f"planecal montecarlo: {args.robot}, sigma_plane {s} mm, sigma_theta "
             f"{args.joint_noise_mrad} mrad, {args.trials} trials, seed {args.seed}", ""]
    lines += montecarlo_lines(mc)
    if args.json:
        write_json(args.json, {
            meth: {"trials": sm.trials, "chi2_mean": sm.chi2_mean,
                   "chi2_expected": sm.chi2_expected, "chi2": sm.chi2.tolist(),
                   "parameters": {r.name: {"bias": r.bias, "empirical_std": r.empirical_std,
                                           "mean_reported_std": r.mean_reported_std,
                                           "coverage95": r.coverage95} for r in sm.rows}}
            for meth, sm in mc.summaries.items()})
    if not args.quiet:
        print("\n".join(lines))
    return 0
