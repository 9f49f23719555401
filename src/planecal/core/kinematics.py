"""Vectorised forward kinematics and analytic Jacobians.

Every function works on m poses at once; the only Python loop is over the n+1 rows.
Row j is ``A_j = Rz(theta_j + gamma_j) Tz(d_j) Tx(a_j) Rx(alpha_j) Ry(beta_j)`` with
theta_0 = 0 (the base row has no joint). Positions are in frame -1 (the plane frame for a
plane model), mm; angles rad.

Jacobian of a point p on the chain (method note section 3): for a rotation about the unit
axis u through o, dp = u x (p - o); for a translation along u, dp = u. Hence

- gamma_j, theta_j: z_{j-1} x (p - o_{j-1})
- d_j: z_{j-1}
- a_j: x'_j, the x axis after Rz
- alpha_j: x'_j x (p - o_j)
- beta_j: y_j x (p - o_j), y_j the y axis after Rx (Ry leaves it alone)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    """Row-wise cross product of (m, 3) arrays (faster than np.cross for small rows)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


def _rx_ry(alpha: float, beta: float) -> FloatArray:
    """(3, 3) rotation Rx(alpha) Ry(beta)."""
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    return rx @ ry


@dataclass(frozen=True)
class Chain:
    """All frames of the chain at m poses, in frame -1.

    Attributes
    ----------
    origins : (n+2, m, 3)
        ``origins[j + 1]`` is the origin o_j of frame j; ``origins[0]`` is o_{-1} = 0.
    rotations : (n+2, m, 3, 3)
        ``rotations[j + 1]`` is the rotation of frame j (columns x_j, y_j, z_j).
    x_after_rz : (n+1, m, 3)
        x'_j, the x axis of row j after its Rz factor (the a_j and alpha_j direction).
    """

    origins: FloatArray
    rotations: FloatArray
    x_after_rz: FloatArray

    @property
    def tip(self) -> FloatArray:
        """(m, 3) origin of the last frame, mm."""
        return self.origins[-1]

    @property
    def tip_rotation(self) -> FloatArray:
        """(m, 3, 3) rotation of the last frame."""
        return self.rotations[-1]


def _chain_cm(params: FloatArray, theta: FloatArray):
    """Component-major forward kinematics: every vector is a contiguous (3, m) array.

    Returns origins (n+2, 3, m), rotations (n+2, 3, 3, m) with rotations[j, :, k] the k-th
    axis of frame j-1, and x_after (n+1, 3, m).
    """
    params = np.asarray(params, dtype=float)
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    m, n = theta.shape
    if params.shape != (n + 1, 5):
        raise ValueError(f"params shape {params.shape} does not fit theta with {n} joints")
    origins = np.empty((n + 2, 3, m))
    rotations = np.empty((n + 2, 3, 3, m))
    x_after = np.empty((n + 1, 3, m))
    origins[0] = 0.0
    rotations[0] = np.eye(3)[:, :, None]
    psi_all = (theta + params[1:, 0]).T  # (n, m)
    cos_all, sin_all = np.cos(psi_all), np.sin(psi_all)
    frame = np.empty((3, 3, m))  # [x', y', z] of row j after its Rz factor
    for j in range(n + 1):
        gamma, d, a, alpha, beta = params[j]
        if j > 0:
            c, s = cos_all[j - 1], sin_all[j - 1]
        else:
            c, s = np.cos(gamma), np.sin(gamma)
        rot = rotations[j]
        x_prev, y_prev, z_prev = rot[0], rot[1], rot[2]
        xp = x_after[j]
        np.multiply(c, x_prev, out=xp)
        xp += s * y_prev
        frame[0] = xp
        np.multiply(c, y_prev, out=frame[1])
        frame[1] -= s * x_prev
        frame[2] = z_prev
        origins[j + 1] = origins[j] + a * xp + d * z_prev
        # R_j = [x' y' z] Rx(alpha) Ry(beta): one (3, 3) x (3, 3m) product
        np.matmul(_rx_ry(alpha, beta).T, frame.reshape(3, -1),
                  out=rotations[j + 1].reshape(3, -1))
    return origins, rotations, x_after


