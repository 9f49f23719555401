"""The options of 'planecal observability': argparse and light constants only.

The run is ``planecal.cli.observability``, imported only when the command runs."""

from __future__ import annotations

import argparse

HELP = ("observability indices, singular values, weakest directions, identifiability and "
        "predicted parameter std of a touch set, at the nominal model")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="built-in name (puma560), model YAML or robot description")
    p.add_argument("--data", required=True,
                   help="touch CSV (q1..qn in degrees, optional plane column); comma-separate "
                        "several files")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]",
                   help="hold parameters (comma-separated; value in mm or deg): an "
                        "identification model's names, e.g. a2, or for a robot description "
                        "an entry of your DH table, e.g. joint4.d=302.7, as planecal "
                        "calibrate")
    p.add_argument("--internal", action="store_true",
                   help="a robot description: name the identification model's own "
                        "parameters (default: your DH table's entries and the set-up)")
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
