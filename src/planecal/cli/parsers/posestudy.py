"""The options of 'planecal posestudy': argparse and light constants only.

The run is ``planecal.cli.posestudy``, imported only when the command runs."""

from __future__ import annotations

import argparse

from planecal.design.defaults import DESCRIPTION_TILT_DEG

HELP = ("pose study (paper Figure 3): NAI of random subsets of random touch poses; PNG + CSV; "
        "any robot")
CANDIDATES = 5000
"""Default candidate count of an identification model (the paper's study)."""
DESCRIPTION_CANDIDATES = 1000
"""Default candidate count of a robot description (numerical IK per candidate: slower)."""
SIZES = "50,300,10"
DESCRIPTION_SIZES = "30,200,10"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="puma560",
                   help="built-in name (default puma560; descriptions ur5, kuka_kr16, "
                        "motoman_right, puma560_dh), model YAML or robot description (DH/URDF "
                        "YAML, with --planes/--plane)")
    p.add_argument("--errors", choices=("none", "table3"), default="none",
                   help="identification model: touching robot = nominal (default) or nominal "
                        "+ seed Table 3; a description touches with its nominal robot")
    p.add_argument("--planes", metavar="PLANES.yaml",
                   help="robot description: the touch planes in the robot base frame (YAML "
                        "list, as for 'planecal plan'); the candidates are spread over them")
    p.add_argument("--plane", action="append", metavar="'LABEL: z = MM'",
                   help="robot description: one touch plane, 'LABEL: z = 150' or 'LABEL: "
                        "point X,Y,Z normal NX,NY,NZ' (mm); repeatable")
    p.add_argument("--candidates", type=int, default=None, metavar="M",
                   help="how many random reachable touch poses to generate; the subsets are "
                        f"drawn from them (a count; default {CANDIDATES}, "
                        f"{DESCRIPTION_CANDIDATES} for a description, whose poses need "
                        "numerical IK)")
    p.add_argument("--sizes", default=None, metavar="MIN,MAX,STEP",
                   help=f"subset sizes (default {SIZES}; {DESCRIPTION_SIZES} for a "
                        "description)")
    p.add_argument("--draws", type=int, default=100,
                   help="random subsets per size (default 100)")
    p.add_argument("--grid-draws", type=int, default=10,
                   help="identification model: tilt draws per grid shape (default 10; a "
                        "description has no grid comparison)")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]", default=None,
                   help="parameters held (default a2; for a description: chosen by "
                        "auto-fix, e.g. the scale): identification names, e.g. a3, or for "
                        "a description an entry of your DH table, e.g. joint4.d=302.7, as "
                        "planecal calibrate")
    p.add_argument("--region-mm", metavar="XMIN,XMAX,YMIN,YMAX",
                   help="identification model: plane region in frame -1 (default "
                        "-600,600,-500,500); a description takes region from the planes file")
    p.add_argument("--tilt-max-deg", type=float,
                   help="largest probe tilt from the plane normal (default 60 for an "
                        f"identification model, {DESCRIPTION_TILT_DEG:g} for a description)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the draws on a dask.distributed scheduler (pip install "
                        "'planecal[dask]'); same numbers as --jobs")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--quiet", action="store_true")
