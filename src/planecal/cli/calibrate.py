"""planecal calibrate: identify the robot's parameters from plane touches."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np

from planecal import __version__
from planecal.cli.common import check_calibrate_options, parse_fix, parse_floats, parse_prior
from planecal.data.io import (
    check_not_input,
    load_model,
    read_touches,
    save_model,
    sha256_of,
    write_json,
)
from planecal.data.validate import check_pose_count, check_touches, conditioning, far_off_plane
from planecal.errors import IdentifiabilityError, InputError, PlanecalError
from planecal.identification.identify import METHODS, PlaneProblem, identify
from planecal.identification.robust import (
    DEFAULT_THRESHOLD,
    LOSSES,
    MODES,
    detect_outliers,
    identify_robust,
    outlier_dict,
)
from planecal.output.htmlreport import write_report
from planecal.output.report import environment, result_dict, summary_text

HELP = "calibrate a robot from plane touches (NLS or the Implicit Loop Method)"


def load_robot(spec: str):
    """A ``Model`` (identification form) or a ``RobotDescription`` (DH/URDF in its base frame)."""
    import yaml

    from planecal.robot.builtin import builtin_names, builtin_text
    from planecal.robot.describe import is_description_doc, load_description

    s = str(spec)
    if s in builtin_names() and not Path(s).exists():
        doc = yaml.safe_load(builtin_text(s))
    elif Path(s).is_file() and s.endswith((".yaml", ".yml")):
        from planecal.data.io import load_yaml

        doc = load_yaml(s)
    else:
        doc = None
    if is_description_doc(doc):
        return load_description(s)
    return load_model(s)


def load_data(spec: list[str] | str, n_joints: int):
    """One or several touch CSV files (comma-separated or repeated ``--data``), merged."""
    from planecal.data.assemble import merge_touches

    items = [spec] if isinstance(spec, str) else list(spec)
    paths = [p.strip() for item in items for p in item.split(",") if p.strip()]
    return merge_touches([read_touches(p, n_joints) for p in paths]), paths


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, help="built-in name (puma560) or model YAML")
    p.add_argument("--data", required=True, action="append",
                   help="touch CSV (q1..qn in degrees; optional plane column); repeat or "
                        "comma-separate for several files")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]",
                   help="hold parameters (comma-separated; value in mm or deg), e.g. a2=432.3")
    p.add_argument("--method", choices=METHODS, default="nls")
    p.add_argument("--plane-noise-mm", type=float, metavar="S",
                   help="plane/probe noise sigma (mm): chi-square for NLS, required for ILM")
    p.add_argument("--point-noise-mm", metavar="S",
                   help="instrument noise sigma (mm), one value or x,y,z, for data with x,y,z "
                        "columns (the point model): chi-square for NLS, required for ILM")
    p.add_argument("--joint-noise-mrad", metavar="S",
                   help="ILM joint reading sigma (mrad), one value or one per joint")
    p.add_argument("--prior-std", metavar="LEN_MM,ANGLE_MRAD[,NAME=V...]",
                   help="ILM prior std (default 2,2); 'inf' = no prior; per-parameter overrides")
    p.add_argument("--start", metavar="MODEL",
                   help="ILM prior mean phi_bar (default: the --robot model)")
    p.add_argument("--test", metavar="TEST.csv", help="independent test touches")
    p.add_argument("--out", metavar="RESULT.json")
    p.add_argument("--model-out", metavar="CALIBRATED.yaml")
    p.add_argument("--max-iter", type=int, default=50)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--auto-fix", action="store_true",
                   help="also fix the minimal set of parameters the touches cannot determine "
                        "(rule: observability.auto_fix); prints what was fixed and why")
    p.add_argument("--report", metavar="DIR",
                   help="write DIR/report.html (self-contained) and the figure PNGs")
    p.add_argument("--outliers", choices=MODES,
                   help="robust first pass: 'report' lists outlying touches, 'remove' also "
                        "refits without them (they are listed in the result and report)")
    p.add_argument("--outlier-threshold", type=float, metavar="Z",
                   help=f"|normalised residual| limit (default {DEFAULT_THRESHOLD:g})")
    p.add_argument("--outlier-loss", choices=LOSSES, help="robust loss (default cauchy)")
    p.add_argument("--reference-plane", metavar="LABEL",
                   help="the plane that carries frame -1 (default: the first in the data)")
    p.add_argument("--parallel", metavar="LABEL[,LABEL...]",
                   help="planes known to be parallel to the reference plane")
    p.add_argument("--separation", action="append", metavar="LABEL=MM",
                   help="known offset of a parallel plane from the reference plane (mm, "
                        "towards the robot positive): gives the scale, no length needs fixing")
    p.add_argument("--export", metavar="OUT.yaml|OUT.urdf",
                   help="write the calibrated robot back as a DH table (its own convention) or "
                        "URDF, in the robot's base frame (robot descriptions only); for a robot "
                        "read from a URDF, OUT.urdf is that URDF with only the chain's joint "
                        "origins corrected")
    p.add_argument("--no-guard", action="store_true",
                   help="skip the 5-fold cross-validation against the nominal model")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from planecal.core.model import Model
    from planecal.data.assemble import assemble
    from planecal.identification.crossval import FitOptions, auto_fix_problem, guard
    from planecal.identification.identify import solution_phi

    paths = [p.strip() for item in args.data for p in item.split(",") if p.strip()]
    if not paths:
        raise InputError("--data: give a touch CSV file")
    check_calibrate_options(args)  # issue 17: every option and output checked first
    args.data_paths = paths
    args.data = paths[0] if len(paths) == 1 else ",".join(paths)
    robot = load_robot(args.robot)
    is_model = isinstance(robot, Model)
    inputs = [*paths, args.test, args.robot, args.start]
    check_not_input(args.out, inputs)
    check_not_input(args.model_out, inputs)
    check_not_input(args.export, inputs)
    if args.method == "nls" and (args.joint_noise_mrad or args.prior_std or args.start):
        raise InputError("--joint-noise-mrad, --prior-std and --start are ILM options; "
                         "add --method ilm or remove them")
    if args.plane_noise_mm is not None and not args.plane_noise_mm > 0:
        raise InputError("--plane-noise-mm must be > 0")
    _check_options(args)
    if args.start:
        if not is_model:
            raise InputError(f"--start needs an identification model; {args.robot} is a robot "
                             "description (its identification model is built from the touches)")
        start = load_model(args.start)
        if start.params.shape != robot.params.shape or start.conventions != robot.conventions:
            raise InputError(f"--start {args.start}: its rows do not match --robot {args.robot}")
        robot = start
    if is_model:
        fixed, robot = parse_fix(args.fix, robot)
    else:
        fixed = tuple(p.strip() for f in args.fix or [] for p in f.split(",") if p.strip())
        if any("=" in f for f in fixed):
            raise InputError("--fix NAME=VALUE needs an identification model; with a robot "
                             "description give the names only (held at the nominal value)")
    if args.export and is_model:
        raise InputError("--export writes the calibrated robot back in its description's "
                         "convention; --robot must be a robot description (DH/URDF YAML)")
    touches, _ = load_data(paths, robot.n_joints)
    test = read_touches(args.test, robot.n_joints) if args.test else None
    check_touches(touches, robot)  # issue 17: units, limits, duplicates before computing
    if touches.points is not None:  # x,y,z columns: open-loop point model (issue 5)
        if not is_model:
            raise InputError(f"{args.data}: point data (x,y,z) need an identification model")
        check_touches(touches, robot)
        return _run_points(args, robot, fixed, touches, test)
    if args.point_noise_mm is not None:
        raise InputError(f"--point-noise-mm is for point data; {args.data} has no x,y,z columns")
    parallel = tuple(p for p in (args.parallel or "").split(",") if p)
    separations = _parse_separations(args.separation)
    asm = assemble(robot, touches, fixed=fixed, reference=args.reference_plane,
                   parallel=parallel, separations=separations, plane_sigma=args.plane_noise_mm)
    model = asm.problem.model
    unknown = [nm for nm in fixed if nm not in asm.problem.names]
    if unknown:
        raise InputError(f"--fix {unknown[0]}: no such parameter of the identification model "
                         f"(parameters: {', '.join(asm.problem.free)})")
    check_touches(touches, model)  # units, joint limits, duplicated poses
    if test is not None:
        check_touches(test, model)
    joint_sigma = parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", model.n_joints)
    problem = replace(asm.problem, joint_sigma=None if joint_sigma is None else joint_sigma * 1e-3)
    if test is not None:
        tp = None
        if test.plane is not None and problem.planes:
            bad = sorted(set(test.plane) - set(asm.labels))
            if bad:
                raise InputError(f"{args.test}: plane(s) {bad} are not in the data "
                                 f"(planes: {', '.join(asm.labels)})")
            tp = np.array([asm.labels.index(p) for p in test.plane], dtype=np.intp)
        problem = replace(problem, test_theta=test.theta, test_plane_of=tp)
    notes = list(asm.notes)
    auto_fixed: list[str] = []
    if args.auto_fix:
        problem, _, reasons = auto_fix_problem(problem, args.method, args.max_iter,
                                               args.plane_noise_mm)
        auto_fixed = [f"auto-fix: fixed {why}" for why in reasons]
        if not args.quiet:
            print("\n".join(auto_fixed) or "auto-fix: nothing to fix, all free parameters "
                  "are identifiable")
    problem = replace(problem, prior_std=parse_prior(args.prior_std, problem.free))
    check_pose_count(touches, len(problem.free), args.method)
    loop = problem.loop()
    input_warnings = far_off_plane(touches, loop(problem.phi_bar, touches.theta)[0][:, 0])
    outliers = None
    if args.outliers:
        cal, outliers = identify_robust(
            problem, mode=args.outliers, method=args.method, max_iter=args.max_iter,
            loss=args.outlier_loss or "cauchy",
            threshold=args.outlier_threshold or DEFAULT_THRESHOLD)
    else:
        try:
            cal = identify(problem, method=args.method, max_iter=args.max_iter)
        except IdentifiabilityError as err:
            raise _with_outlier_hint(err, problem, touches) from err
    guard_info = None
    if not args.no_guard and not args.outliers:
        opts = FitOptions(method=args.method, fixed=problem.fixed, auto_fix=False,
                          reference=args.reference_plane, parallel=parallel,
                          separations=separations, plane_sigma=args.plane_noise_mm,
                          joint_sigma=problem.joint_sigma, prior_std=problem.prior_std,
                          max_iter=args.max_iter)
        verdict, use = guard(robot, touches, opts)
        guard_info = {"folds": verdict.folds, "nominal_rms_mm": verdict.nominal_rms,
                      "calibrated_rms_mm": verdict.calibrated_rms, "action": verdict.action,
                      "note": verdict.note}
        notes.append("guard: " + verdict.note)
        if verdict.action == "ilm-prior" and use is not None:
            problem = replace(problem, plane_sigma=use.plane_sigma, prior_std=None)
            cal = identify(problem, method="ilm", max_iter=args.max_iter)
        elif verdict.action == "nominal":
            input_warnings.append(verdict.note)
    phi = solution_phi(problem, cal)
    kept = np.ones(touches.count, dtype=bool)
    if outliers is not None and outliers.removed:
        kept[outliers.index] = False
    after_all = loop(phi, touches.theta)[0][:, 0]
    input_warnings += far_off_plane(touches, after_all, "calibrated")
    K = loop(phi, touches.theta[kept])[1][:, 0, [problem.index(nm) for nm in cal.free]]
    input_warnings += conditioning(K, cal.free, cal.noise_amplification_index)
    if outliers is not None and outliers.count:
        lines = ", ".join(str(touches.lines[i]) for i in outliers.index[:10])
        input_warnings.append(
            f"{args.data}: {outliers.count} outlying touch(es) (|z| > {outliers.threshold:g}) "
            f"at line(s) {lines}{' ...' if outliers.count > 10 else ''}: "
            + ("removed from the fit" if outliers.removed else
               "kept in the fit (--outliers remove refits without them)"))
    extra = {
        "version": __version__,
        "command": "planecal " + shlex.join(args._argv),
        "environment": environment(),
        "data": _data_record(paths),
        "test": None if not args.test else {"path": args.test, "sha256": sha256_of(args.test)},
        "inputs": [{"role": role, "path": path, "sha256": sha256_of(path)}
                   for role, path in (("robot", args.robot), ("start", args.start))
                   if path and Path(path).is_file()],
        "warnings": list(cal.warnings) + input_warnings,
        "assembly": {"planes": list(asm.labels), "frozen_joints": list(asm.frozen_joints),
                     "held_for_frozen_joints": list(asm.held), "notes": notes,
                     "case": None if asm.conversion is None else asm.conversion.case},
        "planes": cal.planes,
        "rms_per_plane_mm": cal.rms_per_plane,
        "guard": guard_info,
    }
    if args.auto_fix:
        extra["auto_fix"] = auto_fixed
    if outliers is not None:
        extra["outliers"] = outlier_dict(outliers, cal, touches.theta, touches.lines,
                                         after=after_all)
    result = result_dict(cal, extra, test_theta=None if test is None or problem.planes
                         else test.theta)
    if args.out:
        write_json(args.out, result)
    report = write_report(result, args.report) if args.report else None
    keep_nominal = guard_info is not None and guard_info["action"] == "nominal"
    out_model = model if keep_nominal else cal.model
    if args.model_out:
        save_model(args.model_out, out_model, header=(
            f"calibrated by planecal {__version__} ({cal.method}) from {args.data}"
            if not keep_nominal else "nominal model kept: the calibration did not predict "
            f"held-out touches better ({args.data})"))
    if args.export:
        _export(args.export, asm, out_model)
    if not args.quiet:
        print(summary_text(cal))
        for nt in notes:
            print(f"  note: {nt}")
        for w in input_warnings:
            print(f"planecal: warning: {w}", file=sys.stderr)
        for path in (args.out, args.model_out, args.export, report):
            if path:
                print(f"wrote {path}")
    return 0 if cal.converged else 1


def _parse_separations(items: list[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items or []:
        lab, eq, val = item.partition("=")
        try:
            out[lab.strip()] = float(val)
        except ValueError:
            raise InputError(f"--separation {item}: expected LABEL=MM") from None
        if not eq or not lab.strip():
            raise InputError(f"--separation {item}: expected LABEL=MM")
    return out


def _export(path: str, asm, model) -> None:
    """Write the calibrated robot back in its description's convention (DH YAML or URDF)."""
    from planecal.data.io import write_text
    from planecal.robot.describe import description_to_yaml
    from planecal.robot.export import to_description
    from planecal.robot.urdf import description_to_urdf

    conv = asm.conversion
    if path.endswith(".urdf"):
        desc = to_description(conv, model, "general")
        src_desc = conv.description
        if src_desc.convention == "urdf" and src_desc.meta.get("urdf"):
            # URDF input: patch the user's own file (only the chain's joint origins change)
            from planecal.robot.urdf import patch_urdf, patched_tool

            nominal = to_description(conv, conv.model, "general")
            tool = patched_tool(src_desc.meta["urdf"], src_desc, desc, desc_nominal=nominal)
            note = (f"calibrated by planecal {__version__}: joint origins of "
                    f"{src_desc.meta['base_link']} -> {src_desc.meta['tip_link']} corrected; "
                    f"probe tool point in {src_desc.meta['tip_link']}: "
                    f"[{', '.join(f'{v:.6f}' for v in tool)}] mm (set tool: to this)")
            write_text(path, patch_urdf(src_desc.meta["urdf"], src_desc, desc,
                                        desc_nominal=nominal, comment=note))
            return
        write_text(path, description_to_urdf(desc))
        return
    convention = conv.description.convention
    if convention not in ("standard_dh", "modified_dh"):
        convention = "standard_dh"
    desc = to_description(conv, model, convention, hayati="beta")
    write_text(path, description_to_yaml(
        desc, header=f"calibrated by planecal {__version__}: {convention} in the base frame "
        "(Hayati rows written with a beta column: Rz Tz Tx Rx Ry)"))


