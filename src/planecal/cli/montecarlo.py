"""planecal montecarlo: are the reported uncertainties true? Repeat simulate + calibrate."""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from planecal.cli.common import PLANE_NOISE_MM
from planecal.cli.parsers.montecarlo import DESCRIPTION_TRIALS, TRIALS
from planecal.cli.progress import progress
from planecal.core.limits import MAX_SECONDS, check_limit, float_option, int_option, seed_option
from planecal.data.describesim import ErrorStd, robot_side
from planecal.data.io import check_outputs, load_model, load_robot, write_json
from planecal.data.planespec import planes_from_options
from planecal.errors import InputError
from planecal.output.text import montecarlo_lines
from planecal.robot.describe import RobotDescription
from planecal.studies.descmc import (
    DESCRIPTION_METHODS,
    DescriptionMonteCarlo,
    description_montecarlo,
    description_setup,
)
from planecal.studies.experiment import MonteCarlo, montecarlo, paper_setup

MAX_TRIALS, MAX_JOBS = 100_000, 256
SECONDS_PER_TRIAL = 0.5
"""Measured wall time of one trial (NLS and ILM, 120 touches), rounded up."""


def run(args: argparse.Namespace) -> int:
    robot = load_robot(args.robot)
    is_desc = isinstance(robot, RobotDescription)
    if args.trials is None:
        args.trials = DESCRIPTION_TRIALS if is_desc else TRIALS
    int_option(args.trials, "--trials", 2, MAX_TRIALS)
    int_option(args.jobs, "--jobs", 1, MAX_JOBS)
    seed_option(args.seed)
    float_option(args.plane_noise_mm, "--plane-noise-mm", *PLANE_NOISE_MM)
    float_option(args.joint_noise_mrad, "--joint-noise-mrad", 0.0, 100.0)
    check_limit(MAX_SECONDS, args.trials * SECONDS_PER_TRIAL / args.jobs,
                f"--trials {args.trials} --jobs {args.jobs} (estimated time)")
    allowed = DESCRIPTION_METHODS if is_desc else ("nls", "ilm")
    text = args.methods or ("map" if is_desc else "nls,ilm")
    methods = tuple(m.strip() for m in text.split(",") if m.strip())
    if not methods or set(methods) - set(allowed):
        raise InputError(f"--methods {text}: choose from {', '.join(allowed)}")
    check_outputs([("--json", args.json)], [args.robot, args.planes])
    if isinstance(robot, RobotDescription):
        return _run_description(args, robot, methods)
    if args.planes or args.plane:
        raise InputError("--planes/--plane are for a robot description; an identification "
                         "model's plane is p_z = 0 of frame -1")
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
    _write(args, mc, lines)
    return 0


def _write(args: argparse.Namespace, mc: MonteCarlo | DescriptionMonteCarlo,
           lines: list[str]) -> None:
    if args.json:
        doc = {
            meth: {"trials": sm.trials, "chi2_mean": sm.chi2_mean,
                   "chi2_expected": sm.chi2_expected, "chi2": sm.chi2.tolist(),
                   "parameters": {r.name: {"bias": r.bias, "empirical_std": r.empirical_std,
                                           "mean_reported_std": r.mean_reported_std,
                                           "coverage95": r.coverage95} for r in sm.rows}}
            for meth, sm in mc.summaries.items()}
        if isinstance(mc, DescriptionMonteCarlo):  # trials left out (unreachable, refused)
            for meth, sm in doc.items():
                sm["left_out"] = mc.failed.get(meth, 0)
                sm["left_out_reasons"] = mc.failed_reasons.get(meth, {})
        write_json(args.json, doc)
    if not args.quiet:
        print("\n".join(lines))


def _run_description(args: argparse.Namespace, robot: RobotDescription,
                     methods: tuple[str, ...]) -> int:
    """Every trial: a new true robot (description + random errors), the planned touches
    simulated on the planes, calibrated (``studies.descmc``)."""
    if args.touches < 1:
        raise InputError("--touches must be at least 1")
    if not (args.error_scale >= 0 and np.isfinite(args.error_scale)):
        raise InputError(f"--error-scale {args.error_scale:g}: must be finite and >= 0")
    if not 0.0 <= args.tilt_max_deg < 90.0:
        raise InputError(f"--tilt-max-deg {args.tilt_max_deg:g}: must be in [0, 90)")
    if not (args.plane_noise_mm > 0 and np.isfinite(args.plane_noise_mm)):
        raise InputError("--plane-noise-mm must be a finite number > 0 for a description")
    if not (args.joint_noise_mrad >= 0 and np.isfinite(args.joint_noise_mrad)):
        raise InputError("--joint-noise-mrad must be finite and >= 0")
    planes = planes_from_options(args.planes, args.plane)
    if not planes:
        raise InputError(f"{robot.name} is a robot description: give the touch planes in its "
                         "base frame, --planes PLANES.yaml or --plane 'LABEL: z = MM'")
    rng = np.random.default_rng(args.seed)
    sides = tuple(robot_side(robot, pl, args.tilt_max_deg, rng) for pl in planes)
    errors = ErrorStd().scaled(args.error_scale)
    setup = description_setup(robot, sides, args.touches, args.tilt_max_deg, rng,
                              errors=errors, plane_noise_mm=args.plane_noise_mm,
                              joint_noise_rad=args.joint_noise_mrad * 1e-3, methods=methods)
    with progress(args.trials, "montecarlo", quiet=args.quiet, unit="trial") as update:
        mc = description_montecarlo(setup, args.trials, rng, jobs=args.jobs,
                                    scheduler=args.scheduler, progress=update)
    lines = [f"planecal montecarlo: {robot.name}, {len(setup.labels)} planned touches on "
             f"planes {', '.join(s.plane.label for s in sides)} ({args.touches} per plane), "
             f"true robot per trial = description + random errors ({errors.describe()}), "
             f"sigma_plane {args.plane_noise_mm} mm, sigma_theta {args.joint_noise_mrad} mrad, "
             f"{args.trials} trials, seed {args.seed}",
             "errors against the true robot's identification parameters (the plane set-up "
             "parameters are not listed)", ""]
    if not mc.summaries:
        raise InputError("no trial gave a calibration: every planned pose set was out of "
                         "reach or refused; try other planes or fewer --touches")
    lines += montecarlo_lines(mc)
    _write(args, mc, lines)
    return 0
