"""Refuse a degenerate or implausible calibration instead of returning it.

The plane constraint is homogeneous in the lengths: shrinking a sub-chain to a point, or
mirroring it, can fit every plane while the robot it describes is absurd. And a nominal model
that does not describe the data at all (a joint offset off by 90 deg, two planes' touches
without a ``plane`` column, readings in the wrong units) is "calibrated" into such a robot
with residuals of zero. These checks run in ``pipeline.calibrate``; each failure raises
``ImplausibleError`` (a ``PlanecalError``: one line, exit 2, nothing written) that names
the cause.

Stated bounds (physics, not tuning):

- ``NOMINAL_MISFIT_FRACTION``: before calibrating, the nominal tips of each plane's touches
  must lie within this fraction of the robot's size (the sum of its nominal link lengths)
  of a best-fit plane, RMS. A real robot's kinematic errors are millimetres: a 1 deg joint
  zero error moves a 1 m arm by 17 mm; 2% of a 2 m chain is 40 mm.
- ``LENGTH_CHANGE_FRACTION`` / ``LENGTH_CHANGE_MM``: no robot length of nominal size
  |L| >= ``COLLAPSE_MIN_MM`` may change sign (mirror) or shrink or grow by more than half
  (collapse, stretch). For a robot description (a real robot with machined links), no robot
  length may move by more than ``max(LENGTH_CHANGE_MM, LENGTH_CHANGE_FRACTION |L|)`` and no
  twist by more than ``TWIST_CHANGE_DEG``: machined links are accurate to a fraction of a
  millimetre, so a larger correction is the fit explaining something else with the geometry.
- ``RESIDUAL_LIMIT_MM``: after calibrating, the touches must lie within this RMS of their
  planes (20 times the paper's 0.25 mm probe noise; a real probe scatters by a fraction of a
  millimetre). A fit that still misses by more describes no robot that made these touches.
- The scale: the pairwise distances of the calibrated tips must match the nominal ones to
  ``SCALE_CHANGE_FRACTION`` (median ratio). All pairs of at most ``SCALE_SAMPLE_TOUCHES``
  touches are compared: every touch up to that count, above it that many touches drawn
  without replacement by a generator seeded ``SCALE_SAMPLE_SEED`` (the same touches for the
  same count, so the check is repeatable; ~2e6 pairs and ~32 MB at any size, where all pairs
  of 1e5 touches would need 75 GB).

Set-up parameters (frame -1, ``gamma1``, the planes' ``u, v, e``) are unknowns of the
set-up, not of the robot, and are not bounded.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model, parse_name
from planecal.core.planes import fit_plane_points
from planecal.core.problem import PlaneProblem, Touches
from planecal.errors import PlanecalError
from planecal.identification.crosscheck import pair_distances, pair_sample
from planecal.identification.priors import parameter_group

FloatArray = npt.NDArray[np.float64]

NOMINAL_MISFIT_FRACTION = 0.02
NOMINAL_MISFIT_MIN_MM = 5.0
COLLAPSE_MIN_MM = 10.0
LENGTH_CHANGE_MM = 5.0
LENGTH_CHANGE_FRACTION = 0.02
TWIST_CHANGE_DEG = 2.0
SCALE_CHANGE_FRACTION = 0.02
SCALE_SAMPLE_TOUCHES = 2000
SCALE_SAMPLE_SEED = 0
RESIDUAL_LIMIT_MM = 5.0


class ImplausibleError(PlanecalError):
    """The data or the fit describe no plausible robot; nothing is exported."""


def robot_size(model: Model) -> float:
    """Sum of the robot's nominal link lengths |d|, |a| of rows 1..n (mm)."""
    p = model.params[1:]
    return float(np.sum(np.abs(p[:, 1])) + np.sum(np.abs(p[:, 2])))


def plane_scatter(model: Model, theta: FloatArray, plane_index: npt.NDArray[np.intp]
                  ) -> dict[int, float]:
    """RMS distance (mm) of each plane's nominal tips from their own best-fit plane."""
    tips = tip_position(model.params, theta)
    out = {}
    for k in np.unique(plane_index):
        pts = tips[plane_index == k]
        if len(pts) >= 3:
            out[int(k)] = float(fit_plane_points(pts)[2])
    return out


def nominal_misfit_hint(problem: PlaneProblem, touches: Touches,
                        scatter: dict[int, float] | None = None) -> str | None:
    """The sentence that explains a refusal when the nominal model does not describe the
    touches (its tips on some plane lie more than ``NOMINAL_MISFIT_FRACTION`` of the robot's
    size from their own best-fit plane), or None when it does.

    Not a refusal by itself: errors far outside any tolerance (the paper's Table 3 PUMA over
    wide joint ranges, 31 mm RMS) are what NLS and ILM recover. The pipeline judges the fitted
    result (``check_fit``, ``check_calibrated``) and gives this as the likely cause.
    """
    size = robot_size(problem.model)
    bound = max(NOMINAL_MISFIT_MIN_MM, NOMINAL_MISFIT_FRACTION * size)
    if scatter is None:  # ``plane_scatter``, unless the caller has it (``Assembled.plane_fits``)
        scatter = plane_scatter(problem.model, problem.theta, problem.plane_index())
    labels = problem.labels
    worst = max(scatter, key=lambda k: scatter[k]) if scatter else None
    if worst is None or scatter[worst] <= bound:
        return None
    single = touches.plane is None or len(set(touches.plane)) == 1
    causes = ("a wrong joint offset or sign in the robot description (e.g. a theta_offset "
              "off by 90 deg), readings in other units or another joint order")
    if single:
        causes += ", or touches of several planes in one file without a 'plane' column"
    name = touches.source or "the touches"
    return (f"{name}: the nominal model does not describe these touches: on plane "
            f"'{labels[worst]}' its tip points lie {scatter[worst]:.1f} mm RMS from their own "
            f"best-fit plane, far above any probe noise (limit {bound:.1f} mm, "
            f"{NOMINAL_MISFIT_FRACTION:.0%} of the robot's {size:.0f} mm of links); likely "
            f"causes: {causes}")


