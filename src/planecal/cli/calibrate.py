"""planecal calibrate: identify the robot's parameters from plane touches.

Parses the options into ``CalibrationOptions``, calls ``planecal.calibrate`` (the library's
one pipeline), prints the summary and writes the outputs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from planecal import __version__
from planecal.cli import cli_wording
from planecal.cli.common import (
    check_calibrate_options,
    parse_fix,
    parse_floats,
    parse_prior,
    parse_separations,
)
from planecal.cli.fixing import parse_description_fix
from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.io import (
    check_not_input,
    load_model,
    load_robot,
    read_touch_files,
    read_touches,
    save_model,
    sha256_of,
    split_list,
    write_json,
    write_table,
)
from planecal.errors import InputError
from planecal.identification.defaults import DEFAULT_THRESHOLD, PROBE_REPEATABILITY_MM
from planecal.identification.pipeline import CalibrationRun, calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.output.htmlreport import report_files, write_report
from planecal.output.report import (
    environment,
    per_touch_table,
    point_summary_text,
    run_result_dict,
    run_summary_text,
)
from planecal.output.robotfile import (
    check_export,
    export_robot,
    resolve_export_format,
)
from planecal.robot.describe import RobotDescription


def options_from_args(args: argparse.Namespace, robot: Model | RobotDescription
                      ) -> tuple[CalibrationOptions, Model | RobotDescription]:
    """``CalibrationOptions`` (and the robot with ``--fix NAME=VALUE`` applied) from the
    command line."""
    fixed_values: dict[str, float] = {}
    entries: dict[str, float | None] = {}
    if isinstance(robot, Model):
        fixed, robot = parse_fix(args.fix, robot)
        given = [f.partition("=")[0].strip() for f in split_list(args.fix) if "=" in f]
        fixed_values = {nm: robot.value(nm) for nm in given}
    else:
        fixed, entries = parse_description_fix(split_list(args.fix), robot)
    start = load_model(args.start) if args.start else None
    n = robot.n_joints
    joint_sigma = parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", n)
    point_sigma = parse_floats(getattr(args, "point_noise_mm", None), "--point-noise-mm", 3)
    prior_default, prior = parse_prior(args.prior_std)
    opts = CalibrationOptions(
        method=args.method, fixed=fixed, fixed_values=fixed_values, fixed_entries=entries,
        auto_fix=args.auto_fix,
        reference=args.reference_plane,
        parallel=tuple(split_list(args.parallel)),
        separations=parse_separations(args.separation),
        plane_sigma=args.plane_noise_mm,
        point_sigma=None if point_sigma is None else tuple(point_sigma),
        joint_sigma=None if joint_sigma is None else joint_sigma * 1e-3,
        prior_std=prior, prior_default=prior_default, start=start, max_iter=args.max_iter,
        outliers=args.outliers,
        outlier_threshold=args.outlier_threshold or DEFAULT_THRESHOLD,
        outlier_loss=args.outlier_loss or "cauchy", guard=not args.no_guard,
        temper=not args.no_weighting,
        probe_repeatability=PROBE_REPEATABILITY_MM if args.probe_repeatability_mm is None
        else args.probe_repeatability_mm)
    return opts, robot


def run(args: argparse.Namespace) -> int:
    paths = split_list(args.data)
    if not paths:
        raise InputError("--data: give a touch CSV file")
    check_calibrate_options(args)  # issue 17: every option and output checked first
    args.data_paths = paths
    args.data = ",".join(paths)
    robot = load_robot(args.robot)
    args.points_paths = split_list(args.points)
    inputs = [*paths, args.test, args.robot, args.start, *args.points_paths]
    for out in (args.out, args.model_out, args.export):
        check_not_input(out, inputs)
    if args.method != "ilm" and (args.joint_noise_mrad or args.prior_std or args.start):
        raise InputError("--joint-noise-mrad, --prior-std and --start are ILM options; "
                         "add --method ilm or remove them")
    if args.plane_noise_mm is not None and not args.plane_noise_mm > 0:
        raise InputError("--plane-noise-mm must be > 0")
    _check_options(args)
    if args.start and not isinstance(robot, Model):
        raise InputError(f"--start needs an identification model; {args.robot} is a robot "
                         "description (its identification model is built from the touches)")
    if args.export and isinstance(robot, Model):
        raise InputError("--export writes the calibrated robot back in its description's "
                         "convention; --robot must be a robot description (DH/URDF YAML)")
    export_format = resolve_export_format(args.export, args.export_format, args.ur_hash) \
        if args.export or args.export_format or args.ur_hash is not None else None
    if export_format is not None:
        check_export(export_format, robot)
    touches, _ = read_touch_files(paths, robot.n_joints)
    test = read_touches(args.test, robot.n_joints) if args.test else None
    external = _read_points(args.points_paths, robot.n_joints)
    points = touches.points is not None
    if points:
        if args.residuals_out:
            raise InputError(f"{args.data} has x,y,z columns (point model): --residuals-out is "
                             "for plane touches (point residuals are in RESULT.json)")
        if args.report:
            raise InputError(f"{args.data} has x,y,z columns (point model): --report is for "
                             "plane touches")
        if args.plane_noise_mm is not None or args.outliers:
            raise InputError(f"{args.data} has x,y,z columns (point model): --plane-noise-mm, "
                             "--outliers and --report are for plane touches; use "
                             "--point-noise-mm")
        if not isinstance(robot, Model):
            raise InputError(f"{args.data}: point data (x,y,z) need an identification model")
    elif args.point_noise_mm is not None:
        raise InputError(f"--point-noise-mm is for point data; {args.data} has no x,y,z columns")
    if points and external is not None:
        raise InputError(f"{args.data} has x,y,z columns (point model): --points scores a "
                         "plane calibration against external points; score a point "
                         "calibration with planecal accuracy")
    opts, robot = options_from_args(args, robot)
    result = calibrate(robot, touches, opts, test=test)
    record = run_result_dict(result, _provenance(args, paths, points), points=external,
                             points_paths=args.points_paths or None)
    if "accuracy" in record:
        record["accuracy"]["files"] = [{"path": p, "sha256": sha256_of(p)}
                                       for p in args.points_paths]
    if args.out:
        write_json(args.out, record)
    if args.residuals_out:
        write_table(args.residuals_out, per_touch_table(result))
    report = write_report(record, args.report) if args.report else None
    if result.decision == "refused" and not args.write_unfit:
        if not args.quiet:
            _print(result, args, report, record, written=(args.out, args.residuals_out, report))
        print(f"planecal: refused: {cli_wording(result.decision_reason)}; no model written "
              "(--write-unfit writes it anyway)", file=sys.stderr)
        return 1
    if result.did_not_fit and not args.write_unfit:
        if not args.quiet:
            for path in (args.out, report):
                if path:
                    print(f"wrote {path}")
        print(f"planecal: did not fit: {cli_wording(result.did_not_fit)}; no model written "
              "(--write-unfit writes it anyway)", file=sys.stderr)
        return 1
    if args.model_out:
        save_model(args.model_out, result.model, header=_model_header(result, args.data))
    if args.export:
        assert result.assembled is not None and result.assembled.conversion is not None
        export_robot(args.export, result.assembled.conversion, result.model,
                     fmt=export_format, ur_hash=args.ur_hash, span=result.touched_span)
    if not args.quiet:
        _print(result, args, report, record)
    if not result.converged:
        print(f"planecal: did not converge: {result.calibration.message}", file=sys.stderr)
        return 1
    return 0


def _read_points(paths: list[str], n_joints: int) -> Touches | None:
    """The external points of --points (x,y,z columns required), or None."""
    if not paths:
        return None
    external, _ = read_touch_files(paths, n_joints)
    if external.points is None:
        raise InputError(f"--points {','.join(paths)}: no x,y,z columns; give measured 3-D "
                         "points (q1..qn in deg, x,y,z in mm), as planecal accuracy reads them")
    return external


def _model_header(result: CalibrationRun, data: str) -> str:
    cal = result.calibration
    if result.assembled is None:
        return (f"calibrated by planecal {__version__} ({cal.method}, point model) from "
                f"{data}\nframe -1 = the robot's frame 0; the instrument frame is in "
                "RESULT.json")
    if result.kept_nominal:
        return ("nominal model kept: the calibration did not predict held-out touches "
                f"better ({data})")
    return f"calibrated by planecal {__version__} ({cal.method}) from {data}"


def _provenance(args: argparse.Namespace, paths: list[str], points: bool) -> dict:
    """The RESULT.json fields that say how the run was made (command, inputs, hashes)."""
    test = None if not args.test else {"path": args.test, "sha256": sha256_of(args.test)}
    if points:
        return {"version": __version__, "command": "planecal " + " ".join(args._argv),
                "data": _data_record(paths), "test": test}
    return {
        "version": __version__,
        "command": "planecal " + shlex.join(args._argv),
        "environment": environment(),
        "data": _data_record(paths),
        "test": test,
        "inputs": [{"role": role, "path": path, "sha256": sha256_of(path)}
                   for role, path in (("robot", args.robot), ("start", args.start))
                   if path and Path(path).is_file()],
    }


def _print(result: CalibrationRun, args: argparse.Namespace, report: Path | None,
           record: dict, written: tuple | None = None) -> None:
    if result.assembled is None:
        print(point_summary_text(result.calibration))  # type: ignore[arg-type]
    else:
        if args.auto_fix:
            print("\n".join(f"auto-fix: fixed {why}" for why in result.auto_fix_reasons)
                  or "auto-fix: nothing to fix, all free parameters are identifiable")
        print(cli_wording(run_summary_text(result, internal=args.internal)))
        for nt in result.notes:
            print(f"  note: {cli_wording(nt)}")
        for w in result.warnings[len(result.calibration.warnings):]:
            print(f"planecal: warning: {cli_wording(w)}", file=sys.stderr)
    acc = record.get("accuracy")
    if isinstance(acc, dict):
        nom, cal = acc["nominal"], acc["calibrated"]
        outside = acc["touched_span"]["points_outside"]
        print(f"measured accuracy at {acc['count']} external points (never used by the "
              f"calibration; instrument frame and marker fitted per model): 3-D RMS nominal "
              f"{nom['rms_mm']:.4f} mm -> calibrated {cal['rms_mm']:.4f} mm (max "
              f"{nom['max_mm']:.4f} -> {cal['max_mm']:.4f} mm)"
              + (f"; {outside} point(s) outside the touched joint span" if outside else ""))
    for path in ((args.out, args.residuals_out, args.model_out, args.export, report)
                 if written is None else written):
        if path:
            print(f"wrote {path}")


def _data_record(paths: list[str]) -> dict:
    """RESULT.json 'data': path and SHA-256 (and every file when there are several)."""
    if len(paths) == 1:
        return {"path": paths[0], "sha256": sha256_of(paths[0])}
    return {"path": ",".join(paths), "sha256": None,
            "files": [{"path": p, "sha256": sha256_of(p)} for p in paths]}


def _check_options(args: argparse.Namespace) -> None:
    """Contradictory or impossible option combinations, before any work."""
    inputs = [*args.data_paths, args.test, args.robot, args.start, *args.points_paths]
    if args.report:
        for name in report_files():
            check_not_input(Path(args.report) / name, inputs)
        if Path(args.report).exists() and not Path(args.report).is_dir():
            raise InputError(f"--report {args.report}: exists and is not a directory")
    outs = [o for o in (args.out, args.model_out, args.residuals_out) if o]
    if len({Path(o).resolve() for o in outs}) < len(outs):
        raise InputError(f"--out, --model-out and --residuals-out name the same file "
                         f"({', '.join(outs)}); give different files")
    for o in outs:
        if Path(o).is_dir():
            raise InputError(f"{o}: is a directory; give a file name")
    if args.test and any(Path(args.test).resolve() == Path(p).resolve()
                         for p in args.data_paths):
        raise InputError(f"--test {args.test} is the --data file; test touches must be "
                         "independent of the calibration touches")
    if (args.outlier_threshold is not None or args.outlier_loss) and not args.outliers:
        raise InputError("--outlier-threshold and --outlier-loss need --outliers report|remove")
    if args.outlier_threshold is not None and not args.outlier_threshold > 0:
        raise InputError("--outlier-threshold must be > 0")
    if args.max_iter < 1:
        raise InputError("--max-iter must be at least 1")
