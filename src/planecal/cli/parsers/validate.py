"""The options of 'planecal validate': argparse and light constants only.

The run is ``planecal.cli.validate``, imported only when the command runs."""

from __future__ import annotations

import argparse

HELP = ("cross-validate a calibration: leave one plane out, and run against run; held-out "
        "RMS of the nominal and the calibrated model")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="built-in name, model YAML or robot description (DH/URDF YAML)")
    p.add_argument("--run", action="append", metavar="NAME=FILE[,FILE...]", required=True,
                   help="a run: its touch files (repeat for several runs)")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]")
    p.add_argument("--auto-fix", action="store_true",
                   help="fix what the touches cannot determine (as planecal calibrate)")
    p.add_argument("--reference-plane", metavar="LABEL")
    p.add_argument("--parallel", metavar="LABEL[,LABEL...]",
                   help="planes known to be parallel to the reference plane")
    p.add_argument("--separation", action="append", metavar="LABEL=MM",
                   help="known offset of a parallel plane from the reference plane (mm, "
                        "towards the robot positive), as planecal calibrate; repeatable")
    p.add_argument("--out", "--json", dest="json", metavar="OUT.json",
                   help="write the splits as JSON (--json is an alias)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
