"""planecal crosscheck: compare two models by inter-point distances (seed section 5.1)."""

from __future__ import annotations

import argparse

from planecal import __version__
from planecal.core.model import Model
from planecal.data.io import check_outputs, load_robot, read_touches, sha256_of, write_json
from planecal.errors import InputError
from planecal.identification.crosscheck import crosscheck, internal_names, mixed_model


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