def chain(params: FloatArray, theta: FloatArray) -> Chain:
    """Forward kinematics of every frame.

    Parameters
    ----------
    params : (n+1, 5)
        Rows ``[gamma, d, a, alpha, beta]``, mm and rad.
    theta : (m, n)
        Joint readings, rad.
    """
    o, r, x = _chain_cm(params, theta)
    # views in the documented (.., m, 3) layout; rotations[j][i, :, k] = axis k of frame j-1
    return Chain(origins=np.moveaxis(o, 2, 1), rotations=np.moveaxis(r, 3, 1).swapaxes(2, 3),
                 x_after_rz=np.moveaxis(x, 2, 1))


def tip_position(params: FloatArray, theta: FloatArray) -> FloatArray:
    """(m, 3) tip positions in frame -1, mm. ``theta`` is (m, n) rad."""
    return _chain_cm(params, theta)[0][-1].T


@dataclass(frozen=True)
class TipJacobian:
    """Tip position and its derivatives at m poses.

    Attributes
    ----------
    tip : (m, 3)
        Tip in frame -1, mm.
    d_params : (m, 3, 5(n+1))
        d tip / d parameter, in the order of ``Model.names`` (mm/mm or mm/rad).
    d_theta : (m, 3, n)
        d tip / d joint reading, mm/rad.
    """

    tip: FloatArray
    d_params: FloatArray
    d_theta: FloatArray


def _cross_cm(u: FloatArray, v: FloatArray, out: FloatArray) -> FloatArray:
    """Cross product of component-major (3, m) arrays into ``out`` (3, m)."""
    np.multiply(u[1], v[2], out=out[0])
    out[0] -= u[2] * v[1]
    np.multiply(u[2], v[0], out=out[1])
    out[1] -= u[0] * v[2]
    np.multiply(u[0], v[1], out=out[2])
    out[2] -= u[1] * v[0]
    return out


def tip_jacobian(params: FloatArray, theta: FloatArray) -> TipJacobian:
    """Tip position with analytic Jacobians w.r.t. every parameter and joint.

    Parameters
    ----------
    params : (n+1, 5)
        mm and rad.
    theta : (m, n)
        rad.

    The arrays are computed component-major and returned as (m, 3, .) views.
    """
    origins, rotations, x_after = _chain_cm(params, theta)
    n1 = x_after.shape[0]
    p = origins[-1]
    jac = np.empty((5 * n1, 3, p.shape[1]))
    for j in range(n1):
        z_prev = rotations[j, 2]
        xp = x_after[j]
        base = 5 * j
        _cross_cm(z_prev, p - origins[j], jac[base])
        jac[base + 1] = z_prev
        jac[base + 2] = xp
        r_j = p - origins[j + 1]
        _cross_cm(xp, r_j, jac[base + 3])
        _cross_cm(rotations[j + 1, 1], r_j, jac[base + 4])
    d_params = jac.transpose(2, 1, 0)
    d_theta = d_params[:, :, 5 : 5 * n1 : 5]  # joint j acts like gamma_j
    return TipJacobian(tip=p.T, d_params=d_params, d_theta=d_theta)


def rotation_error(r_target: FloatArray, r: FloatArray) -> FloatArray:
    """(m, 3) small-angle rotation vector taking ``r`` to ``r_target`` (both (m, 3, 3)).

    Uses 0.5 * sum_k (r_k x t_k), exact to first order and zero only at equality.
    """
    out = np.zeros(r.shape[:-2] + (3,))
    for k in range(3):
        out += _cross(r[..., :, k], r_target[..., :, k])
    return 0.5 * out
