"""The open-loop point model's geometry (``planecal.identification.points``): which
parameters it defines and frees, its instrument frame, and its loop function.

Everything here depends on the model alone, not on a problem or a solver, so the point
simulator (``planecal.data.pointsim``) and the cross-check use it without the identification.
Units: mm and rad.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import (
    joint_trig,
    tip_jacobian,
    tip_jacobian_columns,
    tip_position,
)
from planecal.core.model import Model

FloatArray = npt.NDArray[np.float64]

BASE_NAMES = ("gamma0", "d0", "a0", "alpha0", "beta0", "gamma1")
"""The six instrument-frame parameters (coordinates of frame 0 in the working frame W)."""


def point_defined_names(model: Model) -> tuple[str, ...]:
    """Structurally defined (zero) parameters of the point model, in model order.

    ``d1`` (O_0 at the foot of the common normal x_1 on axis 1, as for the plane), ``beta_j``
    of every ``dh`` row and ``d_j`` of every ``hayati`` row j = 1..n-1, and ``alpha_n``,
    ``beta_n`` (the marker is a point: the end frame's orientation plays no role).
    Row 0 and ``gamma1`` are never defined: together they are the 6-DOF instrument frame.
    """
    n = model.n_joints
    out = {"d1", f"alpha{n}", f"beta{n}"}
    for j in range(1, n):
        out.add(f"beta{j}" if model.conventions[j] == "dh" else f"d{j}")
    return tuple(nm for nm in model.names if nm in out)


def point_free_names(model: Model, fixed: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Free parameters of the point model once ``fixed`` are held (27 for the PUMA)."""
    hold = set(fixed) | set(point_defined_names(model))
    return tuple(nm for nm in model.names if nm not in hold)


def base_transform(model: Model) -> FloatArray:
    """(4, 4) transform of row 0 (frame -1 from frame 0, without gamma1), mm."""
    return _chain_transform(model.params[:1])


def _chain_transform(rows: FloatArray) -> FloatArray:
    """(4, 4) product of rows [gamma, d, a, alpha, beta] at theta = 0."""
    T = np.eye(4)
    for gamma, d, a, alpha, beta in rows:
        cg, sg, ca, sa, cb, sb = (np.cos(gamma), np.sin(gamma), np.cos(alpha), np.sin(alpha),
                                  np.cos(beta), np.sin(beta))
        rz = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1.0]])
        rx = np.array([[1.0, 0, 0], [0, ca, -sa], [0, sa, ca]])
        ry = np.array([[cb, 0, sb], [0, 1.0, 0], [-sb, 0, cb]])
        A = np.eye(4)
        A[:3, :3] = rz @ rx @ ry
        A[:3, 3] = rz @ np.array([a, 0.0, d])
        T = T @ A
    return T


def with_identity_base(model: Model, name: str | None = None) -> Model:
    """Copy of ``model`` with row 0 = 0: frame -1 is frame 0 (tips in the robot base frame)."""
    vec = model.vector.copy()
    vec[:5] = 0.0
    return model.with_vector(vec, name=name)


def rigid_fit(src: FloatArray, dst: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Closed-form least-squares rigid transform (Kabsch/Umeyama, no scale).

    Finds R (3, 3) proper rotation and t (3,) minimising sum |dst_i - (R src_i + t)|^2.
    ``src``, ``dst`` : (m, 3) with m >= 3 non-collinear points, mm.
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    s = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, s]) @ U.T
    return R, cd - R @ cs


def initial_instrument_frame(model: Model, theta: FloatArray, points: FloatArray) -> FloatArray:
    """(4, 4) instrument-from-frame-0 transform of the rigid fit of model tips to ``points``.

    ``model`` gives the tips in frame 0 (row 0 ignored); ``theta`` (m, n) rad; ``points``
    (m, 3) mm in the instrument frame. The user never supplies this guess.
    """
    p0 = tip_position(with_identity_base(model).params, theta)
    R, t = rigid_fit(p0, points)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def point_loop(model: Model, instrument_from_working: FloatArray,
               columns: npt.ArrayLike | None = None):
    """Loop function g(phi, theta) -> (marker in I (m,3), K (m,3,N_all), Jq (m,3,n)).

    ``columns`` (N,) int, optional: K holds only these parameters' columns, (m, 3, N) (a
    fit's free parameters: ``solver.LoopProblem.k_free_only``).
    """
    shape = model.params.shape
    T = np.asarray(instrument_from_working, dtype=float)
    cols = None if columns is None else np.asarray(columns, dtype=np.intp)
    # the cos/sin of the last readings: a fit evaluates the same readings at every step
    last: list[tuple[FloatArray, tuple[FloatArray, FloatArray]]] = []

    def g(phi: FloatArray, theta: FloatArray):
        # the chain starts at the instrument frame: tip and Jacobians come out in I
        params = phi.reshape(shape)
        if cols is None:
            tj = tip_jacobian(params, theta, base=T)
        else:
            if not (last and np.array_equal(last[0][0], theta)):
                last[:] = [(np.array(theta, dtype=float), joint_trig(theta))]
            tj = tip_jacobian_columns(params, theta, cols, base=T, trig=last[0][1])
        return tj.tip, tj.d_params, tj.d_theta

    return g
