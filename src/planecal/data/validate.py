"""Checks of touch data against a model: errors (``InputError``) and warnings (strings).

``io.read_touches`` checks the file itself (columns, numbers). The checks here need the
model or the fit: units, joint limits, duplicated poses, the number of poses, poses far off
the nominal plane, a badly conditioned pose set. Errors are one line naming the file, line
and column; warnings are returned, never printed (the CLI prints them).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription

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
    are equal. By one stable argsort of a row hash, verified row by row (np.unique(axis=0)
    sorts rows as void records, ~20x slower); by a lexsort of the columns where two
    different rows share a hash."""
    if key.dtype == np.int64 and key.shape[1] <= _ROW_HASH.size and len(key) > 1:
        with np.errstate(over="ignore"):
            h = (key.view(np.uint64) * _ROW_HASH[:key.shape[1]]).sum(axis=1)
        order = np.argsort(h, kind="stable")
        hs = h[order]
        eq = hs[1:] == hs[:-1]
        if not eq.any():
            return order, eq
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
    labels = np.asarray(touches.plane if touches.plane is not None else [""] * touches.count,
                        dtype=object)
    out = []
    for lab in dict.fromkeys(labels.tolist()):
        idx = np.flatnonzero(labels == lab)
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


def conditioning(jacobian: FloatArray, names: tuple[str, ...], nai: float,
                 threshold: float | None = None) -> list[str]:
    """A warning when the noise amplification index ``nai`` is below ``threshold``
    (default ``NAI_WARN``).

    ``jacobian`` (m, N) is d p_z / d free parameters; the warning names the parameters of
    the weakest direction (smallest singular value of the unit-column Jacobian).
    """
    threshold = NAI_WARN if threshold is None else threshold
    if not nai < threshold:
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
