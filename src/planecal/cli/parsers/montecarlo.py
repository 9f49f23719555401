"""The options of 'planecal montecarlo': argparse and light constants only.

The run is ``planecal.cli.montecarlo``, imported only when the command runs."""

from __future__ import annotations

import argparse

from planecal.data.defaults import ErrorStd
from planecal.design.defaults import DESCRIPTION_TILT_DEG, default_jobs

HELP = ("Monte Carlo of simulate -> calibrate: bias, std, coverage and chi-square per method; "
        "the paper's PUMA 560 or any robot description on its planes")

TRIALS = 200
DESCRIPTION_TRIALS = 50
"""Default trials of a robot description (each simulates a new true robot by numerical IK
and calibrates it with 'map': about 0.2-0.5 s a trial)."""
DESCRIPTION_TOUCHES = 30


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="puma560",
                   help="built-in name (default puma560, the paper's experiment; descriptions "
                        "ur5, kuka_kr16, motoman_right, puma560_dh), model YAML or robot "
                        "description (DH/URDF YAML, with --planes/--plane)")
    p.add_argument("--planes", metavar="PLANES.yaml",
                   help="robot description: the touch planes in the robot base frame (YAML "
                        "list, as for 'planecal plan')")
    p.add_argument("--plane", action="append", metavar="'LABEL: z = MM'",
                   help="robot description: one touch plane, 'LABEL: z = 150' or 'LABEL: "
                        "point X,Y,Z normal NX,NY,NZ' (mm); repeatable")
    p.add_argument("--touches", type=int, default=DESCRIPTION_TOUCHES, metavar="K",
                   help="robot description: planned touch poses per plane, drawn once "
                        f"(random reachable poses of the nominal robot; default "
                        f"{DESCRIPTION_TOUCHES})")
    p.add_argument("--error-scale", type=float, default=1.0, metavar="F",
                   help="robot description: the true robot of every trial is the description "
                        f"with random errors ({ErrorStd().describe()}, the 'map' prior's "
                        "tolerances) times F (default 1)")
    p.add_argument("--tilt-max-deg", type=float, default=DESCRIPTION_TILT_DEG, metavar="DEG",
                   help="robot description: largest probe tilt of the planned poses (default "
                        f"{DESCRIPTION_TILT_DEG:g})")
    p.add_argument("--trials", type=int, default=None,
                   help=f"number of trials (default {TRIALS}; {DESCRIPTION_TRIALS} for a "
                        "description, whose trials are slower)")
    p.add_argument("--jobs", type=int, default=default_jobs(),
                   help="worker processes (default: the CPU count)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the trials on a dask.distributed scheduler (pip install "
                        "'planecal[dask]'); same numbers as --jobs")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--plane-noise-mm", type=float, default=0.25, metavar="S",
                   help="simulated tip noise per axis, mm (default 0.25)")
    p.add_argument("--joint-noise-mrad", type=float, default=0.1, metavar="S",
                   help="simulated joint-reading noise, mrad (default 0.1)")
    p.add_argument("--methods", default=None,
                   help="comma-separated (default nls,ilm for an identification model; map "
                        "for a description, which also takes ilm, nls: 'map' estimates the "
                        "plane noise as 'planecal calibrate' does; 'ilm' and 'nls' are told "
                        "it and hold the scale by auto-fix)")
    p.add_argument("--out", "--json", dest="json", metavar="OUT.json",
                   help="write the summary as JSON (--json is an alias)")
    p.add_argument("--quiet", action="store_true")
