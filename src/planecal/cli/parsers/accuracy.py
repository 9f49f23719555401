"""The options of 'planecal accuracy': argparse and light constants only.

The run is ``planecal.cli.accuracy``, imported only when the command runs."""

from __future__ import annotations

import argparse

HELP = ("3-D accuracy of robot models against external points (q1..qn,x,y,z): fits the "
        "instrument frame and the marker on the last link, then reports the 3-D and "
        "inter-distance RMS (the paper's Table 2 protocol)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="the nominal robot: built-in name or robot description YAML")
    p.add_argument("--model", action="append", metavar="ROBOT.yaml",
                   help="a calibrated robot description (e.g. calibrate --export); repeat")
    p.add_argument("--points", required=True, metavar="POINTS.csv",
                   help="q1..qn (deg) and x,y,z (mm, the instrument's frame); comma-separate "
                        "several files")
    p.add_argument("--out", "--json", dest="out", metavar="OUT.json",
                   help="write every score and the per-point residuals (mm)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
