"""The options of 'planecal paper': argparse and light constants only.

The run is ``planecal.cli.paper``, imported only when the command runs."""

from __future__ import annotations

import argparse

HELP = ("reproduce the paper (Tables 1-4, Figures 1 and 3, sections 5.1-5.3) in simulation; "
        "writes DIR/index.md with PNGs")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quick", action="store_true",
                   help="2 runs and a reduced pose study (a few seconds, for CI)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
