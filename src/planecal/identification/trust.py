"""Whether a calibration knows when it is wrong: the checks that need no ground truth.

Plane touches say little about the geometry between planes, and a better fit is not a better
robot. What the touches themselves can tell is collected here, as data
(``identification.pipeline`` runs it and decides; the CLI prints):

- ``noise_check``: the misfit against what the probe and the robot can produce. With the
  plane noise estimated, chi-square equals its expectation by construction and tests
  nothing; the misfit beyond the touch repeatability (``PROBE_REPEATABILITY_MM``, or the
  noise the user gave) is unmodelled error, in mm. Above ``GROSS_UNMODELLED_MM`` it is a
  set-up error, not a robot's.
- the prior-data conflict and the touches' weight (``identification.conflict``);
- the predicted frame-free 3-D error (``uncertainty.frame_free_tip_std``);
- ``touched_span``: the joint readings the touches covered: a calibration is claimed only
  inside it.

Units: mm and rad (``touched_span`` in deg: it goes to files).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.identification.conflict import Weighting
from planecal.identification.identify import Calibration

FloatArray = npt.NDArray[np.float64]

GROSS_UNMODELLED_MM = 1.0
"""Unmodelled error (RMS along the plane normals, mm) above which the misfit is not a
robot's: an industrial arm in working order, touched with a rigid probe, leaves a few tenths
of a millimetre that no kinematic parameter explains (compliance, gear errors, the probe's
shape: the paper's PUMA 0.25 mm, the Motoman 0.48 mm). More is a set-up error: a wrong
separation or held length, a bad touch, a plane that is not flat, a loose probe."""
NEAR_DEG = 20.0
"""Joint-space distance (deg, Euclidean over the readings) within which two touches of one
plane count as neighbours for the split of the unmodelled error: a robot's non-kinematic
error (compliance, gear errors) changes over tens of degrees of joint motion, so touches this
close share it; what differs between them belongs to the surfaces and the contact."""
NEAR_MIN_PAIRS = 20
"""Fewest neighbour pairs for the split; with fewer, all of the unmodelled error is counted
as the robot's (the conservative side)."""
SPLIT_MAX_TOUCHES = 2000
"""Most touches the split looks at (evenly spaced in the data's order beyond that)."""
PAIR_BLOCK = 128
"""Rows per block of ``near_pairs`` (a block's differences: 128 x 2000 x 6 floats, 12 MB)."""
GROSS_CAUSES = ("a wrong --separation or held length (--fix), a bad touch (try --outliers "
                "remove), a plane that is not flat or moved during the run, a loose probe, or "
                "touches of two planes under one label")


@dataclass(frozen=True)
class UnmodelledSplit:
    """The unmodelled error split by how it varies with the pose (mm, RMS along the normals).

    robot_mm : the part shared by neighbouring poses (``NEAR_DEG``), which is what a robot's
    own non-kinematic error does and what an external instrument sees; surface_mm : the part
    that differs between neighbours (plane flatness, surface roughness, the contact and the
    probe's shape), which an instrument on the robot does not see; correlation : the residual
    correlation of neighbour pairs (None when there were fewer than ``NEAR_MIN_PAIRS``: then
    robot_mm is all of it); pairs : how many neighbour pairs were used.
    """

    robot_mm: float
    surface_mm: float
    correlation: float | None
    pairs: int

    def as_dict(self) -> dict:
        return {"robot_mm": self.robot_mm, "surface_mm": self.surface_mm,
                "neighbour_correlation": self.correlation, "neighbour_pairs": self.pairs,
                "neighbour_deg": NEAR_DEG}


@dataclass(frozen=True)
class NoiseCheck:
    """The misfit against the touch repeatability (mm).

    plane_sigma_mm : the noise the fit used behind the touches' information (after any
    weighting); misfit_mm : the plane noise the touches show (estimated: chi-square equal to
    its expectation; else sqrt(RSS / dof)); estimated : whether the fit estimated it;
    robust_misfit_mm : 1.4826 times the median absolute residual (what most touches show:
    a few bad touches do not move it); reference_mm : what the misfit is compared with (the
    given plane noise, else the repeatability); probe_repeatability_mm; unmodelled_mm =
    sqrt(misfit^2 - reference^2) (0 when below); gross : the robust misfit's unmodelled part
    above ``GROSS_UNMODELLED_MM`` (a few far-off touches are outliers, reported as such; a
    misfit that most touches share is gross).
    """

    plane_sigma_mm: float
    misfit_mm: float
    robust_misfit_mm: float
    estimated: bool
    reference_mm: float
    probe_repeatability_mm: float
    unmodelled_mm: float
    gross: bool
    split: UnmodelledSplit | None = None

    def as_dict(self) -> dict:
        return {"plane_sigma_mm": self.plane_sigma_mm, "misfit_mm": self.misfit_mm,
                "robust_misfit_mm": self.robust_misfit_mm, "estimated": self.estimated,
                "reference_mm": self.reference_mm,
                "probe_repeatability_mm": self.probe_repeatability_mm,
                "unmodelled_mm": self.unmodelled_mm, "gross": self.gross,
                "gross_limit_mm": GROSS_UNMODELLED_MM,
                "unmodelled_split": None if self.split is None else self.split.as_dict()}

    def text(self) -> str:
        how = ("estimated from the touches" if self.estimated else "given")
        line = (f"touch misfit {self.misfit_mm:.3g} mm ({how}) against a repeatability of "
                f"{self.reference_mm:.3g} mm: unmodelled error {self.unmodelled_mm:.3g} mm "
                "RMS along the plane normals")
        if self.split is not None and self.split.correlation is not None:
            line += (f" (shared by neighbouring poses, the robot's: {self.split.robot_mm:.3g} "
                     f"mm; differing between them, the surfaces' and the contact's: "
                     f"{self.split.surface_mm:.3g} mm)")
        if self.gross:
            line += (f", far above what a robot in working order leaves "
                     f"({GROSS_UNMODELLED_MM:g} mm); likely causes: {GROSS_CAUSES}")
        return line


def noise_check(cal: Calibration, *, given_sigma: float | None, estimated_sigma: float | None,
                probe_repeatability: float) -> NoiseCheck:
    """``NoiseCheck`` of a plane calibration.

    ``given_sigma``: the plane noise the user gave (mm) or None; ``estimated_sigma``: the
    fit's estimate (the tolerance-prior fit's variance-component iteration) or None.
    """
    rss = float(np.sum(cal.residuals_after**2))
    misfit = estimated_sigma if estimated_sigma is not None else \
        math.sqrt(rss / max(cal.dof, 1))
    reference = given_sigma if given_sigma is not None else probe_repeatability
    unmod = math.sqrt(max(misfit**2 - reference**2, 0.0))
    robust = 1.4826 * float(np.median(np.abs(cal.residuals_after))) \
        if cal.residuals_after.size else 0.0
    robust_unmod = math.sqrt(max(robust**2 - reference**2, 0.0))
    used = float((cal.settings or {}).get("plane_sigma_mm") or misfit)
    return NoiseCheck(plane_sigma_mm=used, misfit_mm=float(misfit), robust_misfit_mm=robust,
                      estimated=given_sigma is None, reference_mm=float(reference),
                      probe_repeatability_mm=float(probe_repeatability),
                      unmodelled_mm=float(unmod),
                      gross=min(unmod, robust_unmod) > GROSS_UNMODELLED_MM)


def unmodelled_split(unmodelled_mm: float, residuals: FloatArray, theta: FloatArray,
                     plane_index: npt.NDArray[np.intp]) -> UnmodelledSplit:
    """Split ``unmodelled_mm`` into the robot's part and the surfaces' (``UnmodelledSplit``).

    The residual correlation of pairs of touches on one plane within ``NEAR_DEG`` of each
    other (the variogram's nugget against its sill: the correlated part is the smooth one).
    Linear in the touches: at most ``SPLIT_MAX_TOUCHES`` are looked at (``near_pairs``).
    """
    r = np.asarray(residuals, dtype=float)
    th = np.degrees(np.asarray(theta, dtype=float))
    pi = np.asarray(plane_index)
    if r.size > SPLIT_MAX_TOUCHES:
        keep = np.linspace(0, r.size - 1, SPLIT_MAX_TOUCHES).round().astype(int)
        r, th, pi = r[keep], th[keep], pi[keep]
    num = 0.0
    pairs = 0
    for k in np.unique(pi):
        sel = np.flatnonzero(pi == k)
        if sel.size < 2:
            continue
        rk = r[sel] - r[sel].mean()
        pr = near_pairs(th[sel], NEAR_DEG)
        if len(pr):
            num += float(np.sum(rk[pr[:, 0]] * rk[pr[:, 1]]))
            pairs += len(pr)
    var = float(np.mean(r**2)) if r.size else 0.0
    if pairs < NEAR_MIN_PAIRS or var <= 0:
        return UnmodelledSplit(float(unmodelled_mm), 0.0, None, pairs)
    rho = float(np.clip(num / pairs / var, 0.0, 1.0))
    robot = math.sqrt(rho) * unmodelled_mm
    return UnmodelledSplit(robot, math.sqrt(max(unmodelled_mm**2 - robot**2, 0.0)), rho,
                           pairs)


def near_pairs(x: FloatArray, radius: float) -> npt.NDArray[np.intp]:
    """(k, 2) index pairs i < j of the rows of ``x`` (n, d) at Euclidean distance <= ``radius``,
    sorted (by i, then j).

    A sweep along the first coordinate: the rows sorted by it, each block of ``PAIR_BLOCK``
    rows is compared with the rows after it that lie within ``radius`` in that coordinate.
    Bounded by the caller (``SPLIT_MAX_TOUCHES`` rows); a k-d tree (scipy.spatial, ~0.1 s to
    import) would cost a small calibration more than it saves."""
    x = np.asarray(x, dtype=float)
    order = np.argsort(x[:, 0], kind="stable") if len(x) else np.empty(0, dtype=np.intp)
    xs = x[order]
    key = xs[:, 0]
    r2 = radius * radius
    found = [np.empty((0, 2), dtype=np.intp)]
    for start in range(0, len(xs), PAIR_BLOCK):
        block = xs[start:start + PAIR_BLOCK]
        stop = int(np.searchsorted(key, block[-1, 0] + radius, side="right"))
        d2 = np.zeros((len(block), stop - start))
        for k in range(x.shape[1]):  # coordinate by coordinate: no (b, n, d) temporary
            d2 += np.subtract.outer(block[:, k], xs[start:stop, k]) ** 2
        i, j = np.nonzero(d2 <= r2)
        after = j > i  # column j is sorted row start + j: each pair once
        found.append(np.column_stack([i[after], j[after]]) + start)
    pairs = np.sort(order[np.concatenate(found)], axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))].astype(np.intp, copy=False)


