"""The options of 'planecal simulate': argparse and light constants only.

The run is ``planecal.cli.simulate``, imported only when the command runs."""

from __future__ import annotations

import argparse

from planecal.data.defaults import ErrorStd
from planecal.design.defaults import DESCRIPTION_TILT_DEG

HELP = ("simulate plane touches (joint readings) of a true robot, any robot: an "
        "identification model or a description touching planes given in its base frame")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="the nominal robot: built-in name (puma560, ur5, kuka_kr16, "
                        "motoman_right, puma560_dh), model YAML or robot description "
                        "(DH/URDF YAML)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--true", metavar="TRUE.yaml",
                   help="the true robot, a file of the same kind as --robot (default: "
                        "--robot with --errors)")
    g.add_argument("--errors", metavar="table3|none|random|random:STD_MM,STD_DEG",
                   help="true robot = nominal + these errors (default: table3, the seed "
                        "paper's, for an identification model; random for a description: "
                        f"{ErrorStd().describe()}, times --error-scale). random:STD_MM,STD_DEG "
                        "gives the stds of every length and angle")
    p.add_argument("--error-scale", type=float, default=1.0, metavar="F",
                   help="description, --errors random: multiply the stated stds (default 1)")
    p.add_argument("--planes", metavar="PLANES.yaml",
                   help="description: the touch planes in the robot base frame, a YAML list "
                        "of {label, z: MM} or {label, point: [x,y,z] mm, normal: [nx,ny,nz]}, "
                        "optional region: [U, V] mm and center: [x,y,z] mm (default: what "
                        "the robot reaches)")
    p.add_argument("--plane", action="append", metavar="'LABEL: z = MM'",
                   help="description: one touch plane, 'LABEL: z = 150' or 'LABEL: point "
                        "X,Y,Z normal NX,NY,NZ' (mm); repeatable")
    p.add_argument("--grid", metavar="RxC",
                   help="grid touches over the region, per plane (default 8x12 for an "
                        "identification model, none for a description)")
    p.add_argument("--random", type=int, metavar="K",
                   help="touches at uniform random points of the region, per plane, added to "
                        "the grid (default 24)")
    p.add_argument("--region-mm", metavar="XMIN,XMAX,YMIN,YMAX",
                   help="identification model: plane region in frame -1 (default "
                        "-600,600,-500,500); a description takes region from the planes file")
    p.add_argument("--tilt-max-deg", type=float, metavar="DEG",
                   help="maximum probe tilt from the plane normal (default 60 for an "
                        f"identification model, {DESCRIPTION_TILT_DEG:g} for a description)")
    p.add_argument("--plane-noise-mm", type=float, default=0.25, metavar="S",
                   help="tip noise std per axis, added to every touch (mm; default 0.25; 0 "
                        "for none)")
    p.add_argument("--joint-noise-mrad", default="0.1", metavar="S",
                   help="joint-reading noise std, one value or one per joint, added to every "
                        "reading (mrad; default 0.1; 0 for none)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--out", required=True, metavar="TOUCHES.csv",
                   help="the simulated touches (touch CSV, readings in degrees)")
    p.add_argument("--true-out", metavar="TRUE.yaml",
                   help="also write the true robot (a description: DH YAML, or .urdf)")
    p.add_argument("--measure", choices=("plane", "points"), default="plane",
                   help="plane touches (default) or 3-D marker points x,y,z in a random "
                        "instrument frame (open-loop calibration; identification model only)")
    p.add_argument("--points", type=int, default=60, metavar="K",
                   help="--measure points: poses spread through the workspace (default 60)")
    p.add_argument("--poses", metavar="POSES.csv",
                   help="poses to simulate instead of generated ones: with --measure points "
                        "the true joint readings q1..qn (deg); for a description the output "
                        "of 'planecal plan' (planned readings and plane column), which the true "
                        "robot is taught to touch")
    p.add_argument("--point-noise-mm", default="0.1", metavar="S",
                   help="--measure points: instrument noise per axis, S or SX,SY,SZ (mm; "
                        "default 0.1)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
