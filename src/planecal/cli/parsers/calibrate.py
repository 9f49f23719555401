"""The options of 'planecal calibrate': argparse and light constants only.

The run is ``planecal.cli.calibrate``, imported only when the command runs."""

from __future__ import annotations

import argparse

from planecal.identification.defaults import (
    DEFAULT_THRESHOLD,
    LOSSES,
    MODES,
    PIPELINE_METHODS,
    PROBE_REPEATABILITY_MM,
)
from planecal.output.defaults import EXPORT_FORMATS, PER_TOUCH_LIST_MAX

HELP = "calibrate a robot from plane touches (NLS or the Implicit Loop Method)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True,
                   help="built-in name (puma560, ur5, kuka_kr16, motoman_right, puma560_dh), a "
                        "robot description (DH table or URDF, YAML) or an identification model "
                        "YAML")
    p.add_argument("--data", required=True, action="append",
                   help="touch CSV (q1..qn in degrees; optional plane column); repeat or "
                        "comma-separate for several files")
    p.add_argument("--fix", action="append", metavar="NAME[=VALUE]",
                   help="hold parameters (comma-separated; value in mm or deg). An "
                        "identification model: by name, e.g. a2=432.3. A robot description: "
                        "an entry of your DH table, joint<k>.<column>[=VALUE] with k 1-based "
                        "as in the table and column theta_offset, d, a or alpha, or "
                        "<joint name>.<column> when the joints are named, e.g. "
                        "joint4.d=302.7 or U.d=302.7 (the value is set in the description and "
                        "the identification parameter it is, is held); identification-model "
                        "names without a value also work")
    p.add_argument("--method", choices=PIPELINE_METHODS, default="auto",
                   help="auto (default): map for a robot description (a real robot), nls for "
                        "an identification model; nls: least squares on the plane distances; "
                        "ilm: the Implicit Loop Method; map: ILM with the manufacturing-"
                        "tolerance prior (joint zeros 3 mrad, lengths 0.1 mm, twists 0.1 mrad, "
                        "probe 1 mm, set-up free), plane noise estimated unless given")
    p.add_argument("--plane-noise-mm", type=float, metavar="S",
                   help="plane/probe noise sigma (mm): chi-square for NLS, required for ILM")
    p.add_argument("--point-noise-mm", metavar="S",
                   help="instrument noise sigma (mm), one value or x,y,z, for data with x,y,z "
                        "columns (the point model): chi-square for NLS, required for ILM")
    p.add_argument("--joint-noise-mrad", metavar="S",
                   help="ILM joint reading sigma (mrad), one value or one per joint")
    p.add_argument("--prior-std", metavar="LEN_MM,ANGLE_MRAD[,NAME=V...]",
                   help="ILM prior std (default: the manufacturing tolerances for a robot "
                        "description, as map; 2,2 for an identification model); 'inf' = no "
                        "prior; per-parameter overrides")
    p.add_argument("--probe-repeatability-mm", type=float, metavar="MM",
                   help="repeatability of one touch, probe and robot together (default "
                        f"{PROBE_REPEATABILITY_MM:g} mm): the misfit beyond it (or beyond a "
                        "given --plane-noise-mm) is reported as unmodelled error")
    p.add_argument("--no-weighting", action="store_true",
                   help="keep the touches at full weight: skip the prior-data conflict "
                        "weighting of a tolerance-prior fit (map; ILM of a robot description)")
    p.add_argument("--start", metavar="MODEL",
                   help="ILM prior mean phi_bar (default: the --robot model)")
    p.add_argument("--test", metavar="TEST.csv", help="independent test touches")
    p.add_argument("--out", metavar="RESULT.json")
    p.add_argument("--model-out", metavar="CALIBRATED.yaml")
    p.add_argument("--residuals-out", metavar="TOUCHES.csv|TOUCHES.npy",
                   help="write every touch's residuals (before, after, normalised; plane, "
                        "file line, kept; corrected joints for ILM) as CSV or, for a .npy "
                        "name, a numpy structured array. RESULT.json lists them for up to "
                        f"{PER_TOUCH_LIST_MAX:,} touches and summarises them above")
    p.add_argument("--max-iter", type=int, default=50)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--auto-fix", action="store_true",
                   help="also fix the minimal set of parameters the touches cannot determine "
                        "(rule: observability.auto_fix); prints what was fixed and why")
    p.add_argument("--report", metavar="DIR",
                   help="write DIR/report.html (self-contained) and the figure PNGs")
    p.add_argument("--points", action="append", metavar="POINTS.csv",
                   help="external 3-D points (q1..qn in deg and x,y,z in mm in an "
                        "instrument's frame, as planecal accuracy reads them; repeat or "
                        "comma-separate): the nominal and the calibrated robot are scored "
                        "against them (RESULT.json accuracy, the report's measured accuracy); "
                        "they are never used by the calibration")
    p.add_argument("--outliers", choices=MODES,
                   help="robust first pass: 'report' lists outlying touches, 'remove' also "
                        "refits without them (they are listed in the result and report)")
    p.add_argument("--outlier-threshold", type=float, metavar="Z",
                   help=f"|normalised residual| limit (default {DEFAULT_THRESHOLD:g})")
    p.add_argument("--outlier-loss", choices=LOSSES, help="robust loss (default cauchy)")
    p.add_argument("--reference-plane", metavar="LABEL",
                   help="the plane that carries frame -1 (default: the first in the data)")
    p.add_argument("--parallel", metavar="LABEL[,LABEL...]",
                   help="planes known to be parallel to the reference plane")
    p.add_argument("--separation", action="append", metavar="LABEL=MM",
                   help="known offset of a parallel plane from the reference plane (mm, "
                        "towards the robot positive): gives the scale, no length needs fixing")
    p.add_argument("--export", metavar="OUT.yaml|OUT.urdf",
                   help="write the calibrated robot back as a DH table (its own convention) or "
                        "URDF, in the robot's base frame (robot descriptions only); for a robot "
                        "read from a URDF, OUT.urdf is that URDF with only the chain's joint "
                        "origins corrected")
    p.add_argument("--write-unfit", action="store_true",
                   help="write --model-out and --export even when the fit did not fit "
                        "(not converged, or chi-square more than 3x above its 99%% region) "
                        "or the trust checks refused it (fragile)")
    p.add_argument("--export-format", choices=EXPORT_FORMATS,
                   help="format of --export (default: from the file name: .urdf -> urdf, "
                        "else dh). dh: your DH table's convention, beta only on the rows that "
                        "need it; standard_dh, modified_dh; dh_common_normal: plain DH without "
                        "beta (exact, large d on nearly parallel axes); urdf; urdf_calibration: "
                        "URDF with the joint offsets in <calibration rising=...> tags; ur: the "
                        "Universal Robots kinematics YAML (needs --ur-hash)")
    p.add_argument("--ur-hash", metavar="HASH",
                   help="the robot's own kinematics hash (calib_...), written into the UR "
                        "kinematics YAML (--export-format ur); it must match the robot's, "
                        "see the README")
    p.add_argument("--internal", action="store_true",
                   help="also print the identification model's own parameters (frame -1 on "
                        "the plane), besides your DH table")
    p.add_argument("--no-guard", action="store_true",
                   help="skip the 5-fold cross-validation against the nominal model")
