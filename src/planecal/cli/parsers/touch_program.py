"""The touch-programme options of plan (--program, --program-out): argparse only.

Their checks and the programme itself are ``planecal.cli.touch_program``."""

from __future__ import annotations

import argparse

from planecal.output.defaults import PROGRAM_FORMATS


def add_program_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--program", choices=PROGRAM_FORMATS,
                   help="also write the planned touches as a programme: urscript (Universal "
                        "Robots arms only: approach, guarded move, record, retract) or json "
                        "(joint targets and approach vectors for other controllers or "
                        "MoveIt); only touches whose programme keeps clear are planned")
    p.add_argument("--program-out", metavar="FILE", help="the programme file (with --program)")
