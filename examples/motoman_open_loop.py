"""Open-loop calibration of the Motoman from laser-tracker points, and the cross-check against
the plane calibration (seed paper section 5.1, on real data).

    cd /work/wt-ol && PYTHONPATH=src python examples/motoman_open_loop.py

Needs ../shared/data/motoman (see its README); skips with a message when it is absent.

1. NLS open-loop fit on 150 of the 212 cube points (seeded split), test on the other 62.
   The cube keeps the tool orientation fixed and the torso joint never moves, so some
   parameters cannot be determined; the script prints the identifiability message and holds
   them (reasons in ``HELD``).
2. The cross-check (all pairwise inter-point distances, frame-free) of the open-loop model
   against the nominal model and the default plane calibration, at the cube and the touch
   poses, and the paper's mixed parameter set.
3. Leica 3-D RMS on the 62 held-out cube points (frame and reflector fitted) for the nominal,
   the plane-calibrated and the open-loop model.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from planecal.core.problem import PointProblem
from planecal.data.io import load_robot, read_touch_files, read_touches
from planecal.errors import IdentifiabilityError
from planecal.identification.accuracy import accuracy, flange_poses
from planecal.identification.crosscheck import crosscheck, internal_names
from planecal.identification.pipeline import CalibrationOptions, calibrate
from planecal.identification.points import identify_points

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motoman"
TOUCH_FILES = [f"{p}_{k}_run1.csv" for p in ("wall", "table_high", "table_low")
               for k in ("grid", "spin")]
SEED, N_CAL = 0, 150
POINT_SIGMA_MM = 0.02  # a repeated pose scatters ~0.02 mm (tracker 0.001-0.06 mm)
SCALE_CANDIDATES = ("a2", "a3", "a4", "d4", "d5")  # the robot's link lengths (mm)

# Held at their nominal values, and why.
HELD = {
    # the torso joint (q1) never moves: rows 0-1 are one constant transform, and axis 2 (S)
    # is the first moving axis, so rotation about it and translation along it are part of
    # the unknown tracker frame (as gamma1, d1 are for a moving axis 1)
    "a1": "torso frozen", "alpha1": "torso frozen", "gamma2": "torso frozen",
    "d2": "torso frozen",
    # fixed tool orientation (spread 0.17 deg): the reflector offset on the last link is a
    # constant translation, absorbed by the tracker frame; the model point stays the ball
    # centre (on the T axis)
    "gamma7": "marker", "d7": "marker", "a7": "marker",
    # for a point on the T axis alpha6 only moves it along z5, as d6 does; and with the T axis
    # fixed in space an error of the B offset gamma6 moves it along x6 by d7 * gamma6, as a6
    # does (left free: std 85 deg, 830 mm)
    "alpha6": "point on the T axis", "a6": "fixed tool orientation",
}


def main() -> None:
    if not DATA.is_dir():
        print(f"skipped: the Motoman data is not at {DATA}")
        return
    desc = load_robot("motoman_right")
    touches, _ = read_touch_files([str(DATA / f) for f in TOUCH_FILES], desc.n_joints)
    cube = read_touches(DATA / "leica" / "cube_6x6x6_leica.csv", desc.n_joints)
    assert cube.points is not None
    order = np.random.default_rng(SEED).permutation(cube.count)
    cal, test = np.sort(order[:N_CAL]), np.sort(order[N_CAL:])

    # the default plane calibration (MAP, tolerance prior) and its identification rows
    plane = calibrate(desc, touches, CalibrationOptions(auto_fix=True))
    assert plane.assembled is not None
    nominal = plane.assembled.conversion.model  # same rows as the plane model

    rot = flange_poses(desc, cube.theta)[:, :3, :3]
    spread = np.degrees(np.arccos(np.clip((np.einsum("ij,mij->m", rot[0], rot) - 1) / 2,
                                          -1.0, 1.0)))
    print(f"cube: {cube.count} points, tool orientation spread {spread.max():.3f} deg "
          f"(max from pose 1); calibration {cal.size}, test {test.size} (seed {SEED})")

    def problem(fixed: tuple[str, ...]) -> PointProblem:
        return PointProblem(nominal, cube.theta[cal], cube.points[cal], fixed=fixed,
                            point_sigma=POINT_SIGMA_MM, test_theta=cube.theta[test],
                            test_points=cube.points[test])

    try:
        identify_points(problem(()))
    except IdentifiabilityError as err:
        print(f"\nall {len(problem(()).free)} point-model parameters free:")
        print(textwrap.fill(str(err), 100, initial_indent="  ", subsequent_indent="  "))
    print("held: " + ", ".join(f"{k} ({v})" for k, v in HELD.items()))
    ol = identify_points(problem(tuple(HELD)))
    N = len(ol.free)
    print(f"\n1. open-loop NLS, {N} free parameters: RMS calibration {ol.rms_after:.4f} mm "
          f"(before {ol.rms_before:.4f}), test {ol.rms_test:.4f} mm (before "
          f"{ol.rms_test_before:.4f}; the test points reuse the fitted tracker frame)")
    print(f"   chi2 {ol.chi2:.0f} with sigma {POINT_SIGMA_MM} mm per axis, expected 3P - N = "
          f"{ol.dof}; sigma for chi2 = 3P - N: "
          f"{POINT_SIGMA_MM * np.sqrt(ol.chi2 / ol.dof):.3f} mm; condition number "
          f"{ol.condition_number:.0f}")
    print("   std of the candidate scale lengths (scaled to chi2 = 3P - N): " + ", ".join(
        f"{c} {ol.std[c]:.3f} mm" for c in SCALE_CANDIDATES))
    best = min(SCALE_CANDIDATES, key=ol.std.__getitem__)
    print(f"   -> the paper would fix {best} = {ol.values[best]:.3f} mm (nominal "
          f"{nominal.value(best):.1f}, plane model {plane.model.value(best):.3f})")
    marker = accuracy(desc, cube.theta[cal], cube.points[cal]).fit
    print("   reflector fitted with the nominal model from the 0.17 deg spread alone: "
          f"{np.linalg.norm(marker.marker):.0f} mm from the ball centre, std "
          + "/".join(f"{v:.0f}" for v in marker.marker_std) + " mm: not determined")

    # 2. cross-check by inter-point distances (the open-loop tip is the nominal ball centre)
    print("\n2. cross-check, inter-distance RMS (max) mm:")
    frozen = {"a1", "alpha1", "gamma2", "d2"}  # base-like with the torso frozen: not internal
    mixed = plane.model.with_values(
        {nm: ol.model.value(nm) for nm in internal_names(plane.model) if nm not in frozen},
        name="mixed: open-loop internal, plane base and probe")
    pairs = [("open-loop vs nominal", ol.model, nominal),
             ("open-loop vs plane calibration", ol.model, plane.model),
             ("nominal vs plane calibration", nominal, plane.model),
             ("mixed set vs plane calibration", mixed, plane.model)]
    where = (("cube cal", cube.theta[cal]), ("cube test", cube.theta[test]),
             ("touches", touches.theta))
    print(f"   {'':32s}" + "".join(f"{w + f' ({len(t)})':>16s}" for w, t in where))
    for label, a, b in pairs:
        print(f"   {label:32s}" + "".join(
            f"{(x := crosscheck(a, b, t)).rms_mm:9.3f} ({x.max_mm:4.2f})" for _, t in where))

    # 3. Leica 3-D RMS on the held-out cube points (tracker frame and reflector fitted)
    print(f"\n3. Leica 3-D RMS on the {test.size} held-out cube points:")
    for label, robot in (("nominal", desc), ("default plane calibration", plane.model),
                         ("open-loop model (floor)", ol.model)):
        acc = accuracy(robot, cube.theta[test], cube.points[test])
        print(f"   {label:26s} {acc.rms_mm:.4f} mm (max {acc.max_mm:.3f}, inter-distance "
              f"RMS {acc.interdistance_rms_mm:.4f})")
    print(f"   open-loop, its own frame from the calibration points: {ol.rms_test:.4f} mm")
    grid = [read_touches(DATA / "leica" / f"{p}_grid_run{k}_leica.csv", desc.n_joints)
            for p in ("table_high", "wall") for k in (1, 2)]
    theta = np.vstack([g.theta for g in grid])
    pts = np.vstack([g.points for g in grid if g.points is not None])
    print(f"   outside the cube, the {len(theta)} table_high + wall grid points: " + "; ".join(
        f"{label} {accuracy(robot, theta, pts).rms_mm:.4f} mm" for label, robot in
        (("nominal", desc), ("plane", plane.model), ("open-loop", ol.model))))


if __name__ == "__main__":
    main()
