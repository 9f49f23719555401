"""Checks of touch data against a model: errors (``InputError``) and warnings (strings).

``io.read_touches`` checks the file itself (columns, numbers). The checks here need the
model or the fit: units, joint limits, duplicated poses, the number of poses, poses far off
the nominal plane, a badly conditioned pose set. Errors are one line naming the file, line
and column; warnings are returned, never printed (the CLI prints them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.planes import fit_plane_points
from planecal.core.problem import Touches, every_kth, label_codes
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription, description_fk

FloatArray = npt.NDArray[np.float64]

LIMIT_TOL_DEG = 0.05
"""Readings up to this far outside a joint limit are accepted (reading noise), deg."""
RADIANS_BOUND_DEG = 2 * math.pi + 0.01
"""Touch files with every |reading| below this look like radians."""
NO_LIMIT_BOUND_DEG = 1080.0
"""Without joint limits, a |reading| above this (3 turns) looks like counts or mrad."""
DUPLICATE_DEG = 1e-6
"""Poses whose readings agree to this (deg) in every joint are duplicates."""
FAR_OFF_Z = 6.0
"""A touch is far off the nominal plane beyond this many robust stds of its group ..."""
FAR_OFF_MIN_MM = 20.0
"""... and this many mm from the group median."""
FAR_PLANE_Z = 6.0
"""A touch lies far from its plane (``far_from_planes``) beyond this many robust stds ..."""
FAR_PLANE_MIN_MM = 10.0
"""... and this many mm. The nominal tips of a real arm scatter about 1 mm around their
best-fit plane (the Motoman data: 0.1 to 1.1 mm RMS per file), a PUMA with the seed paper's
Table 3 errors 6 to 8 mm; the approach point of ``plan --program`` is 50 mm above the plane."""
FAR_PLANE_MAX_FRACTION = 0.1
"""More far touches than this fraction of a plane's touches (and more than one) are not
outliers but a wrong plane label, joint order or robot: they are reported, not dropped."""
NAI_WARN = 1e-5
"""Noise amplification index (O4) below which the pose set counts as badly conditioned.
The paper's pose set has 7.06e-4 (4.24e-4 with a2 fixed)."""


def _line(touches: Touches, r: int) -> str:
    return f"{touches.source}:{touches.lines[r]}" if touches.lines else \
        f"{touches.source}: touch {r + 1}"


def check_touches(touches: Touches, model: Model | RobotDescription) -> None:
    """Raise ``InputError`` on readings in the wrong unit, outside the limits, or repeated.

    Parameters
    ----------
    touches : Touches with theta (m, n), rad, n = model.n_joints
    model : Model or RobotDescription (its ``joint_limits``, rad, if any)
    """
    deg = np.degrees(touches.theta)
    m, n = deg.shape
    src = touches.source
    if m >= 3 and np.all(np.abs(deg) < RADIANS_BOUND_DEG) and np.ptp(deg) > 0:
        raise InputError(
            f"{src}: every joint reading is within +-{RADIANS_BOUND_DEG:.2f}, which looks "
            "like radians; touch files give joint readings in degrees (multiply by 57.2958)"
        )
    lim = model.joint_limits
    if lim is not None:
        lo = np.degrees(lim[:, 0]) - LIMIT_TOL_DEG
        hi = np.degrees(lim[:, 1]) + LIMIT_TOL_DEG
        bad = (deg < lo) | (deg > hi)
        if bad.any():
            r, j = np.argwhere(bad)[0]
            span = np.degrees(lim[j])
            raise InputError(
                f"{_line(touches, r)}: column {j + 1} (q{j + 1}): {deg[r, j]:.4g} deg is "
                f"outside the joint limits [{span[0]:g}, {span[1]:g}] deg of {model.name} "
                f"({int(bad.sum())} reading(s) in all); check the unit (degrees), the joint "
                "zero offsets or the model's joint_limits"
            )
    else:
        big = np.abs(deg) > NO_LIMIT_BOUND_DEG
        if big.any():
            r, j = np.argwhere(big)[0]
            raise InputError(
                f"{_line(touches, r)}: column {j + 1} (q{j + 1}): {deg[r, j]:.4g} deg is more "
                f"than {NO_LIMIT_BOUND_DEG:g} deg; joint readings are degrees, not encoder "
                "counts or mrad"
            )
    key = np.round(deg / DUPLICATE_DEG).astype(np.int64) if np.all(
        np.abs(deg) < 1e9) else deg
    order, same = _equal_neighbours(key)
    if same.any():
        start = np.concatenate([[True], ~same])
        first_of = order[np.flatnonzero(start)][np.cumsum(start) - 1]
        copies = order != first_of
        k = int(np.argmin(np.where(copies, order, m)))
        r, f = int(order[k]), int(first_of[k])
        dup = np.flatnonzero(copies)
        other = f"line {touches.lines[f]}" if touches.lines else f"touch {f + 1}"
        raise InputError(
            f"{_line(touches, r)}: the joint readings repeat {other} exactly (a duplicated "
            f"pose, {dup.size} in all); remove the copies"
        )