def chi2_by_construction(cal: Calibration, estimated: bool, weighting: Weighting | None
                         ) -> str | None:
    """Why the chi-square of ``cal`` is no test, or None when it is one."""
    if cal.chi2 is None:
        return None
    if weighting is not None and weighting.factor > 1:
        return (f"the touches were weighted {weighting.factor:.3g} times below their misfit "
                "(prior-data conflict), so their chi-square lies below its region on purpose")
    if estimated and cal.method in ("map", "ilm"):
        return ("the plane noise was estimated from the touches, so the chi-square equals its "
                "expectation by construction")
    return None


def touched_span(theta: FloatArray, labels: tuple[str, ...]) -> dict:
    """The range of joint readings the touches covered (deg), per joint."""
    th = np.degrees(np.asarray(theta, dtype=float))
    return {"joints": list(labels), "min_deg": [round(float(v), 6) for v in th.min(axis=0)],
            "max_deg": [round(float(v), 6) for v in th.max(axis=0)]}


def outside_span_mask(theta: FloatArray, span: dict, margin_deg: float = 0.0
                      ) -> npt.NDArray[np.bool_]:
    """(m, n) bool: reading of joint k at row i outside ``span`` (``touched_span``) by more
    than ``margin_deg``."""
    th = np.degrees(np.asarray(theta, dtype=float))
    lo = np.asarray(span["min_deg"], dtype=float) - margin_deg
    hi = np.asarray(span["max_deg"], dtype=float) + margin_deg
    if th.ndim != 2 or th.shape[1] != lo.size:
        return np.zeros(th.shape if th.ndim == 2 else (0, lo.size), dtype=bool)
    return (th < lo) | (th > hi)


def outside_span(theta: FloatArray, span: dict, margin_deg: float = 0.0
                 ) -> tuple[int, list[str]]:
    """How many readings (m, n) rad lie outside ``span`` (``touched_span``), and the joints."""
    out = outside_span_mask(theta, span, margin_deg)
    joints = [str(span["joints"][j]) for j in np.flatnonzero(out.any(axis=0))]
    return int(out.any(axis=1).sum()), joints
