"""The options of 'planecal demo': argparse and light constants only.

The run is ``planecal.cli.demo``, imported only when the command runs."""

from __future__ import annotations

import argparse

HELP = "simulate and calibrate the paper's PUMA 560 experiment (Table 1 + Table 3)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo_out", metavar="DIR",
                   help="output directory (default demo_out)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