def _data_record(paths: list[str]) -> dict:
    """RESULT.json 'data': path and SHA-256 (and every file when there are several)."""
    if len(paths) == 1:
        return {"path": paths[0], "sha256": sha256_of(paths[0])}
    return {"path": ",".join(paths), "sha256": None,
            "files": [{"path": p, "sha256": sha256_of(p)} for p in paths]}


def _check_options(args: argparse.Namespace) -> None:
    """Contradictory or impossible option combinations, before any work."""
    inputs = [*args.data_paths, args.test, args.robot, args.start]
    if args.report:
        for name in ("report.html", "plane_distance.png", "residual_histogram.png",
                     "normal_probability.png", "singular_values.png"):
            check_not_input(Path(args.report) / name, inputs)
        if Path(args.report).exists() and not Path(args.report).is_dir():
            raise InputError(f"--report {args.report}: exists and is not a directory")
    outs = [o for o in (args.out, args.model_out) if o]
    if len(outs) == 2 and Path(outs[0]).resolve() == Path(outs[1]).resolve():
        raise InputError(f"--out and --model-out both name {args.out}; give two files")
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


def _run_points(args: argparse.Namespace, model, fixed, touches, test) -> int:
    """Open-loop calibration from measured 3-D points (data with x,y,z columns)."""
    from planecal.identification.points import (
        PointProblem,
        identify_points,
        point_result_dict,
        point_summary_text,
    )

    if args.plane_noise_mm is not None or args.outliers or args.report:
        raise InputError(f"{args.data} has x,y,z columns (point model): --plane-noise-mm, "
                         "--outliers and --report are for plane touches; use --point-noise-mm")
    if test is not None and test.points is None:
        raise InputError(f"--test {args.test}: point calibration needs x,y,z test columns")
    sigma = parse_floats(args.point_noise_mm, "--point-noise-mm", 3)
    joint_sigma = parse_floats(args.joint_noise_mrad, "--joint-noise-mrad", model.n_joints)
    from planecal.identification.points import BASE_NAMES, point_free_names

    problem = PointProblem(
        model=model, theta=touches.theta, points=touches.points, fixed=fixed,
        point_sigma=None if sigma is None else tuple(sigma),
        joint_sigma=None if joint_sigma is None else joint_sigma * 1e-3,
        prior_std=parse_prior(args.prior_std, tuple(  # no prior on the instrument frame
            nm for nm in point_free_names(model, fixed) if nm not in BASE_NAMES)),
        test_theta=None if test is None else test.theta,
        test_points=None if test is None else test.points)
    cal = identify_points(problem, method=args.method, max_iter=args.max_iter)
    extra = {"version": __version__, "command": "planecal " + " ".join(args._argv),
             "data": _data_record(args.data_paths),
             "test": None if not args.test else {"path": args.test,
                                                 "sha256": sha256_of(args.test)}}
    if args.out:
        write_json(args.out, point_result_dict(cal, extra))
    if args.model_out:
        save_model(args.model_out, cal.model, header=(
            f"calibrated by planecal {__version__} ({cal.method}, point model) from {args.data}"
            "\nframe -1 = the robot's frame 0; the instrument frame is in RESULT.json"))
    if not args.quiet:
        print(point_summary_text(cal))
        for path in (args.out, args.model_out):
            if path:
                print(f"wrote {path}")
    return 0 if cal.converged else 1


def _with_outlier_hint(err: IdentifiabilityError, problem: PlaneProblem, touches) -> Exception:
    """A failed plain fit may be the work of a few gross outliers: say so if it is."""
    try:
        found = detect_outliers(problem)
    except PlanecalError:
        return err
    if not found.count:
        return err
    where = ", ".join(f"line {touches.lines[i]}" for i in found.index[:5])
    return IdentifiabilityError(
        f"{err} ({found.count} touch(es) look like outliers ({where}); if the rank problem "
        "comes from them, try --outliers remove)", err.directions)
