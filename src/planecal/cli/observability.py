"""planecal observability: how well does a set of touches determine the parameters?"""

from __future__ import annotations

import argparse

import numpy as np

from planecal.cli.common import PLANE_NOISE_MM, parse_fix
from planecal.core.limits import float_option, seed_option
from planecal.core.model import Model
from planecal.core.problem import PlaneProblem, is_length, std_display
from planecal.data.io import (
    check_outputs,
    load_robot,
    read_touch_files,
    write_json,
)
from planecal.data.validate import check_touches
from planecal.identification.assemble import assemble
from planecal.identification.observability import identifiability, indices, parameter_std

HELP = ("observability indices, singular values, weakest directions, identifiability and "
        "predicted parameter std of a touch set, at the nominal model")

HALVES = 8  # random halves averaged for the 'half the poses' column


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="built-in name (puma560), model YAML or robot description")
    p.add_argument("--data", required=True,
                   help="touch CSV (q1..qn in degrees, optional plane column); comma-separate "
                        "several files")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]",
                   help="hold parameters (comma-separated; value in mm or deg), e.g. a2")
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


def analyse(problem: PlaneProblem, sigma: float, rng: np.random.Generator) -> dict:
    """Everything the command reports, as JSON-ready data (mm, mrad for std).

    Indices are those of ``observability.indices`` on the plain Jacobian at ``model``
    (what ``calibrate`` reports). The identifiability verdict and the predicted std use the
    Jacobian with its component along the nominal residual removed, as
    ``identify.check_identifiable`` does (the misfit of the start model would otherwise
    make the common scale of the lengths look observable).
    """
    model, theta, fixed = problem.model, problem.theta, problem.fixed
    free = problem.free
    m = theta.shape[0]
    idx = [problem.index(nm) for nm in free]
    g, K, _ = problem.loop()(problem.phi_bar, theta)
    J = K[:, 0, idx]
    ind = indices(J)
    r = g[:, 0]
    Jp = J
    if np.linalg.norm(r) > 0:
        rhat = r / np.linalg.norm(r)
        Jp = J - np.outer(rhat, rhat @ J)
    values = problem.phi_bar[idx]
    ident = identifiability(Jp, free, values=values, sigma=sigma,
                            length_mask=np.array([is_length(nm) for nm in free]))
    std = parameter_std(Jp, sigma)
    half = np.full((HALVES, len(free)), np.inf)
    if m // 2 >= len(free):
        for h in range(HALVES):
            idx = rng.choice(m, m // 2, replace=False)
            half[h] = parameter_std(Jp[idx], sigma)
    half_std = np.median(half, axis=0)

    def direction(d) -> dict:
        return {"kind": d.kind, "parameters": list(d.parameters), "weights": list(d.weights),
                "singular_value": d.singular_value, "predicted_std": d.predicted_std,
                "advice": d.advice}

    return {
        "robot": model.name, "poses": m, "free": list(free), "fixed": list(fixed),
        "sigma_plane_mm": sigma,
        "observability": ind.as_dict(), "condition_number": ind.condition_number,
        "singular_values": ind.singular_values.tolist(),
        "identifiability": {"ok": ident.ok, "rank": ident.rank, "message": ident.message(),
                            "null_directions": [direction(d) for d in ident.null_directions],
                            "weak_directions": [direction(d) for d in ident.weak_directions]},
        "predicted_std_mm_mrad": {
            nm: {"std": std_display(nm, std[k]),
                 "half_poses": std_display(nm, half_std[k]),
                 "double_poses": std_display(nm, std[k] / np.sqrt(2.0))}
            for k, nm in enumerate(free)},
    }


def report_lines(res: dict) -> list[str]:
    """The printed report of ``analyse``."""
    o = res["observability"]
    out = [f"planecal observability: {res['robot']}, {res['poses']} touches, "
           f"{len(res['free'])} free parameters"
           + (f", fixed {', '.join(res['fixed'])}" if res["fixed"] else ""), "",
           "observability indices (unit-norm columns, nominal model):",
           f"  O1 (D-opt, Borm & Menq)     {o['O1']:.4g}",
           f"  O2 (1/condition number)     {o['O2']:.4g}   condition number "
           f"{res['condition_number']:.2f}",
           f"  O3 (s_min, E-opt)           {o['O3']:.4g}",
           f"  O4 (noise amplification)    {o['O4']:.4g}",
           f"  O5 (1/sum 1/s)              {o['O5']:.4g}",
           f"  A-optimality (1/sum s^-2)   {o['A_optimality']:.4g}", "",
           "singular values: " + " ".join(f"{s:.3g}" for s in res["singular_values"]), ""]
    idn = res["identifiability"]
    out.append("weakest directions (parameter: weight in column-scaled units):")
    for d in idn["null_directions"] + idn["weak_directions"]:
        terms = ", ".join(f"{p} {w:+.2f}" for p, w in zip(d["parameters"], d["weights"],
                                                          strict=True))
        out.append(f"  s = {d['singular_value']:.3g} ({d['kind']}): {terms}")
    out += ["", "identifiability: " + idn["message"], ""]
    sig = res["sigma_plane_mm"]
    m = res["poses"]
    out.append(f"predicted std for sigma_plane = {sig} mm (mm / mrad); the same kind of "
               f"poses, {m // 2} (random halves, median), {m} (this set), {2 * m} (x 1/sqrt 2):")
    out.append(f"{'param':>8}{m // 2:>12}{m:>12}{2 * m:>12}")
    for nm, v in res["predicted_std_mm_mrad"].items():
        out.append(f"{nm:>8}{v['half_poses']:>12.4g}{v['std']:>12.4g}{v['double_poses']:>12.4g}")
    return out


def run(args: argparse.Namespace) -> int:
    seed_option(args.seed)
    float_option(args.plane_noise_mm, "--plane-noise-mm", *PLANE_NOISE_MM)
    check_outputs([("--json", args.json)], [args.data, args.robot])

    robot = load_robot(args.robot)
    if isinstance(robot, Model):
        fixed, robot = parse_fix(args.fix, robot)
    else:
        fixed = tuple(p.strip() for f in args.fix or [] for p in f.split(",") if p.strip())
    touches, _ = read_touch_files(args.data, robot.n_joints)
    check_touches(touches, robot)  # validate first: units, joint limits, duplicated poses
    asm = assemble(robot, touches, fixed=fixed, reference=args.reference_plane,
                   parallel=tuple(p for p in (args.parallel or "").split(",") if p),
                   plane_sigma=args.plane_noise_mm)
    check_touches(touches, asm.problem.model)  # units, joint limits, duplicated poses
    res = analyse(asm.problem, args.plane_noise_mm, np.random.default_rng(args.seed))
    res["assembly_notes"] = list(asm.notes)
    if args.json:
        write_json(args.json, res)
    if not args.quiet:
        print("\n".join(report_lines(res)))
        if args.json:
            print(f"wrote {args.json}")
    return 0
