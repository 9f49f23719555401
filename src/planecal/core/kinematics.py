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

With ``base`` (a (4, 4) rigid transform from frame -1 to another frame), ``tip_position``,
``tip_jacobian`` and ``tip_jacobian_z`` start the chain at that frame's axes and origin
instead of the identity and 0: every position and derivative comes out in the other frame.

Kernels: ``tip_position``, ``tip_jacobian`` and ``tip_jacobian_z`` run on numpy (blocked over
poses, vectorised; the tested fallback) or on a compiled numba kernel
(``planecal.core._numba_kernel``: one loop over poses, the chain in registers; ``pip install
'planecal[fast]'``), same formulas, same numbers to rounding. ``PLANECAL_KERNEL`` chooses:
``auto`` (default: numba when it imports and the problem is large, else numpy), ``numpy``
or ``numba``; it is read at every call. In ``auto`` numba is imported at the first call
with at least ``AUTO_NUMBA_POSES`` poses (importing it and loading the compiled kernels
costs ~0.5 s, more than it saves on smaller problems), and then used for every call.
``kernel_name()`` says which kernel runs, ``use_kernel(name)`` sets one for a ``with``
block. ``chain`` is numpy only.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from types import ModuleType
from typing import cast

import numpy as np
import numpy.typing as npt

from planecal.errors import InputError

FloatArray = npt.NDArray[np.float64]

KERNEL_ENV = "PLANECAL_KERNEL"
"""The environment variable that chooses the kernel: auto, numpy or numba."""

_NOT_INSTALLED = (f"{KERNEL_ENV}=numba but numba is not installed: pip install "
                  f"'planecal[fast]' or unset {KERNEL_ENV}")


def _requested_kernel(value: str | None) -> str:
    """The kernel a ``PLANECAL_KERNEL`` value asks for: "auto" (also unset or empty),
    "numpy" or "numba" (case and surrounding blanks ignored); InputError otherwise."""
    choice = (value or "auto").strip().lower() or "auto"
    if choice not in ("auto", "numpy", "numba"):
        raise InputError(f"{KERNEL_ENV}={value!r} is not a kernel: use auto, numpy or numba "
                         f"(or unset {KERNEL_ENV})")
    return choice


AUTO_NUMBA_POSES = 50_000
"""``PLANECAL_KERNEL=auto``: the first call with this many poses loads numba (~0.5 s once per
process; about 0.5 us saved per pose and evaluation, and a calibration evaluates its
touches ~30 times: 50,000 touches recoup it). Smaller calls run on numpy until then."""

_NUMBA_LOCK = threading.Lock()
_NUMBA: list[tuple[ModuleType | None, str]] = []
"""Filled once, by the first call that asks for numba: (the kernel module, "") or (None, why
it is not available)."""


def _import_numba_kernel() -> tuple[ModuleType | None, str]:
    if importlib.util.find_spec("numba") is None:
        return None, _NOT_INSTALLED
    try:
        with warnings.catch_warnings():
            # numba's warnings while it compiles the kernels or loads them from its cache
            # (e.g. a cache folder it cannot write) are about numba, not the user's data
            warnings.simplefilter("ignore")
            # the optional numba kernel: imports numba (~0.4 s), so only at first use
            from planecal.core import _numba_kernel
    except ImportError as exc:
        return None, (f"{KERNEL_ENV}=numba but numba does not import ({exc}): reinstall it "
                      f"with pip install 'planecal[fast]' or unset {KERNEL_ENV}")
    return _numba_kernel, ""


def _numba_kernel() -> tuple[ModuleType | None, str]:
    """The compiled kernel module, imported (and compiled or loaded from numba's cache) at
    the first call, or None and the reason."""
    if not _NUMBA:
        with _NUMBA_LOCK:
            if not _NUMBA:
                _NUMBA.append(_import_numba_kernel())
    return _NUMBA[0]


