"""planecal crosscheck: compare two models by inter-point distances (seed section 5.1)."""

from __future__ import annotations

import argparse

from planecal import __version__
from planecal.core.model import Model
from planecal.data.io import check_outputs, load_robot, read_touches, sha256_of, write_json
from planecal.errors import InputError
from planecal.identification.crosscheck import crosscheck, internal_names, mixed_model

HELP = "compare two models by all pairwise tip distances at the same joint readings"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", action="append", required=True, metavar="MODEL",
                   help="model YAML, robot description (DH/URDF YAML, e.g. an --export of "
                        "planecal calibrate) or built-in name; give exactly two")
    p.add_argument("--data", required=True, metavar="POSES.csv",
                   help="joint readings q1..qn (deg), e.g. a touch or point CSV")
    p.add_argument("--mixed", action="store_true",
                   help="compare B against B with the internal parameters of A (the paper's "
                        "mixed parameter set)")
    p.add_argument("--true", metavar="MODEL",
                   help="true robot (simulation): also each model's error after rigid fit, "
                        "and, for descriptions, in the robot's own base frame")
    p.add_argument("--out", "--json", dest="json", metavar="OUT.json",
                   help="write the comparison as JSON (--json is an alias)")
    p.add_argument("--quiet", action="store_true")


def run(args: argparse.Namespace) -> int:
    if len(args.model) != 2:
        raise InputError(f"--model given {len(args.model)} times; give exactly two models")
    check_outputs([("--json", args.json)], [args.data, *args.model, args.true])
    a, b = (load_robot(m) for m in args.model)
    if args.mixed:
        if not (isinstance(a, Model) and isinstance(b, Model)):
            raise InputError("--mixed swaps identification-model parameters: give two "
                             "identification models (calibrated.yaml of --model-out), not "
                             "robot descriptions")
        a = mixed_model(a, b, name=f"{b.name} with internal parameters of {a.name}")
    true = load_robot(args.true) if args.true else None
    poses = read_touches(args.data, a.n_joints)
    cc = crosscheck(a, b, poses.theta, true=true)
    if args.json:
        out = cc.as_dict()
        out.update({"version": __version__, "command": "planecal " + " ".join(args._argv),
                    "models": list(args.model), "mixed": bool(args.mixed),
                    "internal_parameters": list(internal_names(b))
                    if args.mixed and isinstance(b, Model) else None,
                    "data": {"path": args.data, "sha256": sha256_of(args.data)}})
        write_json(args.json, out)
    if not args.quiet:
        print(f"cross-check of '{cc.name_a}' and '{cc.name_b}' on {cc.poses} poses "
              f"({cc.pairs} pairs of inter-point distances):")
        print(f"  RMS of distance differences {cc.rms_mm:.4f} mm, max {cc.max_mm:.4f} mm, "
              f"mean {cc.mean_mm:+.4f} mm")
        if cc.aligned_rms_a_mm is not None:
            print(f"  against the true model after best rigid fit: A {cc.aligned_rms_a_mm:.4f} "
                  f"mm, B {cc.aligned_rms_b_mm:.4f} mm RMS tip error")
        base = [f"{k} {v:.4f} mm" for k, v in (("A", cc.base_rms_a_mm),
                                                ("B", cc.base_rms_b_mm)) if v is not None]
        if base:
            print("  against the true robot in its own base frame (no fit): "
                  + ", ".join(base) + " RMS tip error")
        if args.json:
            print(f"wrote {args.json}")
    return 0
