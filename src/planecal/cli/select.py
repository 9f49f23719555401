"""planecal select: choose the N touches of a candidate set that maximise an index."""

from __future__ import annotations

import argparse
import time

import numpy as np

from planecal.cli.common import parse_fix
from planecal.cli.posestudy import parse_region
from planecal.core.model import Model
from planecal.data.io import Touches, check_outputs, load_model, read_touches, write_touches
from planecal.data.simulate import TouchPlan, candidate_poses
from planecal.design.poses import select, subset_index
from planecal.errors import InputError
from planecal.identification.identify import plane_jacobian
from planecal.identification.observability import auto_fix, indices

HELP = ("choose N touch poses out of candidates (touch CSV or generated) maximising an "
        "observability index: greedy D-optimal start + exchange")

INDEX_CHOICES = ("O1", "O2", "O3", "O4", "O5")
RANDOM_REFERENCE = 200  # random subsets for the 'random choice' reference


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, help="built-in name (puma560) or model YAML")
    p.add_argument("--count", type=int, required=True, help="number of poses to choose")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]",
                   help="parameters held (default: chosen by auto-fix, e.g. the scale)")
    p.add_argument("--index", choices=INDEX_CHOICES, default="O4",
                   help="index to maximise (default O4, the noise amplification index)")
    p.add_argument("--region-mm", metavar="XMIN,XMAX,YMIN,YMAX",
                   help="plane region of generated candidates (default the paper's)")
    p.add_argument("--tilt-max-deg", type=float, help="maximum probe tilt of generated poses")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--candidates", metavar="CANDIDATES.csv", help="touch CSV of candidates")
    g.add_argument("--generate", type=int, metavar="M",
                   help="generate M random reachable candidate poses on the nominal model")
    p.add_argument("--out", required=True, metavar="SELECTED.csv")


def generate(model: Model, count: int, region: str | None, tilt: float | None,
             rng: np.random.Generator) -> Touches:
    """``count`` noise-free random reachable touch poses of ``model`` with their tip points."""
    if count < 1:
        raise InputError("--generate/--candidates count must be >= 1")
    kw = parse_region(region)
    if tilt is not None:
        kw["tilt_max_deg"] = tilt
    plan = TouchPlan(grid=(0, 0), random=count, plane_noise_mm=(0.0, 0.0, 0.0),
                     joint_noise_rad=0.0, **kw)
    sim = candidate_poses(model, count, plan, rng)
    return Touches(theta=sim.theta_true, pose=tuple(f"c{i}" for i in range(count)),
                   points=sim.target)


def choose(model: Model, fix: list[str] | None, touches: Touches, count: int, index: str,
           rng: np.random.Generator, quiet: bool = False) -> tuple[np.ndarray, list[str]]:
    """Selected row numbers and the report lines."""
    fixed, model = parse_fix(fix, model)
    free = model.free_names(fixed)
    if not (1 <= count <= touches.count and touches.count >= len(free)):
        raise InputError(f"--count {count}: need count <= {touches.count} (the candidate "
                         f"poses), and at least {len(free)} candidates (free parameters); "
                         "give more candidates")
    J = plane_jacobian(model, touches.theta, free)
    lines: list[str] = []
    if fix is None:
        values = np.array([model.value(nm) for nm in free])
        more, reasons = auto_fix(J, free, values=values)
        if more:
            lines.append("no --fix given; auto-fix holds: " + " ".join(reasons))
            free = tuple(nm for nm in free if nm not in more)
            J = plane_jacobian(model, touches.theta, free)
    if not len(free) <= count <= touches.count:
        raise InputError(f"--count {count}: need {len(free)} (free parameters) <= count <= "
                         f"{touches.count} (candidates)")
    t0 = time.perf_counter()
    from planecal.cli.progress import progress

    with progress(None, "select", quiet=quiet, unit="round") as update:
        res = select(J, count, index=index, progress=update)
    dt = time.perf_counter() - t0
    ref = subset_index(J, np.argsort(rng.random((RANDOM_REFERENCE, touches.count)),
                                     axis=1)[:, :count], index)
    ind = indices(J[res.indices])
    lines += [
        f"selected {count} of {touches.count} candidates maximising {index} "
        f"({len(free)} free parameters) in {dt:.2f} s: greedy start {res.start_value:.4g}, "
        f"after {res.swaps} exchanges {res.value:.4g}",
        f"random choice of {count} ({RANDOM_REFERENCE} draws): median {np.median(ref):.4g}, "
        f"best {ref.max():.4g}; selected / median = {res.value / np.median(ref):.2f}",
        "selected set: " + ", ".join(f"{k}={v:.4g}" for k, v in ind.as_dict().items())
        + f", condition number {ind.condition_number:.2f}",
    ]
    return res.indices, lines


def run(args: argparse.Namespace) -> int:
    from planecal.core.limits import MAX_TOUCHES, int_option, seed_option

    top = int(MAX_TOUCHES.value)
    int_option(args.count, "--count", 1, top, MAX_TOUCHES)
    if args.generate is not None:
        int_option(args.generate, "--generate", 1, top, MAX_TOUCHES)
    seed_option(args.seed)
    inputs = [args.candidates, args.robot]
    check_outputs([("--out", args.out)], inputs)
    model = load_model(args.robot)
    rng = np.random.default_rng(args.seed)
    if args.candidates:
        touches = read_touches(args.candidates, model.n_joints)
        src = args.candidates
    else:
        touches = generate(model, args.generate, args.region_mm, args.tilt_max_deg, rng)
        src = f"{args.generate} generated poses (seed {args.seed})"
    sel, lines = choose(model, args.fix, touches, args.count, args.index, rng,
                        quiet=args.quiet)
    write_touches(args.out, touches.subset(sel), comments=(
        f"planecal select: {args.count} of {src}, robot {model.name}, index {args.index}",
        "joint readings q1..qn in degrees" + ("; x,y,z = probe tip point on the plane (mm)"
                                              if touches.points is not None else ""),
    ))
    if not args.quiet:
        print("\n".join(lines))
        print(f"wrote {args.out}")
    return 0