def _kernel(poses: int | None = None) -> ModuleType | None:
    """The numba kernel module when ``PLANECAL_KERNEL`` selects it, None for numpy
    (``auto``: numba once loaded, or for a call of at least ``AUTO_NUMBA_POSES`` poses;
    ``poses`` None counts as large)."""
    requested = _requested_kernel(os.environ.get(KERNEL_ENV))
    if requested == "numpy":
        return None
    if requested == "auto" and not _NUMBA and poses is not None and poses < AUTO_NUMBA_POSES:
        return None
    module, reason = _numba_kernel()
    if module is None and requested == "numba":
        raise InputError(reason)
    return module


def numba_loaded() -> bool:
    """True once this process has loaded the numba kernel (its parallel kernels start
    OpenMP threads: a process forked from it must not run them, ``design.parallel``)."""
    return bool(_NUMBA) and _NUMBA[0][0] is not None


def kernel_name() -> str:
    """"numba" or "numpy": the kernel ``tip_position``, ``tip_jacobian`` and
    ``tip_jacobian_z`` run on now (``PLANECAL_KERNEL``; see the module docstring).

    Raises InputError for a bad ``PLANECAL_KERNEL`` or ``numba`` without numba. In auto mode
    the first call imports numba to see whether it works (~0.4 s).
    """
    return "numpy" if _kernel() is None else "numba"


@contextlib.contextmanager
def use_kernel(name: str) -> Iterator[None]:
    """Run the ``with`` block on kernel ``name`` ("numpy", "numba" or "auto").

    Sets ``PLANECAL_KERNEL`` for the block (processes started in it inherit it) and restores
    it after; process-wide, so not for threads choosing different kernels at once. Raises
    InputError at entry for an unknown name or "numba" without numba.
    """
    _requested_kernel(name)
    old = os.environ.get(KERNEL_ENV)
    os.environ[KERNEL_ENV] = name
    try:
        kernel_name()
        yield
    finally:
        if old is None:
            os.environ.pop(KERNEL_ENV, None)
        else:
            os.environ[KERNEL_ENV] = old


