"""planecal observability: how well does a set of touches determine the parameters?"""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.common import PLANE_NOISE_MM
from planecal.cli.fixing import parse_robot_fix
from planecal.core.limits import float_option, seed_option
from planecal.data.io import (
    check_outputs,
    load_robot,
    read_touch_files,
    write_json,
)
from planecal.data.validate import check_touches
from planecal.identification.observability import observability_report
from planecal.identification.stages import assemble_in_terms
from planecal.output.text import observability_lines
from planecal.robot.terms import parameter_terms


def run(args: argparse.Namespace) -> int:
    seed_option(args.seed)
    float_option(args.plane_noise_mm, "--plane-noise-mm", *PLANE_NOISE_MM)
    check_outputs([("--json", args.json)], [args.data, args.robot])

    robot = load_robot(args.robot)
    fixed, entries, robot = parse_robot_fix(args.fix, robot)
    touches, _ = read_touch_files(args.data, robot.n_joints)
    check_touches(touches, robot)  # validate first: units, joint limits, duplicated poses
    asm, _ = assemble_in_terms(robot, touches, fixed=fixed or (), fixed_entries=entries,
                               reference=args.reference_plane,
                               parallel=tuple(p for p in (args.parallel or "").split(",") if p),
                               plane_sigma=args.plane_noise_mm)
    report = observability_report(asm.problem, args.plane_noise_mm,
                                  np.random.default_rng(args.seed))
    res = report.as_dict()
    res["assembly_notes"] = list(asm.notes)
    terms = {} if asm.conversion is None or args.internal else \
        parameter_terms(asm.conversion, asm.problem.model)
    if terms:
        res["parameter_terms"] = terms
    if args.json:
        write_json(args.json, res)
    if not args.quiet:
        print("\n".join(observability_lines(report, terms)))
        if args.json:
            print(f"wrote {args.json}")
    return 0