def check_nominal(problem: PlaneProblem, touches: Touches) -> None:
    """Refuse data that the nominal model does not describe (``nominal_misfit_hint``).

    ``pipeline.calibrate`` no longer calls it before the fit (it refuses only what the fit
    cannot recover); kept for callers that want the pre-fit check.
    """
    hint = nominal_misfit_hint(problem, touches)
    if hint:
        raise ImplausibleError(hint)


def check_fit(rms_after: float, touches: Touches, hint: str | None = None,
              blame: str = "") -> None:
    """Refuse a fit that still misses the planes by more than ``RESIDUAL_LIMIT_MM`` RMS
    (``hint``: ``nominal_misfit_hint``, said first when there is one; ``blame``: the
    sentence naming the touch farthest from its plane, said last without a hint)."""
    if rms_after <= RESIDUAL_LIMIT_MM:
        return
    if hint:
        raise ImplausibleError(f"{hint}; the calibration still misses the planes by "
                               f"{rms_after:.1f} mm RMS (limit {RESIDUAL_LIMIT_MM:g} mm): no "
                               "plausible robot made these touches")
    single = touches.plane is None or len(set(touches.plane)) == 1
    raise ImplausibleError(
        f"{touches.source or 'the touches'}: the calibrated model still misses the planes by "
        f"{rms_after:.1f} mm RMS (limit {RESIDUAL_LIMIT_MM:g} mm): no plausible robot made "
        "these touches; likely causes: a wrong joint offset or sign in the robot description "
        "(e.g. a theta_offset off by 90 deg), readings in other units or another joint order"
        + (", or touches of several planes in one file without a 'plane' column"
           if single else "") + (f"; {blame}" if blame else ""))


def check_calibrated(nominal: Model, calibrated: Model, theta: FloatArray, *,
                     real_robot: bool, hint: str | None = None) -> None:
    """Refuse a calibrated model that collapsed, mirrored, stretched or moved implausibly.

    ``real_robot``: the robot came from a description (DH/URDF of a real robot): its lengths
    and twists are bounded by the machining bounds of the module docstring. The scale check
    compares the pairwise distances of the touches of ``crosscheck.pair_sample`` (memory
    and time bounded at any count).
    """
    problems: list[str] = []
    for nm in nominal.names:
        if parameter_group(nm, nominal) == "setup":
            continue
        kind, _ = parse_name(nm)
        v0 = float(nominal.params.flat[nominal.index(nm)])
        v1 = float(calibrated.params.flat[calibrated.index(nm)])
        if kind in ("d", "a"):
            if abs(v0) >= COLLAPSE_MIN_MM:
                if np.sign(v1) != np.sign(v0):
                    problems.append(f"{nm} changed sign ({v0:+.1f} -> {v1:+.1f} mm: the chain "
                                    "is mirrored)")
                    continue
                if abs(v1) < 0.5 * abs(v0):
                    problems.append(f"{nm} collapsed ({v0:+.1f} -> {v1:+.1f} mm)")
                    continue
                if abs(v1) > 1.5 * abs(v0):
                    problems.append(f"{nm} stretched ({v0:+.1f} -> {v1:+.1f} mm)")
                    continue
            limit = max(LENGTH_CHANGE_MM, LENGTH_CHANGE_FRACTION * abs(v0))
            if real_robot and abs(v1 - v0) > limit:
                problems.append(f"{nm} moved {v1 - v0:+.2f} mm (limit {limit:.1f} mm)")
        elif kind in ("alpha", "beta") and real_robot:
            dv = float(np.degrees(np.angle(np.exp(1j * (v1 - v0)))))
            if abs(dv) > TWIST_CHANGE_DEG:
                problems.append(f"{nm} moved {dv:+.2f} deg (limit {TWIST_CHANGE_DEG:g} deg)")
    sample = theta[pair_sample(len(theta), SCALE_SAMPLE_TOUCHES, SCALE_SAMPLE_SEED)]
    t0 = tip_position(nominal.params, sample)
    t1 = tip_position(calibrated.params, sample)
    d0, d1 = pair_distances(t0), pair_distances(t1)
    keep = d0 > 1.0
    if keep.any():
        ratio = float(np.median(d1[keep] / d0[keep]))
        if abs(ratio - 1) > SCALE_CHANGE_FRACTION:
            problems.append(f"the touch points' distances changed by {100 * (ratio - 1):+.1f}% "
                            f"(limit {SCALE_CHANGE_FRACTION:.0%}): the robot "
                            f"{'shrank' if ratio < 1 else 'grew'}")
    if problems:
        raise ImplausibleError(
            (f"{hint}; " if hint else "")
            + "the calibration is not a plausible robot, so nothing is written: "
            + "; ".join(problems[:4]) + ("; ..." if len(problems) > 4 else "")
            + ". Plane touches cannot see such changes (they fit every plane while the "
            "robot degenerates); check the nominal model, give a known length or plane "
            "separation, or use the default tolerance-prior calibration (option method=map)")
