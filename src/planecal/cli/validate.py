"""planecal validate: does the calibration predict touches it was not fitted to?"""

from __future__ import annotations

import argparse

from planecal.cli import cli_wording
from planecal.cli.common import parse_fix, parse_separations
from planecal.cli.fixing import parse_description_fix
from planecal.core.model import Model
from planecal.data.io import (
    check_outputs,
    load_robot,
    merge_touches,
    read_touches,
    split_list,
    write_json,
)
from planecal.errors import InputError
from planecal.identification.crossval import validate
from planecal.identification.stages import CalibrationOptions, assemble_in_terms
from planecal.output.text import validation_lines


def _runs(items: list[str], n_joints: int | None) -> dict:
    runs = {}
    for item in items:
        name, eq, files = item.partition("=")
        if not eq or not name or not files:
            raise InputError(f"--run {item}: expected NAME=FILE[,FILE...]")
        if name in runs:
            raise InputError(f"--run {name} given twice")
        runs[name] = merge_touches([read_touches(f.strip(), n_joints)
                                    for f in files.split(",") if f.strip()])
    return runs


def run(args: argparse.Namespace) -> int:
    files = [f.strip() for item in args.run for f in item.partition("=")[2].split(",")
             if f.strip()]
    check_outputs([("--json", args.json)], [args.robot, *files])
    robot = load_robot(args.robot)
    n = robot.n_joints
    runs = _runs(args.run, n)
    fixed: tuple[str, ...] = ()
    entries: dict[str, float | None] = {}
    if args.fix:
        if not isinstance(robot, Model):  # DH-table entries (joint4.d=302.7) or names
            fixed, entries = parse_description_fix(split_list(args.fix), robot)
        else:
            fixed, robot = parse_fix(args.fix, robot)
    opts = CalibrationOptions(fixed=fixed, fixed_entries=entries, auto_fix=args.auto_fix,
                              reference=args.reference_plane,
                      parallel=tuple(p for p in (args.parallel or "").split(",") if p),
                      separations=parse_separations(args.separation))
    if entries:  # an entry no split can hold is refused once, before any split runs
        assemble_in_terms(robot, merge_touches(list(runs.values())), fixed=fixed,
                          fixed_entries=entries, reference=opts.reference)
    splits = validate(robot, runs, opts)
    lines = validation_lines(splits)  # the table and one verdict line
    worse = [s for s in splits if s.error is None and not s.better]
    failed = [s for s in splits if s.error is not None]
    if args.json:
        write_json(args.json, {"splits": [
            {"name": s.name, "train": s.train, "test": s.test, "nominal_rms_mm": s.nominal_rms,
             "calibrated_rms_mm": s.calibrated_rms, "fit_rms_mm": s.fit_rms,
             "nominal_per_plane_mm": s.nominal_per_plane,
             "calibrated_per_plane_mm": s.calibrated_per_plane, "free": s.free,
             "fixed": list(s.fixed), "error": s.error} for s in splits]})
    if not args.quiet:
        print("\n".join(cli_wording(line) for line in lines))
    return 0 if not worse and not failed else 1
