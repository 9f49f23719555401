"""planecal paper: reproduce the seed paper's numbers in simulation and write a report."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from planecal.cli.common import check_dir_output
from planecal.cli.progress import progress
from planecal.core.limits import seed_option
from planecal.output.paper_report import HEADLINE, write_report
from planecal.studies.paper import RUNS, reproduce

HELP = ("reproduce the paper (Tables 1-4, Figures 1 and 3, sections 5.1-5.3) in simulation; "
        "writes DIR/index.md with PNGs")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quick", action="store_true",
                   help="2 runs and a reduced pose study (a few seconds, for CI)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()

    seed_option(args.seed)
    check_dir_output("--out", args.out)

    with progress(RUNS[args.quick] + 1, "paper", quiet=args.quiet, unit="step") as update:
        repro = reproduce(np.random.default_rng(args.seed), quick=args.quick, progress=update)
    index = write_report(repro, Path(args.out))
    if not args.quiet:
        print(f"planecal paper: {repro.runs} runs{' (quick)' if args.quick else ''}, "
              f"seed {args.seed}")
        qs = [repro.quantities[key] for key in HEADLINE]
        w = max(len(q.label) for q in qs)
        print(f"  {'':{w}}{'paper':>11}  planecal (mean ± spread over runs)")
        for q in qs:
            flag = "  differs" if q.differs else ""
            print(f"  {q.label:{w}}{q.paper:>11{q.fmt}}  {q.text()}{flag}")
        print(f"wrote {index} ({time.perf_counter() - t0:.1f} s)")
    return 0