_ROW_HASH = np.array([0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB,
                      0x2545F4914F6CDD1D, 0xD6E8FEB86659FD93, 0xA0761D6478BD642F],
                     dtype=np.uint64)


def _equal_neighbours(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(order, same): a stable ordering of the rows of ``key`` (m, n) in which equal rows
    are adjacent and each group keeps file order, and same[i] = rows order[i], order[i+1]
    are equal (no two equal: ``order`` is file order and ``same`` all False). By a sort of
    a row hash, then, where two rows share one, a stable argsort, verified row by row
    (np.unique(axis=0) sorts rows as void records, ~20x slower); by a lexsort of the
    columns where two different rows share a hash."""
    if key.dtype == np.int64 and key.shape[1] <= _ROW_HASH.size and len(key) > 1:
        with np.errstate(over="ignore"):
            h = (key.view(np.uint64) * _ROW_HASH[:key.shape[1]]).sum(axis=1)
        hs = np.sort(h)  # no two rows share a hash (the usual case): no stable order needed
        eq = hs[1:] == hs[:-1]
        if not eq.any():
            return np.arange(len(key)), eq
        order = np.argsort(h, kind="stable")
        hs = h[order]
        eq = hs[1:] == hs[:-1]
        sk = key[order]
        same = np.all(sk[1:] == sk[:-1], axis=1)
        if np.array_equal(same, eq):  # no two different rows with one hash
            return order, same
    order = np.lexsort(key.T[::-1])
    sk = key[order]
    return order, np.all(sk[1:] == sk[:-1], axis=1)


def check_pose_count(touches: Touches, n_free: int, method: str) -> None:
    """Raise ``InputError`` when NLS has no more touches than free parameters."""
    m = touches.count
    if method == "nls" and m <= n_free:
        raise InputError(
            f"{touches.source}: {m} touches cannot determine {n_free} free parameters: NLS "
            f"needs at least {n_free + 1} (the paper uses 100); add touches, fix more "
            "parameters (option fixed=...), or use ILM with a prior (option method=ilm)"
        )


def label_groups(plane: Sequence[str] | None, m: int
                 ) -> list[tuple[str, npt.NDArray[np.intp]]]:
    """(label, (k,) indices of its touches) of each plane label, in first-seen order; one
    group '' of all ``m`` touches when there are no labels."""
    if plane is None:
        return [("", np.arange(m))]
    unique, code = label_codes(plane)
    return [(lab, np.flatnonzero(code == k)) for k, lab in enumerate(unique)]


def far_off_plane(touches: Touches, distances: FloatArray, against: str = "nominal") -> list[str]:
    """Warnings for touches far off the plane (probably another surface or a wrong label).

    ``distances`` (m,) are the plane distances of the touches (mm) with the ``against``
    model (``'nominal'`` before the fit, ``'calibrated'`` after). Robust per ``plane``
    label: a touch is far off when it is more than ``FAR_OFF_Z`` robust stds (1.4826 MAD)
    and ``FAR_OFF_MIN_MM`` from the median of its group. Before the fit the nominal model's
    own errors spread the distances (tens of mm for the PUMA's Table 3 errors), so only
    gross cases show; after the fit the spread is the noise and a touch on another surface
    stands out.
    """
    d = np.asarray(distances, dtype=float)
    out = []
    for lab, idx in label_groups(touches.plane, touches.count):
        if idx.size < 5:
            continue
        med = float(np.median(d[idx]))
        dev = np.abs(d[idx] - med)
        mad = 1.4826 * float(np.median(dev))
        far = idx[(dev > FAR_OFF_Z * mad) & (dev > FAR_OFF_MIN_MM)]
        if far.size:
            where = ", ".join(
                (f"line {touches.lines[r]}" if touches.lines else f"touch {r + 1}")
                + f" ({d[r]:+.1f} mm)" for r in far[:5])
            more = f" and {far.size - 5} more" if far.size > 5 else ""
            plane = f" of plane '{lab}'" if lab else ""
            out.append(
                f"{touches.source}: {far.size} touch(es){plane} far off the {against} plane: "
                f"{where}{more}, against a median of {med:+.1f} mm; probably a wrong plane "
                "label or another surface (check them, or use --outliers remove)"
            )
    return out


def badly_conditioned(nai: float, threshold: float | None = None) -> bool:
    """True when ``conditioning`` warns for this noise amplification index (below
    ``threshold``, default ``NAI_WARN``): its caller need not compute the Jacobian else."""
    return bool(nai < (NAI_WARN if threshold is None else threshold))


def conditioning(jacobian: FloatArray, names: tuple[str, ...], nai: float,
                 threshold: float | None = None) -> list[str]:
    """A warning when the noise amplification index ``nai`` is below ``threshold``
    (default ``NAI_WARN``).

    ``jacobian`` (m, N) is d p_z / d free parameters; the warning names the parameters of
    the weakest direction (smallest singular value of the unit-column Jacobian).
    """
    threshold = NAI_WARN if threshold is None else threshold
    if not badly_conditioned(nai, threshold):
        return []
    J = np.asarray(jacobian, dtype=float)
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0] = 1.0
    _, _, vt = np.linalg.svd(J / norms, full_matrices=False)
    v = vt[-1]
    order = np.argsort(-np.abs(v))
    weak = [names[i] for i in order[:4] if abs(v[i]) >= 0.2] or [names[order[0]]]
    return [
        f"the pose set is badly conditioned: noise amplification index {nai:.2e} is below "
        f"{threshold:.0e} (the paper's poses: 4.2e-4); the weakest direction is "
        f"{', '.join(weak)}. Add touches spread over the whole plane with varied probe "
        f"tilts (planecal's observability indices O1-O5 compare pose sets), or fix "
        f"it (option fixed={weak[0]})"
    ]


@dataclass(frozen=True)
class FarTouches:
    """Touches far from their plane under the nominal model (``far_from_planes``).

    Attributes
    ----------
    index : (k,) int, the far touches (0-based, in input order), largest distance first
    distance : (m,) mm, each touch's signed distance from the robust best-fit plane of its
        group's nominal tips (NaN in a group of fewer than 5 touches)
    bound : (m,) mm, the far bound of each touch's group: max(FAR_PLANE_Z robust std,
        FAR_PLANE_MIN_MM)
    scale : (m,) mm, the robust std (1.4826 MAD) of each touch's group
    not_outliers : the groups (plane labels, '' without labels) with more far touches than
        ``FAR_PLANE_MAX_FRACTION`` of them: none of these is in ``index``
    """

    index: npt.NDArray[np.intp]
    distance: FloatArray
    bound: FloatArray
    scale: FloatArray
    not_outliers: tuple[str, ...] = ()

    @property
    def count(self) -> int:
        return int(self.index.size)

    def farthest(self) -> int | None:
        """The touch farthest from its plane (relative to its bound), or None."""
        ok = np.isfinite(self.distance) & (self.bound > 0)
        if not ok.any():
            return None
        rel = np.where(ok, np.abs(self.distance) / np.where(ok, self.bound, 1.0), -1.0)
        return int(np.argmax(rel))


def nominal_tips(robot: Model | RobotDescription, theta: FloatArray) -> FloatArray:
    """(m, 3) nominal tip points, mm, of (m, n) joint readings (rad): frame -1 of an
    identification model, the base frame of a robot description."""
    if isinstance(robot, RobotDescription):
        return description_fk(robot, theta)
    return tip_position(robot.params, np.atleast_2d(np.asarray(theta, float)))


def _nearest(dist: FloatArray, h: int) -> npt.NDArray[np.intp]:
    """The indices (ascending) of the ``h`` smallest of ``dist`` (m,), ties taken in index
    order: the set ``np.argsort(dist, kind="stable")[:h]``, in O(m) by one partition (a full
    sort of 1e6 distances per round cost 0.16 s)."""
    if h >= dist.size:
        return np.arange(dist.size)
    t = np.partition(dist, h - 1)[h - 1]  # the h-th smallest
    take = dist < t
    take[np.flatnonzero(dist == t)[:h - int(np.count_nonzero(take))]] = True
    return np.flatnonzero(take)


LTS_ROWS = 20_000
"""Above this many touches of one plane, the least-trimmed-squares rounds of
``_robust_plane`` run on every k-th touch (k = ceil(m / LTS_ROWS), so at most LTS_ROWS of
them, spread over the file); the scale and the final fit use every touch. The trimmed plane
of 20,000 touches is within ~1% of its spread of the plane of all of them, far below the
``FAR_PLANE_MIN_MM`` bound it scores against, and each round costs O(m) (0.17 s at 1e6
touches, 25 rounds before the half stopped changing)."""


def _robust_plane(pts: FloatArray, rounds: int = 30) -> FloatArray:
    """Signed distances (mm) of (m, 3) points from a least-trimmed-squares plane: starting
    from the least-squares plane, refit on the half (plus one) nearest points until that
    half stops changing (on every k-th point above ``LTS_ROWS``), then once on the points
    within FAR_PLANE_Z robust stds."""
    normal, e, _ = fit_plane_points(pts)
    lts = every_kth(pts, LTS_ROWS)
    d = lts @ normal - e
    h = lts.shape[0] // 2 + 1
    chosen: npt.NDArray[np.intp] | None = None
    for _ in range(rounds):
        near = _nearest(np.abs(d), h)
        if chosen is not None and np.array_equal(near, chosen):
            break
        chosen = near
        normal, e, _ = fit_plane_points(lts[near])
        d = lts @ normal - e
    d = pts @ normal - e
    s = 1.4826 * float(np.median(np.abs(d)))
    inside = np.abs(d) <= max(FAR_PLANE_Z * s, 1e-9)
    if inside.sum() >= 3:
        normal, e, _ = fit_plane_points(pts[inside])
        d = pts @ normal - e
    return d


def far_from_planes(tips: FloatArray, plane: tuple[str, ...] | list[str] | None = None
                    ) -> FarTouches:
    """Score each touch by its distance to its plane under the nominal model.

    Parameters
    ----------
    tips : (m, 3) nominal tip points, mm (``nominal_tips``)
    plane : the plane label of each touch (None: one plane)

    Per label with at least 5 touches, the plane is a robust (least-trimmed-squares) fit of
    the nominal tips, so a touch far off does not pull it; its scale s is 1.4826 median
    |distance|. A touch is far when ``|distance| > max(FAR_PLANE_Z s, FAR_PLANE_MIN_MM)``.
    The nominal model's own errors spread the touches smoothly over a few mm; a spurious
    event (a pause in the air, a trigger on another surface) lies tens of mm or more off.
    When more than ``FAR_PLANE_MAX_FRACTION`` of a group (and more than one touch) is far,
    the group is listed in ``not_outliers`` instead.
    """
    tips = np.asarray(tips, dtype=float).reshape(-1, 3)
    m = tips.shape[0]
    dist = np.full(m, np.nan)
    bound = np.full(m, np.nan)
    scale = np.full(m, np.nan)
    far: list[int] = []
    not_outliers: list[str] = []
    for lab, idx in label_groups(plane, m):
        if idx.size < 5 or not np.all(np.isfinite(tips[idx])):
            continue
        d = _robust_plane(tips[idx])
        s = 1.4826 * float(np.median(np.abs(d)))
        b = max(FAR_PLANE_Z * s, FAR_PLANE_MIN_MM)
        dist[idx], bound[idx], scale[idx] = d, b, s
        hit = idx[np.abs(d) > b]
        if hit.size > max(1, FAR_PLANE_MAX_FRACTION * idx.size):
            not_outliers.append(str(lab))
        else:
            far += hit.tolist()
    order = np.array(sorted(far, key=lambda i: -abs(dist[i]) / bound[i]), dtype=np.intp)
    return FarTouches(index=order, distance=dist, bound=bound, scale=scale,
                      not_outliers=tuple(not_outliers))


def far_text(far: FarTouches, where: Sequence[str], limit: int = 5) -> str:
    """'line 17 (206.3 mm), line 40 (-88.0 mm)': the far touches named by ``where`` (one
    label per touch), largest first, at most ``limit`` of them."""
    parts = [f"{where[i]} ({far.distance[i]:+.1f} mm, bound {far.bound[i]:.1f} mm)"
             for i in far.index[:limit]]
    more = f" and {far.count - limit} more" if far.count > limit else ""
    return ", ".join(parts) + more
