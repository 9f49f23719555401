"""The default calibration on thinner data, judged against the laser tracker (issue 21).

`python examples/motoman_trust.py [--method map|ilm]` (needs ../shared/data/motoman). For each
subset of the run-1 touches (all six files, each plane left out, grid files only, spin files
only, five random halves), it runs the default calibration (`calibrate --robot motoman_right
--auto-fix`, reference plane the wall when it is in the data) and prints: the decision, the
Leica 3-D RMS on the 98 visible grid points and the 212 cube points (nominal 0.619 / 0.246
mm), the predicted frame-free 3-D error and its ratio to the visible RMS, the touches' weight
(k: they count as m / k^2 independent touches) and the CPU time. The tracker points are read
only here, to score; the calibration never sees them.

A random half is `numpy.random.default_rng(seed).permutation(351)[:175]` of the six files
in the order wall grid, wall spin, table_high grid, table_high spin, table_low grid,
table_low spin.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from planecal.data.io import load_robot, merge_touches, read_touches
from planecal.errors import PlanecalError
from planecal.identification.accuracy import accuracy
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.robot.export import to_description

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motoman"
PLANES = ("wall", "table_high", "table_low")


def _touches(planes, kinds):
    return merge_touches([read_touches(DATA / f"{p}_{k}_run1.csv", 7)
                          for p in planes for k in kinds])


def _leica(names):
    ts = [read_touches(DATA / "leica" / n, 7) for n in names]
    return np.vstack([t.theta for t in ts]), np.vstack([t.points for t in ts])


def cases() -> dict:
    full = _touches(PLANES, ("grid", "spin"))
    out = {"all six files": full}
    for p in PLANES:
        out[f"{p} left out"] = _touches([q for q in PLANES if q != p], ("grid", "spin"))
    out["grid files only"] = _touches(PLANES, ("grid",))
    out["spin files only"] = _touches(PLANES, ("spin",))
    for s in range(5):
        idx = np.sort(np.random.default_rng(s).permutation(full.count)[: full.count // 2])
        out[f"random half, seed {s}"] = full.subset(idx)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", choices=("map", "ilm"), default="map",
                    help="map (the default) or ilm with --plane-noise-mm 0.48 and its "
                         "documented defaults")
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"skipped: the Motoman data is not at {DATA}")
        return
    desc = load_robot("motoman_right")
    vis = _leica([f"{p}_grid_run{k}_leica.csv" for p in ("table_high", "wall") for k in (1, 2)])
    cube = _leica(["cube_6x6x6_leica.csv"])
    print(f"nominal: visible {accuracy(desc, *vis).rms_mm:.3f} mm, cube "
          f"{accuracy(desc, *cube).rms_mm:.3f} mm")
    print(f"{'case':22} {'decision':11} {'visible':>8} {'cube':>6} {'frame-free':>10} "
          f"{'ratio':>6} {'k':>5} {'cpu s':>6}")
    for name, t in cases().items():
        opts = CalibrationOptions(method=args.method, auto_fix=True,
                                  reference="wall" if "wall" in set(t.plane) else None,
                                  plane_sigma=0.48 if args.method == "ilm" else None)
        t0 = time.process_time()
        try:
            run = calibrate(desc, t, opts)
        except PlanecalError as err:
            print(f"{name:22} refused: {err}")
            continue
        cpu = time.process_time() - t0
        model = to_description(run.assembled.conversion, run.model, "general")
        v, c = accuracy(model, *vis).rms_mm, accuracy(model, *cube).rms_mm
        ff = run.predicted_tip_std["frame_free"]["mean"]
        k = run.weighting.factor if run.weighting is not None else 1.0
        print(f"{name:22} {run.decision:11} {v:8.3f} {c:6.3f} {ff:10.3f} {ff / v:6.2f} "
              f"{k:5.2f} {cpu:6.2f}")


if __name__ == "__main__":
    main()
