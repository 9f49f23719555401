"""The options of 'planecal select': argparse and light constants only.

The run is ``planecal.cli.select``, imported only when the command runs."""

from __future__ import annotations

import argparse

from planecal.design.defaults import (
    BODY_CLEARANCE_MM,
    DESCRIPTION_TILT_DEG,
    INDEX_CHOICES,
    PLANE_CLEARANCE_MM,
)

HELP = ("choose N touch poses out of candidates (a touch CSV, or generated) maximising an "
        "observability index: greedy D-optimal start + exchange; any robot")


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="built-in name (puma560, ur5, kuka_kr16, motoman_right, puma560_dh), "
                        "model YAML or robot description (DH/URDF YAML)")
    p.add_argument("--count", type=int, required=True, help="number of poses to choose")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]",
                   help="parameters held (default: chosen by auto-fix, e.g. the scale): an "
                        "identification model's names (a2=432.3), or for a robot description "
                        "an entry of your DH table, joint<k>.<column>[=VALUE] or "
                        "<joint name>.<column>, as planecal calibrate")
    p.add_argument("--index", choices=INDEX_CHOICES, default="O4",
                   help="index to maximise (default O4, the noise amplification index)")
    p.add_argument("--planes", metavar="PLANES.yaml",
                   help="robot description: the touch planes in the robot base frame, a YAML "
                        "list of {label, z: MM} or {label, point: [x,y,z] mm, normal: "
                        "[nx,ny,nz]}, optional region: [U, V] mm and center: [x,y,z] mm")
    p.add_argument("--plane", action="append", metavar="'LABEL: z = MM'",
                   help="robot description: one touch plane, 'LABEL: z = 150' or 'LABEL: "
                        "point X,Y,Z normal NX,NY,NZ' (mm); repeatable")
    p.add_argument("--region-mm", metavar="XMIN,XMAX,YMIN,YMAX",
                   help="identification model: plane region of generated candidates in frame "
                        "-1 (default -600,600,-500,500, the paper's); for a description give "
                        "region in the planes file")
    p.add_argument("--tilt-max-deg", type=float, metavar="DEG",
                   help="maximum probe tilt from the plane normal of generated poses (default "
                        f"60 for an identification model, {DESCRIPTION_TILT_DEG:g} for a "
                        "description)")
    p.add_argument("--clearance-mm", type=float, default=BODY_CLEARANCE_MM, metavar="MM",
                   help="generated touches: keep every probe tip point and its approach point "
                        "this far from the first joint axis, a cylinder about it holding the "
                        f"robot's base (mm; default {BODY_CLEARANCE_MM:g}; 0: no check)")
    p.add_argument("--plane-clearance-mm", type=float, default=PLANE_CLEARANCE_MM,
                   metavar="MM",
                   help="generated touches: keep the tip, its approach point, the arm's joint "
                        "origins and flange this far on the robot's side of every plane (mm; "
                        f"default {PLANE_CLEARANCE_MM:g})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--candidates", metavar="CANDIDATES.csv",
                   help="the candidates: a touch CSV (q1..qn in degrees, optional plane "
                        "column), e.g. recorded touches to thin out")
    g.add_argument("--generate", type=int, metavar="M",
                   help="the candidates: M random reachable poses generated on the nominal "
                        "robot (a description needs --planes/--plane)")
    p.add_argument("--out", required=True, metavar="SELECTED.csv",
                   help="the chosen touches (touch CSV)")