def _check_inputs(params: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``params`` (n+1, 5) and ``theta`` (m, n) (one pose (n,) allowed) as float arrays."""
    params = np.asarray(params, dtype=float)
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    m, n = theta.shape
    if params.shape != (n + 1, 5):
        raise ValueError(f"params shape {params.shape} does not fit theta with {n} joints")
    return params, theta


def _base_columns(base: FloatArray | None) -> FloatArray | None:
    """``base[:3]`` (3, 4): the axes x, y, z and origin of frame -1 in the output frame;
    None for the default (frame -1 itself). ValueError unless (4, 4) finite and rigid."""
    if base is None:
        return None
    b = np.asarray(base, dtype=float)
    if b.shape != (4, 4):
        raise ValueError(f"base must be a (4, 4) rigid transform, got shape {b.shape}")
    return _checked_base_columns(b.tobytes())  # a fit passes the same base at every call


@functools.lru_cache(maxsize=16)
def _checked_base_columns(key: bytes) -> FloatArray:
    """``_base_columns`` of the (4, 4) float64 transform with these bytes, checked once."""
    b = np.frombuffer(key).reshape(4, 4)  # read-only
    rot = b[:3, :3]
    if not (np.isfinite(b).all() and np.abs(rot.T @ rot - np.eye(3)).max() < 1e-9
            and np.linalg.det(rot) > 0 and np.abs(b[3] - [0.0, 0.0, 0.0, 1.0]).max() < 1e-12):
        raise ValueError("base must be a (4, 4) rigid transform: finite, base[:3, :3] a "
                         "rotation (orthonormal to 1e-9, det +1), last row [0, 0, 0, 1]")
    return cast(FloatArray, np.ascontiguousarray(b[:3]))


_IDENTITY_COLUMNS = np.eye(3, 4)
_IDENTITY_COLUMNS.setflags(write=False)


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


def tip_position(params: FloatArray, theta: FloatArray,
                 base: FloatArray | None = None) -> FloatArray:
    """(m, 3) tip positions, mm.

    Parameters
    ----------
    params : (n+1, 5)
        Rows ``[gamma, d, a, alpha, beta]``, mm and rad.
    theta : (m, n)
        Joint readings, rad (one pose (n,) is taken as (1, n)).
    base : (4, 4), optional
        Rigid transform (mm) from frame -1 to the frame the tip is wanted in: the result is
        ``base[:3, :3] @ tip + base[:3, 3]`` of the default, which is in frame -1.
    """
    params, theta = _check_inputs(params, theta)
    cols = _base_columns(base)
    m, n = theta.shape
    kernel = _kernel(theta.shape[0])
    if kernel is not None:
        out = np.empty((m, 3))
        kernel.tip(params, np.ascontiguousarray(theta),
                   _IDENTITY_COLUMNS if cols is None else cols, out)
        return out
    rots = _rx_ry_all(params)
    tip = np.empty((3, m))  # returned as its (m, 3) transpose, the layout callers had
    w = _work(n + 1, max(1, min(m, _BLOCK)), cols)
    gam = params[1:, 0][:, None]
    for b0 in range(0, m, w.B):  # blocks of poses (cache), not poses
        b1 = min(b0 + w.B, m)
        if b1 - b0 != w.B:
            w = _work(n + 1, b1 - b0, cols)
        psi = theta.T[:, b0:b1] + gam
        _fk_block(params, rots, np.cos(psi), np.sin(psi), w)
        tip[:, b0:b1] = w.R[n + 1, 3]
    return tip.T


@dataclass(frozen=True)
class TipJacobian:
    """Tip position and its derivatives at m poses.

    Attributes
    ----------
    tip : (m, 3)
        Tip in frame -1 (or the ``base`` frame), mm.
    d_params : (m, 3, 5(n+1))
        d tip / d parameter, in the order of ``Model.names`` (mm/mm or mm/rad), in the same
        frame as ``tip``. C-contiguous on the numba kernel, a transposed view on numpy.
    d_theta : (m, 3, n)
        d tip / d joint reading, mm/rad: the view ``d_params[:, :, 5::5]`` (joint j acts
        like gamma_j).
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


_BLOCK = 1024
"""Poses per block of the blocked FK + Jacobian: the block's work arrays (every frame, ~75
(3, B) arrays, ~1.8 MB at B = 1024) stay in a core's L2 cache."""


def _rx_ry_all(params: FloatArray) -> FloatArray:
    """(n+1, 3, 3) ``_rx_ry(alpha_j, beta_j)`` of every row, in one vectorised step.

    The closed form of Rx Ry: each entry is the single nonzero product of the 3x3 matmul,
    so the values are those of ``_rx_ry`` (up to the sign of a zero).
    """
    ab = params[:, 3:5]
    (ca, cb), (sa, sb) = np.cos(ab).T, np.sin(ab).T
    out = np.empty((ab.shape[0], 9))  # filled column by column: no stack of 9 arrays
    out[:, 0], out[:, 1], out[:, 2] = cb, 0.0, sb
    out[:, 3], out[:, 4], out[:, 5] = sa * sb, ca, -sa * cb
    out[:, 6], out[:, 7], out[:, 8] = -(ca * sb), sa, ca * cb
    return out.reshape(-1, 3, 3)


_WORK = threading.local()


def _work(n1: int, B: int, base: FloatArray | None) -> _Work:
    """The work arrays for (n1, B), kept per thread (fresh ones would page-fault on every
    call: ~1 MB at B = 1000, a good part of the cost of a small call), with frame -1 set to
    ``base`` ((3, 4) columns x, y, z, o; None = identity at 0) on every call: the arrays
    are reused (``at_identity`` saves rewriting the identity)."""
    cache = getattr(_WORK, "cache", None)
    if cache is None:
        cache = _WORK.cache = {}
    w = cache.get((n1, B))
    if w is None:
        if len(cache) > 8:
            cache.clear()
        w = cache[(n1, B)] = _Work(n1, B)
    if base is not None:
        w.R[0] = base.T[:, :, None]
        w.at_identity = False
    elif not w.at_identity:
        w.R[0] = _IDENTITY_COLUMNS.T[:, :, None]
        w.at_identity = True
    return w


class _Work:
    """Preallocated work arrays of one block of B poses (reused across blocks and calls).

    Every frame of the block is kept, so the Jacobian reads them in place (no copies):
    ``R[j] = [x, y, z, o]`` of frame j-1 (R[0] frame -1: the identity at 0, or the base
    frame; ``_work`` sets it for every call), ``G[j] = [x', y', z]``
    of row j after its Rz factor. Views: ``Z = R[:-1, 2]`` (z_{j-1}), ``X = G[:, 0]`` (x'_j),
    ``Y = R[1:, 1]`` (y_j), ``O = R[:, 3]`` (o_{j-1}).
    """

    def __init__(self, n1: int, B: int):
        self.B = B
        self.R = np.empty((n1 + 1, 4, 3, B))
        self.G = np.empty((n1, 3, 3, B))
        self.R[0] = _IDENTITY_COLUMNS.T[:, :, None]
        self.at_identity = True  # R[0] holds the identity at 0 (else a base frame)
        self.t2 = np.empty((2, 3, B))
        self.tmp = np.empty((n1, B))
        self.D = np.empty((n1, 3, B))  # p - o_{j-1}, then p - o_j
        self.Z, self.X, self.Y, self.O = self.R[:-1, 2], self.G[:, 0], self.R[1:, 1], self.R[:, 3]
        R, G, t2 = self.R, self.G, self.t2
        # per row, the views _fk_block works on (made once: indexing costs as much as a call)
        self.views = [(R[j, 0:2], R[j, 1::-1], G[j, 0:2], G[j, 0], G[j, 1], G[j, 2], R[j, 2],
                       R[j, 3], R[j + 1, 3], G[j].reshape(3, -1), R[j + 1, :3].reshape(3, -1))
                      for j in range(n1)]
        self.t20, self.t21 = t2[0], t2[1]


def _fk_block(params: FloatArray, rots: FloatArray, c_all: FloatArray, s_all: FloatArray,
              w: _Work) -> None:
    """Forward kinematics of one block of B poses: every frame into ``w`` (see ``_Work``).

    ``c_all``, ``s_all`` (n, B) cos/sin of theta + gamma of rows 1..n. The arithmetic is that
    of ``_chain_cm`` operation for operation (same rounding); 10 numpy calls per row.
    """
    t2, t, t1 = w.t2, w.t20, w.t21
    mul, add, sub = np.multiply, np.add, np.subtract
    rows = params[:, :3].tolist()
    c0, s0 = np.cos(params[0, 0]), np.sin(params[0, 0])
    for j, (xy, yx, gxy, xp, yp, gz, z, o_prev, o, g2, r2) in enumerate(w.views):
        _, d, a = rows[j]
        if j > 0:
            c, s = c_all[j - 1], s_all[j - 1]
        else:
            c, s = c0, s0
        # x' = c x + s y, y' = c y - s x
        mul(c, xy, gxy)
        mul(s, yx, t2)
        add(xp, t, xp)
        sub(yp, t1, yp)
        gz[...] = z
        # o_j = (o_{j-1} + a x') + d z
        mul(a, xp, t)
        add(o_prev, t, o)
        mul(d, z, t)
        add(o, t, o)
        # R_j = [x' y' z] Rx(alpha) Ry(beta): one (3, 3) x (3, 3B) product
        np.matmul(rots[j].T, g2, r2)


def _cross_rows(u: FloatArray, v: FloatArray, out: FloatArray, tmp: FloatArray,
                comps: tuple[int, ...]) -> None:
    """Components ``comps`` of u x v for (n1, 3, B) arrays into ``out`` (n1, len(comps), B),
    operation for operation as ``_cross_cm``."""
    for k, c in enumerate(comps):
        i, j = (c + 1) % 3, (c + 2) % 3
        np.multiply(u[:, i], v[:, j], out=out[:, k])
        np.multiply(u[:, j], v[:, i], out=tmp)
        out[:, k] -= tmp


_COMPS = {(0, 1, 2): np.arange(3), (2,): np.array([2])}
for _c in _COMPS.values():
    _c.setflags(write=False)


def _tip_jacobian_cm(params: FloatArray, theta: FloatArray,
                     comps: tuple[int, ...] = (0, 1, 2),
                     base: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Tip (3, m) and Jacobian rows ``comps``, (5(n+1), len(comps), m), component-major
    (``base``: see ``tip_position``).

    numpy: blocked over poses (``_BLOCK``) so the work arrays stay in cache; vectorised over
    poses within a block and over the n+1 rows for the Jacobian columns. numba: one loop over
    poses into pose-major (m, 3) and (m, len(comps), 5(n+1)) arrays, returned as transposed
    views.
    """
    params, theta = _check_inputs(params, theta)
    cols = _base_columns(base)
    m, n = theta.shape
    n1 = n + 1
    nc = len(comps)
    kernel = _kernel(theta.shape[0])
    if kernel is not None:
        tip_pm = np.empty((m, 3))
        jac_pm = np.empty((m, nc, 5 * n1))
        c = _COMPS.get(comps)
        kernel.tip_jacobian(params, np.ascontiguousarray(theta),
                            _IDENTITY_COLUMNS if cols is None else cols,
                            np.array(comps, dtype=np.int64) if c is None else c, tip_pm, jac_pm)
        return tip_pm.T, jac_pm.transpose(2, 1, 0)
    rots = _rx_ry_all(params)
    tip = np.empty((3, m))
    jac = np.empty((5 * n1, nc, m))
    J4 = jac.reshape(n1, 5, nc, m)
    w = _work(n1, max(1, min(m, _BLOCK)), cols)
    psi_t = theta.T  # (n, m) view
    gam = params[1:, 0][:, None]
    cc = slice(None) if list(comps) == [0, 1, 2] else list(comps)
    for b0 in range(0, m, w.B):  # blocks of poses (cache), not poses
        b1 = min(b0 + w.B, m)
        if b1 - b0 != w.B:  # the last, shorter block
            w = _work(n1, b1 - b0, cols)
        psi = psi_t[:, b0:b1] + gam
        _fk_block(params, rots, np.cos(psi), np.sin(psi), w)
        O, Z, X, Y, D, t = w.O, w.Z, w.X, w.Y, w.D, w.tmp
        p = O[n1]
        tip[:, b0:b1] = p
        Jb = J4[:, :, :, b0:b1]
        Jb[:, 1] = Z[:, cc]
        Jb[:, 2] = X[:, cc]
        np.subtract(p, O[:n1], out=D)
        _cross_rows(Z, D, Jb[:, 0], t, comps)
        np.subtract(p, O[1:], out=D)
        _cross_rows(X, D, Jb[:, 3], t, comps)
        _cross_rows(Y, D, Jb[:, 4], t, comps)
    return tip, jac


def tip_jacobian(params: FloatArray, theta: FloatArray,
                 base: FloatArray | None = None) -> TipJacobian:
    """Tip position with analytic Jacobians w.r.t. every parameter and joint.

    Parameters
    ----------
    params : (n+1, 5)
        Rows ``[gamma, d, a, alpha, beta]``, mm and rad.
    theta : (m, n)
        Joint readings, rad.
    base : (4, 4), optional
        Rigid transform (mm) from frame -1 to the output frame: ``tip`` is then
        ``base[:3, :3] @ tip + base[:3, 3]`` and ``d_params``, ``d_theta`` are rotated by
        ``base[:3, :3]``. Default: frame -1.

    Returns a ``TipJacobian`` (shapes there).
    """
    tip, jac = _tip_jacobian_cm(params, theta, base=base)
    n1 = jac.shape[0] // 5
    d_params = jac.transpose(2, 1, 0)
    d_theta = d_params[:, :, 5 : 5 * n1 : 5]  # joint j acts like gamma_j
    return TipJacobian(tip=tip.T, d_params=d_params, d_theta=d_theta)


def joint_trig(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(cos theta, sin theta), each (m, n) C-contiguous and read-only: the ``trig`` of
    ``tip_jacobian_columns`` (``theta`` (m, n) rad)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    c, s = np.ascontiguousarray(np.cos(theta)), np.ascontiguousarray(np.sin(theta))
    c.setflags(write=False)
    s.setflags(write=False)
    return c, s


def tip_jacobian_columns(params: FloatArray, theta: FloatArray, columns: npt.ArrayLike,
                         base: FloatArray | None = None,
                         trig: tuple[FloatArray, FloatArray] | None = None) -> TipJacobian:
    """``tip_jacobian`` with only the parameter columns ``columns`` of ``d_params``.

    ``columns`` (N,) int: indices into the 5(n+1) parameters (``Model.names`` order), e.g.
    the free parameters of a fit. ``d_params`` is (m, 3, N), ``d_theta`` (m, 3, n) as in
    ``tip_jacobian`` (mm/mm, mm/rad); same numbers. The numba kernel computes and writes only
    these columns (a fit reads them every iteration); the numpy path selects them.
    ``trig``: ``joint_trig(theta)`` when the caller holds it (a fit evaluates the same
    readings at every step): the numba kernel then makes no transcendental call per pose
    (cos/sin of theta + gamma by the angle sum: equal to the direct values to an ulp).
    """
    params, theta = _check_inputs(params, theta)
    n1 = params.shape[0]
    cols = np.asarray(columns, dtype=np.int64).reshape(-1)
    if cols.size and (cols.min() < 0 or cols.max() >= 5 * n1):
        raise ValueError(f"columns must lie in 0..{5 * n1 - 1}, got {cols.min()}..{cols.max()}")
    kernel = _kernel(theta.shape[0])
    if kernel is None:
        tj = tip_jacobian(params, theta, base)
        return TipJacobian(tip=tj.tip, d_params=tj.d_params[:, :, cols], d_theta=tj.d_theta)
    base_cols = _base_columns(base)
    m = theta.shape[0]
    tip_pm = np.empty((m, 3))
    jac = np.empty((m, 3, cols.size))
    joint = np.empty((m, 3, n1 - 1))
    ct, st = joint_trig(theta) if trig is None else trig
    if ct.shape != theta.shape or st.shape != theta.shape:
        raise ValueError(f"trig has shapes {ct.shape}, {st.shape}; theta {theta.shape}")
    kernel.tip_jacobian_columns(params, np.ascontiguousarray(theta), ct, st,
                                _IDENTITY_COLUMNS if base_cols is None else base_cols,
                                _COMPS[(0, 1, 2)], cols, tip_pm, jac, joint)
    return TipJacobian(tip=tip_pm, d_params=jac, d_theta=joint)


def tip_jacobian_z(params: FloatArray, theta: FloatArray,
                   base: FloatArray | None = None) -> TipJacobian:
    """``tip_jacobian`` with only the z row of the derivatives (the plane distance p_z).

    ``tip`` is the full (m, 3) tip, mm; ``d_params`` (m, 1, 5(n+1)) and ``d_theta`` (m, 1, n)
    are ``tip_jacobian(...).d_params[:, 2:3]`` and ``.d_theta[:, 2:3]``, bit for bit (on the
    same kernel), at a third of the cost. With ``base``: z of the base frame.
    """
    tip, jac = _tip_jacobian_cm(params, theta, (2,), base)
    n1 = jac.shape[0] // 5
    d_params = jac.transpose(2, 1, 0)
    return TipJacobian(tip=tip.T, d_params=d_params, d_theta=d_params[:, :, 5 : 5 * n1 : 5])


def plane_normal_equations(params: FloatArray, theta: FloatArray, normals: FloatArray,
                           offsets: FloatArray, dnormals: FloatArray,
                           plane_of: npt.NDArray[np.intp], y: FloatArray, block: int
                           ) -> tuple[FloatArray, FloatArray, float, FloatArray] | None:
    """The normal equations of plane touches on the numba kernel, ``block`` touches
    at a time (``_numba_kernel.plane_normal``: each kernel block of ``POSE_BLOCK`` touches
    sums its own rows, on both cores; no (m, N) Jacobian in memory); None when the kernel in
    use is numpy (the caller then sums ``tip_jacobian`` blocks itself).

    Parameters
    ----------
    params : (n+1, 5) rows [gamma, d, a, alpha, beta], mm and rad
    theta : (m, n) joint readings, rad
    normals : (P, 3) unit normal of each plane in frame -1 (plane 0: the reference)
    offsets : (P,) mm, n_k . p = e_k on plane k
    dnormals : (P, 2, 3) d n_k / d u_k and d n_k / d v_k (row 0 unused)
    plane_of : (m,) the plane of each touch
    y : (m,) the measured distance of each touch (0), mm
    block : touches per call of the kernel, rounded down to whole kernel blocks (at least
        one): the caller's block size (a fit's ``solver.BLOCK_ROWS``)

    Returns (G (N_all, N_all), t (N_all,), ee, e (m,)): G = sum k k^T, t = sum k e,
    ee = sum e^2, e = n . p - e_k - y, with k the row of d e / d phi over every parameter
    (5(n+1) robot columns in ``Model.names`` order, then u, v, e of planes 1..P-1).
    """
    params, theta = _check_inputs(params, theta)
    kernel = _kernel(theta.shape[0])
    if kernel is None:
        return None
    m = theta.shape[0]
    args = _PlaneArgs.of(params, theta, normals, offsets, dnormals, plane_of, y)
    G = np.zeros((args.N, args.N))
    t = np.zeros(args.N)
    e = np.empty(m)
    pb = kernel.POSE_BLOCK
    block = max(pb, block // pb * pb)  # whole kernel blocks
    nb = -(-min(m, block) // pb)
    g_b, t_b = np.empty((nb, args.N, args.N)), np.empty((nb, args.N))
    for a in range(0, m, block):
        b = min(a + block, m)
        used = -(-(b - a) // pb)
        args.normal(kernel, a, b, g_b[:used], t_b[:used], e[a:b])
        G += g_b[:used].sum(axis=0)
        t += t_b[:used].sum(axis=0)
    return G, t, float(e @ e), e


def plane_distance_rows(params: FloatArray, theta: FloatArray, normals: FloatArray,
                        offsets: FloatArray, dnormals: FloatArray,
                        plane_of: npt.NDArray[np.intp], y: FloatArray
                        ) -> tuple[FloatArray, FloatArray] | None:
    """(k (m, N_all), e (m,)): the rows and distances of ``plane_normal_equations`` (same
    arguments) for every touch, by one call of the numba kernel; None on the numpy kernel."""
    params, theta = _check_inputs(params, theta)
    kernel = _kernel(theta.shape[0])
    if kernel is None:
        return None
    args = _PlaneArgs.of(params, theta, normals, offsets, dnormals, plane_of, y)
    k = np.empty((theta.shape[0], args.N))
    e = np.empty(theta.shape[0])
    args.run(kernel, 0, theta.shape[0], k, e)
    return k, e


def plane_distances(params: FloatArray, theta: FloatArray, normals: FloatArray,
                    offsets: FloatArray, plane_of: npt.NDArray[np.intp]) -> FloatArray:
    """(m,) n_k . p - e_k of each plane touch (``plane_normal_equations``' e with y = 0), mm,
    from the tips alone (``tip_position``: a third of the work of the rows, and no (m, N)
    array): the kernel's sum in the kernel's order."""
    tip = tip_position(params, theta)
    nk = np.asarray(normals, dtype=float)[plane_of]
    return (nk[:, 0] * tip[:, 0] + nk[:, 1] * tip[:, 1] + nk[:, 2] * tip[:, 2]
            - np.asarray(offsets, dtype=float)[plane_of])


@dataclass(frozen=True)
class _PlaneArgs:
    """The inputs of ``_numba_kernel.plane_rows`` and ``plane_normal`` as they take them
    (C-contiguous, int64 plane indices, dn/du and dn/dv as (P, 6)), and N_all, the width of
    their rows."""

    params: FloatArray
    theta: FloatArray
    normals: FloatArray
    offsets: FloatArray
    dnormals: FloatArray
    plane_of: npt.NDArray[np.int64]
    y: FloatArray
    zonly: bool  # every normal is frame -1's z: the kernel computes the z row alone
    N: int

    @classmethod
    def of(cls, params: FloatArray, theta: FloatArray, normals: FloatArray,
           offsets: FloatArray, dnormals: FloatArray, plane_of: npt.NDArray[np.intp],
           y: FloatArray) -> _PlaneArgs:
        P = normals.shape[0]
        normals = np.ascontiguousarray(normals, dtype=float)
        return cls(params=params, theta=np.ascontiguousarray(theta), normals=normals,
                   offsets=np.ascontiguousarray(offsets, dtype=float),
                   dnormals=np.ascontiguousarray(dnormals, dtype=float).reshape(P, 6),
                   plane_of=np.ascontiguousarray(plane_of, dtype=np.int64),
                   y=np.ascontiguousarray(y, dtype=float),
                   zonly=bool(np.all(normals == (0.0, 0.0, 1.0))),
                   N=params.size + 3 * (P - 1))

    def run(self, kernel: ModuleType, a: int, b: int, k: FloatArray, e: FloatArray) -> None:
        """The rows (into ``k`` (b - a, N_all)) and distances (``e`` (b - a,)) of touches
        a..b-1."""
        kernel.plane_rows(self.params, self.theta[a:b], _IDENTITY_COLUMNS, self.normals,
                          self.offsets, self.dnormals, self.plane_of[a:b], self.y[a:b], k, e,
                          self.zonly)

    def normal(self, kernel: ModuleType, a: int, b: int, g: FloatArray, t: FloatArray,
               e: FloatArray) -> None:
        """The normal equations of touches a..b-1, per kernel block of ``POSE_BLOCK``
        touches (``g`` (B, N_all, N_all), ``t`` (B, N_all)), and their distances (``e``)."""
        kernel.plane_normal(self.params, self.theta[a:b], _IDENTITY_COLUMNS, self.normals,
                            self.offsets, self.dnormals, self.plane_of[a:b], self.y[a:b], g,
                            t, e, self.zonly)


def rotation_error(r_target: FloatArray, r: FloatArray) -> FloatArray:
    """(m, 3) small-angle rotation vector taking ``r`` to ``r_target`` (both (m, 3, 3)).

    Uses 0.5 * sum_k (r_k x t_k), exact to first order and zero only at equality.
    """
    out = np.zeros(r.shape[:-2] + (3,))
    for k in range(3):
        out += _cross(r[..., :, k], r_target[..., :, k])
    return 0.5 * out
