"""Several planes: the reference plane carries frame -1, every other plane adds 3 parameters.

The reference plane is p_z = 0 of frame -1 (the paper's definition). Plane k is
``n_k . p = e_k`` in frame -1, with the unit normal written about its start value n0_k as

    n_k(u, v) = (n0_k + u t1_k + v t2_k) / sqrt(1 + u^2 + v^2)

where (t1_k, t2_k) are unit tangents of n0_k. Its parameters are named ``<label>.u``,
``<label>.v`` (rad, a tilt of the normal) and ``<label>.e`` (mm, the offset). A plane known
to be parallel to the reference has n_k = (0, 0, 1) with u and v defined (zero); a known
offset (the separation from the reference plane, signed along its normal) fixes e and gives
the scale, so that no link length needs fixing.

A ball probe: the modelled point is the ball's centre, so each plane's offset includes the
ball radius (and the reference plane is the surface moved by the radius towards the robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import (
    plane_distance_rows,
    plane_distances,
    plane_normal_equations,
    tip_jacobian,
)
from planecal.core.solver import RowLoop

FloatArray = npt.NDArray[np.float64]
PLANE_KINDS = ("u", "v", "e")


@dataclass(frozen=True)
class PlaneSpec:
    """A non-reference plane.

    Attributes
    ----------
    label : str
        The ``plane`` value of its touches.
    normal : (3,)
        Start value of the unit normal in frame -1.
    offset : float
        Start value of e (mm): n . p = e on the plane.
    parallel : bool
        Known to be parallel to the reference plane: the normal is (0, 0, 1), u = v = 0.
    offset_known : float or None
        Known offset e (mm). Fixes the scale.
    """

    label: str
    normal: FloatArray
    offset: float
    parallel: bool = False
    offset_known: float | None = None

    def names(self) -> tuple[str, str, str]:
        return tuple(f"{self.label}.{k}" for k in PLANE_KINDS)  # type: ignore[return-value]

    def defined(self) -> tuple[str, ...]:
        """u and v of a parallel plane are structurally zero."""
        return (f"{self.label}.u", f"{self.label}.v") if self.parallel else ()

    def held(self) -> tuple[str, ...]:
        return (f"{self.label}.e",) if self.offset_known is not None else ()

    def start(self) -> FloatArray:
        e = self.offset if self.offset_known is None else self.offset_known
        return np.array([0.0, 0.0, float(e)])

    def base_normal(self) -> FloatArray:
        n = np.array([0.0, 0.0, 1.0]) if self.parallel else np.asarray(self.normal, float)
        return n / np.linalg.norm(n)


def tangents(n0: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit tangents of the unit vector n0, right-handed (t1, t2, n0)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n0[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(a, n0)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n0, t1)


def normal_of(spec: PlaneSpec, u: float, v: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Unit normal n(u, v) and its derivatives dn/du, dn/dv, each (3,)."""
    n0 = spec.base_normal()
    t1, t2 = tangents(n0)
    w = n0 + u * t1 + v * t2
    s = np.sqrt(1 + u * u + v * v)
    n = w / s
    return n, (t1 - n * u / s) / s, (t2 - n * v / s) / s


def is_plane_param(name: str) -> bool:
    head, dot, kind = name.rpartition(".")
    return bool(dot) and bool(head) and kind in PLANE_KINDS


def multi_plane_loop(params_shape: tuple[int, int], plane_of: npt.NDArray[np.intp],
                     specs: tuple[PlaneSpec, ...]):
    """Loop function for ``solver.LoopProblem`` with several planes.

    ``phi_all`` = [robot vector (5(n+1)), u, v, e of each spec]. ``plane_of`` (m,) is 0 for
    the reference plane and k for ``specs[k - 1]``.
    g = p_z on the reference plane, n_k . p - e_k on plane k.
    """
    n_robot = params_shape[0] * params_shape[1]
    K_planes = len(specs)

    def geometry(phi: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(normals (P, 3), offsets (P,), d normal / d (u, v) (P, 2, 3)) at phi."""
        normals = np.zeros((K_planes + 1, 3))
        normals[0] = (0.0, 0.0, 1.0)
        offsets = np.zeros(K_planes + 1)
        dn = np.zeros((K_planes + 1, 2, 3))
        for k, spec in enumerate(specs, start=1):
            u, v, e = phi[n_robot + 3 * (k - 1): n_robot + 3 * k]
            normals[k], dn[k, 0], dn[k, 1] = normal_of(spec, u, v)
            offsets[k] = e
        return normals, offsets, dn

    def g(phi: FloatArray, theta: FloatArray):
        m = theta.shape[0]
        normals, offsets, dn = geometry(phi)
        fused = plane_distance_rows(phi[:n_robot].reshape(params_shape), theta, normals,
                                    offsets, dn, plane_of, np.zeros(m))
        if fused is not None:  # the numba kernel: the distance rows directly
            rows, r = fused
            n1 = params_shape[0]
            return r[:, None], rows[:, None, :], rows[:, None, 5:5 * n1:5]  # joint j: gamma_j
        tj = tip_jacobian(phi[:n_robot].reshape(params_shape), theta)
        nk = normals[plane_of]  # (m, 3)
        out = np.einsum("mc,mc->m", nk, tj.tip) - offsets[plane_of]
        K = np.zeros((m, 1, n_robot + 3 * K_planes))
        K[:, 0, :n_robot] = np.einsum("mc,mcn->mn", nk, tj.d_params)
        for k in range(1, K_planes + 1):
            on = plane_of == k
            base = n_robot + 3 * (k - 1)
            K[on, 0, base] = tj.tip[on] @ dn[k, 0]
            K[on, 0, base + 1] = tj.tip[on] @ dn[k, 1]
            K[on, 0, base + 2] = -1.0
        Jq = np.einsum("mc,mcn->mn", nk, tj.d_theta)[:, None, :]
        return out[:, None], K, Jq

    def normal(phi: FloatArray, theta: FloatArray, y: FloatArray, block: int):
        return plane_normal_equations(phi[:n_robot].reshape(params_shape), theta,
                                      *geometry(phi), plane_of, y, block)

    def distance_rows(phi: FloatArray, theta: FloatArray, y: FloatArray):
        return plane_distance_rows(phi[:n_robot].reshape(params_shape), theta,
                                   *geometry(phi), plane_of, y)

    def distances(phi: FloatArray, theta: FloatArray) -> FloatArray:
        normals, offsets, _ = geometry(phi)
        return plane_distances(phi[:n_robot].reshape(params_shape), theta, normals, offsets,
                               plane_of)[:, None]

    return RowLoop(g, lambda a, b: multi_plane_loop(params_shape, plane_of[a:b], specs),
                   normal, distance_rows, distances)


def fit_plane_points(points: FloatArray) -> tuple[FloatArray, float, float]:
    """Least-squares plane through (m, 3) points: unit normal, offset e (n . p = e), RMS (mm)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[-1]
    d = (points - c) @ n
    return n, float(n @ c), float(np.sqrt(np.mean(d * d)))
