"""Numerical inverse kinematics of a robot description (base frame), vectorised over targets.

A target is a probe tip point (mm, base frame) and a probe axis direction (the z axis of
the last link frame, unit). The spin about the probe axis is free: it stays near the start
posture. ``solve`` runs a batched damped least-squares (Levenberg-Marquardt) iteration on
all targets at once, with the joint limits enforced by clipping every step; ``reach`` starts
every target from the nearest of a bank of random reachable postures and retries the
failures from the next nearest, so no closed-form solution is needed.

Lengths mm, angles rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.robot.describe import RobotDescription, description_frames

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

AXIS_WEIGHT_MM = 100.0
"""Weight of the probe-axis error (unit vector difference) against the tip error (mm)."""
TOL_MM = 1e-7
"""Converged: tip error below this (mm) and probe-axis error below TOL_MM / AXIS_WEIGHT_MM."""
SEED_BANK = 3000
"""Random postures in the bank the starts are drawn from."""
CHUNK = 400
"""Targets per block of the nearest-seed search (memory CHUNK x SEED_BANK)."""


@dataclass(frozen=True)
class Pose:
    """Tip (m, 3) mm, probe axis (m, 3) unit and joint axes/origins of m postures."""

    tip: FloatArray
    axis: FloatArray
    joint_axes: FloatArray  # (m, n, 3), reading direction (signs applied)
    joint_origins: FloatArray  # (m, n, 3)
    xaxis: FloatArray | None = None  # (m, 3), x axis of the last link frame


def limits_of(desc: RobotDescription) -> tuple[FloatArray, FloatArray]:
    """(lo, hi) of the readings (rad); +-pi where the description gives none."""
    if desc.joint_limits is None:
        n = desc.n_joints
        return np.full(n, -np.pi), np.full(n, np.pi)
    return desc.joint_limits[:, 0].copy(), desc.joint_limits[:, 1].copy()


def pose(desc: RobotDescription, readings: FloatArray) -> Pose:
    """Forward kinematics with what the Jacobian needs, for (m, n) readings (rad)."""
    fr = description_frames(desc, np.atleast_2d(readings))
    last = fr[-1]
    tip = np.einsum("mij,j->mi", last[:, :3, :3], desc.tool) + last[:, :3, 3]
    axes = np.moveaxis(fr[:-1, :, :3, 2], 0, 1) * desc.signs[None, :, None]
    origins = np.moveaxis(fr[:-1, :, :3, 3], 0, 1)
    return Pose(tip=tip, axis=last[:, :3, 2].copy(), joint_axes=axes, joint_origins=origins,
                xaxis=last[:, :3, 0].copy())


def _error(p: Pose, tip: FloatArray, axis: FloatArray | None,
           xaxis: FloatArray | None = None) -> FloatArray:
    e = tip - p.tip
    if axis is None:
        return e
    parts = [e, AXIS_WEIGHT_MM * (axis - p.axis)]
    if xaxis is not None:
        assert p.xaxis is not None
        parts.append(AXIS_WEIGHT_MM * (xaxis - p.xaxis))
    return np.concatenate(parts, axis=1)


def _jacobian(p: Pose, with_axis: bool, with_x: bool = False) -> FloatArray:
    """(m, 3, 6 or 9, n): d tip / d reading and AXIS_WEIGHT_MM * d axis (and d x axis) /
    d reading."""
    jp = np.cross(p.joint_axes, p.tip[:, None, :] - p.joint_origins)  # (m, n, 3)
    if with_axis:
        jz = np.cross(p.joint_axes, p.axis[:, None, :])
        jp = np.concatenate([jp, AXIS_WEIGHT_MM * jz], axis=2)
    if with_x:
        assert p.xaxis is not None
        jx = np.cross(p.joint_axes, p.xaxis[:, None, :])
        jp = np.concatenate([jp, AXIS_WEIGHT_MM * jx], axis=2)
    return np.swapaxes(jp, 1, 2)


STALL_ITERS = 12
"""A target whose error has not fallen by ``STALL_DECREASE`` for this many iterations in a row
is given up (a target out of reach or at a limit ends at a local minimum, where further
iterations only cost time): unreachable targets no longer run all ``max_iter`` steps."""
STALL_DECREASE = 1e-2


def solve(desc: RobotDescription, tip: FloatArray, axis: FloatArray | None, q0: FloatArray,
          *, max_iter: int = 100, tol_mm: float = TOL_MM, xaxis: FloatArray | None = None
          ) -> tuple[FloatArray, BoolArray]:
    """Batched damped least squares from ``q0`` (m, n) to the targets, within the limits.

    Step dq = J^T (J J^T + mu s I)^-1 e (minimum-norm for a redundant target), clipped to
    the joint limits, accepted when it lowers the error (mu shrinks) and rejected otherwise
    (mu grows). At most ``max_iter`` iterations; a target that makes no progress for
    ``STALL_ITERS`` iterations is given up. With ``xaxis`` (m, 3) (and ``axis``) the
    whole orientation of the last link frame is a target (its x and z axes), so the spin
    about the probe axis is held too.

    Returns readings (m, n) rad and converged (m,) bool.
    """
    if xaxis is not None and axis is None:
        raise ValueError("xaxis needs axis")
    lo, hi = limits_of(desc)
    tip = np.atleast_2d(np.asarray(tip, float))
    if xaxis is not None:
        xaxis = np.atleast_2d(np.asarray(xaxis, float))
    q = np.clip(np.array(q0, dtype=float).reshape(tip.shape[0], -1), lo, hi)
    err = _error(pose(desc, q), tip, axis, xaxis)
    norm = np.linalg.norm(err, axis=1)
    mu = np.full(tip.shape[0], 1e-4)
    stall = np.zeros(tip.shape[0], dtype=np.intp)
    for _ in range(max_iter):
        act = np.flatnonzero((norm >= tol_mm) & (stall < STALL_ITERS))
        if act.size == 0:
            break
        p = pose(desc, q[act])
        jac = _jacobian(p, axis is not None, xaxis is not None)
        jjt = jac @ np.swapaxes(jac, 1, 2)
        scale = np.trace(jjt, axis1=1, axis2=2) / jjt.shape[1]
        jjt += (mu[act] * scale)[:, None, None] * np.eye(jjt.shape[1])
        step = np.einsum("kri,kr->ki", jac, np.linalg.solve(jjt, err[act][..., None])[..., 0])
        big = np.abs(step).max(axis=1, initial=0.0)
        step *= np.minimum(1.0, 0.3 / np.maximum(big, 1e-300))[:, None]  # <= 0.3 rad a step
        trial = np.clip(q[act] + step, lo, hi)
        e_t = _error(pose(desc, trial), tip[act], None if axis is None else axis[act],
                     None if xaxis is None else xaxis[act])
        n_t = np.linalg.norm(e_t, axis=1)
        better = n_t < norm[act]
        progress = n_t < (1.0 - STALL_DECREASE) * norm[act]
        stall[act] = np.where(progress, 0, stall[act] + 1)
        acc = act[better]
        q[acc], err[acc], norm[acc] = trial[better], e_t[better], n_t[better]
        mu[acc] = np.maximum(mu[acc] * 0.2, 1e-12)
        mu[act[~better]] = np.minimum(mu[act[~better]] * 10.0, 1e8)
    return q, norm < tol_mm


def random_readings(desc: RobotDescription, count: int, rng: np.random.Generator) -> FloatArray:
    """(count, n) readings uniform within the joint limits (rad)."""
    lo, hi = limits_of(desc)
    return lo + (hi - lo) * rng.random((count, desc.n_joints))


def reach(desc: RobotDescription, tip: FloatArray, axis: FloatArray, rng: np.random.Generator,
          *, tries: int = 6, bank: int = SEED_BANK, max_iter: int = 100
          ) -> tuple[FloatArray, BoolArray]:
    """Readings (m, n) that put the tip at ``tip`` with the probe axis ``axis``, any robot.

    Every target starts from the nearest posture (tip distance + AXIS_WEIGHT_MM x axis
    distance) of ``bank`` random postures within the limits; a failure is retried from the
    next nearest, up to ``tries`` starts. Unreachable targets come back with NaN readings
    and ``False``.
    """
    tip = np.atleast_2d(np.asarray(tip, float))
    axis = np.atleast_2d(np.asarray(axis, float))
    m = tip.shape[0]
    seeds = random_readings(desc, bank, rng)
    sp = pose(desc, seeds)
    order = np.zeros((m, tries), dtype=np.intp)
    for s in range(0, m, CHUNK):  # nearest seeds, in blocks to bound the memory
        d = (np.linalg.norm(tip[s:s + CHUNK, None, :] - sp.tip[None], axis=2)
             + AXIS_WEIGHT_MM * np.linalg.norm(axis[s:s + CHUNK, None, :] - sp.axis[None],
                                               axis=2))
        k = min(tries, bank)
        part = np.argpartition(d, k - 1, axis=1)[:, :k]
        rows = np.take_along_axis(d, part, axis=1).argsort(axis=1)
        order[s:s + CHUNK, :k] = np.take_along_axis(part, rows, axis=1)
    q = np.full((m, desc.n_joints), np.nan)
    ok = np.zeros(m, bool)
    for t in range(min(tries, bank)):
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            break
        th, conv = solve(desc, tip[todo], axis[todo], seeds[order[todo, t]], max_iter=max_iter)
        q[todo[conv]] = th[conv]
        ok[todo[conv]] = True
    return q, ok
