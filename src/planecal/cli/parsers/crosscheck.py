"""The options of 'planecal crosscheck': argparse and light constants only.

The run is ``planecal.cli.crosscheck``, imported only when the command runs."""

from __future__ import annotations

import argparse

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
