"""The options of 'planecal plan': argparse and light constants only.

The run is ``planecal.cli.plan``, imported only when the command runs."""

from __future__ import annotations

import argparse

from planecal.cli.parsers.select import add_common
from planecal.cli.parsers.touch_program import add_program_arguments

HELP = ("propose N touch poses on one or several planes (joint angles and probe tip points) "
        "chosen for observability on the nominal robot, clear of the robot's base and the "
        "planes; any robot")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    p.add_argument("--candidates", type=int, default=5000, metavar="M",
                   help="how many random reachable candidate poses to generate and choose "
                        "from (a count; default 5000)")
    p.add_argument("--out", required=True, metavar="PLAN.csv",
                   help="the plan: a touch CSV (pose, plane for a description, q1..qn in "
                        "degrees; identification model: x,y,z tip points in frame -1; "
                        "description: tip points in the base frame as '#' comment lines)")
    p.add_argument("--after", metavar="RESULT.json",
                   help="sequential design: choose the touches (on the planes given) that most "
                        "reduce what that calibration could not determine (its predicted "
                        "frame-free 3-D error), instead of an index on the nominal robot")
    add_program_arguments(p)  # --program, --program-out (issue 16.2)
