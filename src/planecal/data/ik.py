"""Inverse kinematics: closed-form PUMA 560 (``puma_ik``) and batched damped Newton on any
model (``numerical_ik``).

Used by ``planecal.data.simulate`` to reach touch poses (closed form on the nominal structure as a
start, Newton on the true, perturbed robot). Lengths mm, angles rad.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain, rotation_error
from planecal.core.model import Model
from planecal.errors import PlanecalError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_ROTATION_SCALE_MM = 100.0  # weight of the orientation rows in numerical_ik, mm per rad


def _puma_signs(model: Model) -> tuple[float, float, float]:
    """Signs of sin(alpha_1), sin(alpha_3), sin(alpha_4); check the PUMA structure."""
    p = model.params
    if model.n_joints != 6:
        raise PlanecalError(f"puma_ik needs a 6-joint model, '{model.name}' has {model.n_joints}")
    sa = np.sin(p[1:6, 3])
    ok = (
        min(abs(sa[0]), abs(sa[2]), abs(sa[3]), abs(sa[4])) > 0.98
        and abs(sa[1]) < 0.05
        and abs(np.sin(p[4, 3] + p[5, 3])) < 0.05
        and abs(np.cos(p[6, 3])) > 0.998
    )
    if not ok:
        raise PlanecalError(
            f"model '{model.name}' does not have the PUMA structure puma_ik assumes "
            "(alpha1, alpha3, alpha4 = +-90 deg, alpha2 = alpha6 = 0, alpha5 = -alpha4)"
        )
    return float(np.sign(sa[0])), float(np.sign(sa[2])), float(np.sign(sa[3]))


def puma_ik(
    model: Model,
    tip: FloatArray,
    tool_rotation: FloatArray,
    *,
    arm: int = 1,
    elbow: int = 1,
    wrist: int = 1,
) -> FloatArray:
    """Closed-form inverse kinematics of the nominal-structure PUMA 560.

    Derived for this project's rows (method note section 6 is in Paul's convention): the
    wrist centre pw = p0 - R (a6, 0, d6) in frame 0 satisfies
    pw = Rz(q1) (U, -s1 d3, s1 V) with (U, V) = Rz(q2) (a2 + a3 c3 + s3 d4 sin q3,
    a3 sin q3 - s3 d4 c3), s_j = sign(sin alpha_j), q_j = theta_j + gamma_j; and
    R3^T R6 = Rz(q4) Ry(-s4 q5) Rz(q6). The base row is used in full; a1, a4, a5, d5,
    beta2 and small alpha deviations are ignored, so FK(IK) is exact for the nominal model
    and ~1 mm off for a perturbed one (refine with ``numerical_ik``).

    Parameters
    ----------
    model : Model
        6 joints with the PUMA structure (raises ``PlanecalError`` otherwise).
    tip : (m, 3)
        Tip positions in frame -1, mm.
    tool_rotation : (m, 3, 3)
        Rotations of the last frame in frame -1.
    arm, elbow, wrist : +1 or -1
        Solution branch (sign of U, of q3 - atan2(s3 d4, a3), of the wrist ZYZ angle).

    Returns
    -------
    (m, 6) joint readings theta = q - gamma, rad, wrapped to (-pi, pi]; NaN rows where the
    pose is out of reach.
    """
    s1, s3, s4 = _puma_signs(model)
    p = model.params
    a2, d3, a3, d4 = p[2, 2], p[3, 1], p[3, 2], p[4, 1]
    d6, a6 = p[6, 1], p[6, 2]
    tip = np.atleast_2d(np.asarray(tip, dtype=float))
    rot = np.asarray(tool_rotation, dtype=float).reshape(-1, 3, 3)
    m = tip.shape[0]
    base = chain(p, np.zeros((1, 6)))
    o0, r0 = base.origins[1][0], base.rotations[1][0]
    r_in0 = np.einsum("ji,mjk->mik", r0, rot)  # R0^T R6
    pw = (tip - o0) @ r0 - r_in0 @ np.array([a6, 0.0, d6])
    with np.errstate(invalid="ignore"):
        u = arm * np.sqrt(pw[:, 0] ** 2 + pw[:, 1] ** 2 - d3**2)
        q1 = np.arctan2(pw[:, 1], pw[:, 0]) - np.arctan2(-s1 * d3, u)
        v = pw[:, 2] / s1
        k = (u**2 + v**2 - a2**2 - a3**2 - d4**2) / (2 * a2)
        q3 = np.arctan2(s3 * d4, a3) + elbow * np.arccos(k / np.hypot(a3, d4))
    x2 = a2 + a3 * np.cos(q3) + s3 * d4 * np.sin(q3)
    y2 = a3 * np.sin(q3) - s3 * d4 * np.cos(q3)
    q2 = np.arctan2(v, u) - np.arctan2(y2, x2)
    gamma = p[1:, 0]
    arm_q = np.stack([q1, q2, q3], axis=1)
    theta = np.zeros((m, 6))
    theta[:, :3] = np.nan_to_num(arm_q) - gamma[:3]
    frame3 = chain(p, theta).rotations[4]  # independent of joints 4-6
    rw = np.einsum("mji,mjk->mik", frame3, rot)  # R3^T R6 = Rz(q4) Ry(b) Rz(q6)
    b = wrist * np.arctan2(np.hypot(rw[:, 0, 2], rw[:, 1, 2]), rw[:, 2, 2])
    q4 = np.arctan2(wrist * rw[:, 1, 2], wrist * rw[:, 0, 2])
    q6 = np.arctan2(wrist * rw[:, 2, 1], -wrist * rw[:, 2, 0])
    q = np.column_stack([arm_q, q4, -s4 * b, q6])
    theta = _wrap(q - gamma)
    theta[~np.isfinite(arm_q).all(axis=1)] = np.nan
    return theta


def _wrap(angle: FloatArray) -> FloatArray:
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def _errors(params: FloatArray, theta: FloatArray, tip: FloatArray,
            rot: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """Stacked pose error (m, 3 or 6) in mm and its norm (m,)."""
    ch = chain(params, theta)
    e = tip - ch.tip
    if rot is not None:
        e = np.concatenate([e, _ROTATION_SCALE_MM * rotation_error(rot, ch.tip_rotation)], axis=1)
    return e, np.linalg.norm(e, axis=1)


def numerical_ik(
    model: Model,
    tip: FloatArray,
    tool_rotation: FloatArray | None,
    theta0: FloatArray,
    *,
    tol_mm: float = 1e-10,
    max_iter: int = 50,
) -> tuple[FloatArray, BoolArray]:
    """Batched damped Newton (Levenberg-Marquardt per pose) on the pose error, any model.

    Step dq = J^T (J J^T + mu I)^-1 e (the minimum-norm step when J is wide), with a
    per-pose damping mu that shrinks after a successful step and grows after a failed one.
    With ``tool_rotation`` the error stacks position (mm) and 100 mm x the small-angle
    rotation error (rad); without it only the position is matched.

    Parameters
    ----------
    model : Model
    tip : (m, 3) target tip positions in frame -1, mm
    tool_rotation : (m, 3, 3) or None
    theta0 : (m, n) starting joint readings, rad (rows with NaN are reported unconverged)
    tol_mm : converged when the stacked error norm is below this (mm; the rotation part is
        then below ``tol_mm / 100`` rad)

    Returns
    -------
    theta : (m, n) rad
    converged : (m,) bool
    """
    params = model.params
    tip = np.atleast_2d(np.asarray(tip, dtype=float))
    rot = None if tool_rotation is None else np.asarray(tool_rotation, float).reshape(-1, 3, 3)
    theta = np.array(theta0, dtype=float, copy=True).reshape(tip.shape[0], -1)
    good = np.isfinite(theta).all(axis=1)
    theta[~good] = 0.0
    err, norm = _errors(params, theta, tip, rot)
    mu = np.full(tip.shape[0], 1e-6)
    for _ in range(max_iter):
        act = np.flatnonzero(good & (norm >= tol_mm))
        if act.size == 0:
            break
        ch_a = chain(params, theta[act])
        z = np.moveaxis(ch_a.rotations[1:-1, :, :, 2], 0, 1)  # (k, n, 3) joint axes
        o = np.moveaxis(ch_a.origins[1:-1], 0, 1)
        jp = np.cross(z, ch_a.tip[:, None, :] - o)  # (k, n, 3)
        jac = jp if rot is None else np.concatenate([jp, _ROTATION_SCALE_MM * z], axis=2)
        jac = np.swapaxes(jac, 1, 2)  # (k, rows, n)
        jjt = jac @ np.swapaxes(jac, 1, 2)
        scale = np.trace(jjt, axis1=1, axis2=2) / jjt.shape[1]
        jjt += (mu[act] * scale)[:, None, None] * np.eye(jjt.shape[1])
        step = np.einsum("kri,kr->ki", jac, np.linalg.solve(jjt, err[act][..., None])[..., 0])
        big = np.abs(step).max(axis=1, initial=0.0)
        step *= np.minimum(1.0, 0.5 / np.maximum(big, 1e-300))[:, None]
        trial = theta[act] + step
        e_t, n_t = _errors(params, trial, tip[act], None if rot is None else rot[act])
        better = n_t < norm[act]
        acc = act[better]
        theta[acc], err[acc], norm[acc] = trial[better], e_t[better], n_t[better]
        mu[acc] = np.maximum(mu[acc] * 0.1, 1e-15)
        mu[act[~better]] *= 10.0
    converged = good & (norm < tol_mm)
    theta[~good] = np.nan
    return theta, converged
