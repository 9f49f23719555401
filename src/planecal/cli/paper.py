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
