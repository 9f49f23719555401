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

HELP = ("observability indices, singular values, weakest directions, identifiability and "
        "predicted parameter std of a touch set, at the nominal model")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="built-in name (puma560), model YAML or robot description")
    p.add_argument("--data", required=True,
                   help="touch CSV (q1..qn in degrees, optional plane column); comma-separate "
                        "several files")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]",
                   help="hold parameters (comma-separated; value in mm or deg): an "
                        "identification model's names, e.g. a2, or for a robot description "
                        "an entry of your DH table, e.g. joint4.d=302.7, as planecal "
                        "calibrate")
    p.add_argument("--internal", action="store_true",
                   help="a robot description: name the identification model's own "
                        "parameters (default: your DH table's entries and the set-up)")
    p.add_argument("--plane-noise-mm", type=float, default=0.25, metavar="S",
                   help="plane/probe noise sigma for the predicted std (default 0.25 mm)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random halves")
    p.add_argument("--reference-plane", metavar="LABEL",
                   help="the plane that carries frame -1 (default: the first in the data)")
    p.add_argument("--parallel", metavar="LABEL[,LABEL...]",
                   help="planes known to be parallel to the reference plane")
    p.add_argument("--out", "--json", dest="json", metavar="OUT.json",
                   help="write the analysis as JSON (--json is an alias)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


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
    check_touches(touches, asm.problem.model)  # units, joint limits, duplicated poses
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
