"""planecal montecarlo: are the reported uncertainties true? Repeat simulate + calibrate."""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from planecal.cli.common import PLANE_NOISE_MM
from planecal.cli.progress import progress
from planecal.core.limits import MAX_SECONDS, check_limit, float_option, int_option, seed_option
from planecal.core.problem import std_display
from planecal.data.io import check_outputs, load_model, write_json
from planecal.errors import InputError
from planecal.identification.identify import chi2_region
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


def summary_lines(mc) -> list[str]:
    out = []
    for meth, s in mc.summaries.items():
        lo, hi = chi2_region(s.chi2_expected)
        inside = float(np.mean((s.chi2 >= lo) & (s.chi2 <= hi)))
        out += [
            f"{meth.upper()}: {s.trials} trials, {s.converged} converged; chi-square mean "
            f"{s.chi2_mean:.1f} against expected {s.chi2_expected:.0f} "
            f"({100 * (s.chi2_mean / s.chi2_expected - 1):+.1f}%), sd {np.std(s.chi2):.1f} "
            f"against {np.sqrt(2 * s.chi2_expected):.1f}; {100 * inside:.1f}% inside the 99% "
            f"region; KS p = {s.chi2_ks_pvalue():.3f}",
            f"{'param':>8}{'bias':>10}{'emp std':>10}{'rep std':>10}{'rep/emp':>9}"
            f"{'bias/std':>9}{'cover95':>9}   (mm / mrad)",
        ]
        for r in s.rows:
            ratio = r.mean_reported_std / r.empirical_std if r.empirical_std > 0 else np.nan
            out.append(
                f"{r.name:>8}{std_display(r.name, r.bias):>10.4f}"
                f"{std_display(r.name, r.empirical_std):>10.4f}"
                f"{std_display(r.name, r.mean_reported_std):>10.4f}{ratio:>9.3f}"
                f"{r.bias / r.empirical_std:>9.2f}{100 * r.coverage95:>8.1f}%")
        cov = np.array([r.coverage95 for r in s.rows])
        rat = np.array([r.mean_reported_std / r.empirical_std for r in s.rows])
        out.append(f"  coverage range {100 * cov.min():.1f}-{100 * cov.max():.1f}%, reported/"
                   f"empirical std range {rat.min():.3f}-{rat.max():.3f}")
        out.append("")
    return out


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
    lines += summary_lines(mc)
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
