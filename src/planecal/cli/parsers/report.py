"""The options of 'planecal report': argparse and light constants only.

The run is ``planecal.cli.report``, imported only when the command runs."""

from __future__ import annotations

import argparse

HELP = "write the self-contained HTML report (and PNGs) of a calibration RESULT.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("result", metavar="RESULT.json", help="result of planecal calibrate --out")
    p.add_argument("--out", metavar="DIR",
                   help="directory for report.html and the PNGs (default: beside RESULT.json)")
    p.add_argument("--quiet", action="store_true")
