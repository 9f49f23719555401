"""The compiled (numba) forward kinematics and Jacobian kernels behind ``kinematics``.

Importing this module imports numba (~0.4 s) and compiles the kernels, or loads them from
numba's on-disk cache, so ``kinematics`` imports it at its first call on the numba kernel,
never at ``import planecal``. The kernels compute the quantities of ``kinematics`` (see its
module docstring) with the same formulas in the same order, one pose at a time with the
whole chain in registers, and agree with the numpy path to rounding (~1e-12 relative).

Kernels (compiled eagerly for one signature each; inputs C-contiguous float64, read-only
allowed; outputs preallocated C-contiguous and overwritten):

- ``tip(params (n+1, 5), theta (m, n), base (3, 4), out (m, 3))``
- ``tip_jacobian(params, theta, base, comps (nc,) int64, out_tip (m, 3),
  out_jac (m, nc, 5(n+1)))``: ``out_jac[i, k]`` the Jacobian row of tip component
  ``comps[k]``, columns in the order of ``Model.names``
- ``plane_rows(params, theta, base, normals (P, 3), offsets (P,), dnormals (P, 6),
  plane_of (m,) int64, y (m,), out_k (m, N_all), out_e (m,))``: per plane touch the
  distance r = n . p - e of its plane (out_e = r - y) and its row k = n . dp/dphi over
  every parameter (5(n+1) robot columns, then u, v, e of each non-reference plane:
  p . dn/du, p . dn/dv, -1): the Jacobian of the distances directly, a third of the
  writes of ``tip_jacobian``'s three rows; ``zonly`` (every normal is z): the z row alone
- ``plane_normal(params, theta, base, normals, offsets, dnormals, plane_of, y,
  out_g (B, N_all, N_all), out_t (B, N_all), out_e (m,), zonly)``: ``plane_rows`` summed
  into the normal equations of each block b of ``POSE_BLOCK`` poses (B blocks):
  out_g[b] = K_b^T K_b, out_t[b] = K_b^T e_b, by BLAS within the block's task (both cores,
  and the rows never leave the cache)
- ``tip_jacobian_columns(params, theta, cos_theta, sin_theta (m, n), base, comps, cols (ncol,)
  int64, out_tip, out_jac (m, nc, ncol), out_joint (m, nc, n))``: the columns ``cols`` of
  ``tip_jacobian``'s ``out_jac`` only, and the joint columns (gamma_1..gamma_n) apart; the
  joint angles enter through their cos/sin (a fit computes them once), so cos/sin of
  theta_j + gamma_j is an angle sum (equal to the direct value to an ulp)

``base`` holds the columns x, y, z, o of frame -1 in the output frame (the identity and 0
for the default frame). ``tip`` and ``tip_jacobian`` run blocks of ``POSE_BLOCK`` poses in
parallel (``numba.prange``: both cores at 1e5 poses; the same bits as one thread), and a
call of at most one block in the calling thread alone (a parallel region costs a thread-pool
wake-up, long on a busy machine, for no gain: the small fits of points and their
predictions); ``plane_rows`` and ``plane_normal`` always run the parallel loop (they serve
the large plane fits). Each call
allocates its own scratch arrays: no shared mutable state,
and with ``nogil`` threads can run the kernels concurrently.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

_IN1I = types.Array(types.int64, 1, "C", readonly=True)
_IN2 = types.Array(types.float64, 2, "C", readonly=True)
_IN1 = types.Array(types.float64, 1, "C", readonly=True)
_OUT1 = types.Array(types.float64, 1, "C")
_OUT2 = types.Array(types.float64, 2, "C")
_OUT3 = types.Array(types.float64, 3, "C")


def _compiled(signature, parallel: bool = False):
    """``njit(signature, nogil=True)`` with numba's on-disk cache where it finds a writable
    cache folder (numba raises RuntimeError at decoration where it finds none);
    ``parallel``: the pose blocks of a ``numba.prange`` loop run on all cores."""

    def deco(f):
        try:
            return numba.njit(signature, cache=True, nogil=True, parallel=parallel)(f)
        except RuntimeError:
            return numba.njit(signature, nogil=True, parallel=parallel)(f)

    return deco


POSE_BLOCK = 2048
"""Poses per block of the parallel kernels: each block is one task of the ``prange`` loop,
with its own scratch arrays (every pose is computed alone, so the results do not depend on
the blocks or the threads: the same bits on 1 or 2 cores)."""


@numba.njit(inline="always")
def _base_frame(base):
    """Frame -1 as the tuple (x, y, z, o) of 3-tuples, from the columns of ``base``."""
    return ((base[0, 0], base[1, 0], base[2, 0]), (base[0, 1], base[1, 1], base[2, 1]),
            (base[0, 2], base[1, 2], base[2, 2]), (base[0, 3], base[1, 3], base[2, 3]))


@numba.njit(inline="always")
def _row(frame, c, s, d, a, r):
    """One row of the chain: frame j-1 = (x, y, z, o) -> (x'_j, frame j).

    ``c``, ``s`` cos/sin of theta_j + gamma_j, ``r`` the 9 entries of Rx(alpha_j) Ry(beta_j)
    row-major.
    x' = c x + s y, y' = c y - s x; o_j = (o_{j-1} + a x') + d z; [x y z]_j = [x' y' z] r.
    """
    (x0, x1, x2), (y0, y1, y2), (z0, z1, z2), (o0, o1, o2) = frame
    p0, p1, p2 = c * x0 + s * y0, c * x1 + s * y1, c * x2 + s * y2
    q0, q1, q2 = c * y0 - s * x0, c * y1 - s * x1, c * y2 - s * x2
    o = (o0 + a * p0 + d * z0, o1 + a * p1 + d * z1, o2 + a * p2 + d * z2)
    x = (p0 * r[0] + q0 * r[3] + z0 * r[6], p1 * r[0] + q1 * r[3] + z1 * r[6],
         p2 * r[0] + q2 * r[3] + z2 * r[6])
    y = (p0 * r[1] + q0 * r[4] + z0 * r[7], p1 * r[1] + q1 * r[4] + z1 * r[7],
         p2 * r[1] + q2 * r[4] + z2 * r[7])
    z = (p0 * r[2] + q0 * r[5] + z0 * r[8], p1 * r[2] + q1 * r[5] + z1 * r[8],
         p2 * r[2] + q2 * r[5] + z2 * r[8])
    return (p0, p1, p2), (x, y, z, o)


@numba.njit(inline="always")
def _row_rotations(params):
    """(n+1, 9) Rx(alpha_j) Ry(beta_j) of every row, row-major (the closed form of
    ``kinematics._rx_ry_all``: each entry the single nonzero product of the 3x3 matmul)."""
    n1 = params.shape[0]
    rots = np.empty((n1, 9))
    for j in range(n1):
        ca, sa = np.cos(params[j, 3]), np.sin(params[j, 3])
        cb, sb = np.cos(params[j, 4]), np.sin(params[j, 4])
        r = rots[j]
        r[0], r[1], r[2] = cb, 0.0, sb
        r[3], r[4], r[5] = sa * sb, ca, -sa * cb
        r[6], r[7], r[8] = -(ca * sb), sa, ca * cb
    return rots


@numba.njit(inline="always")
def _cos_sin(params, theta, i, j, c0, s0):
    """cos/sin of theta_j + gamma_j at pose i (row 0: gamma_0 alone, precomputed)."""
    if j == 0:
        return c0, s0
    ang = theta[i, j - 1] + params[j, 0]
    return np.cos(ang), np.sin(ang)


@numba.njit(inline="always")
def _chain_constants(params, base):
    """What every pose shares: Rx Ry of every row (``_row_rotations``), cos/sin of gamma_0
    and frame -1 (``_base_frame``)."""
    return (_row_rotations(params), np.cos(params[0, 0]), np.sin(params[0, 0]),
            _base_frame(base))


@numba.njit(inline="always")
def _pose_scratch(n1):
    """Per-pose scratch of ``_pose_axes`` for n+1 rows: z_{j-1}, x'_j, y_j (n+1, 3) and o_j,
    p - o_j for j = -1..n (n+2, 3)."""
    return (np.empty((n1, 3)), np.empty((n1, 3)), np.empty((n1, 3)), np.empty((n1 + 1, 3)),
            np.empty((n1 + 1, 3)))


@numba.njit(nogil=True)
def _tip_block(params, theta, base, out, lo, hi):
    """``tip`` of poses lo..hi-1 (one task of the parallel loop)."""
    n1 = params.shape[0]
    rots, c0, s0, start = _chain_constants(params, base)
    for i in range(lo, hi):
        frame = start
        for j in range(n1):
            c, s = _cos_sin(params, theta, i, j, c0, s0)
            _, frame = _row(frame, c, s, params[j, 1], params[j, 2], rots[j])
        o = frame[3]
        out[i, 0], out[i, 1], out[i, 2] = o[0], o[1], o[2]


@_compiled(types.void(_IN2, _IN2, _IN2, _OUT2), parallel=True)
def tip(params, theta, base, out):
    m = theta.shape[0]
    if m <= POSE_BLOCK:  # one block: this thread (no wake-up of the thread pool)
        _tip_block(params, theta, base, out, 0, m)
        return
    for b in numba.prange((m + POSE_BLOCK - 1) // POSE_BLOCK):
        _tip_block(params, theta, base, out, b * POSE_BLOCK, min(m, (b + 1) * POSE_BLOCK))


@numba.njit(inline="always")
def _pose_axes(params, theta, i, c0, s0, rots, start, zax, xax, yax, org, rel, trig):
    """Every frame of pose i: z_{j-1}, x'_j, y_j of every row into ``zax``, ``xax``, ``yax``
    (n+1, 3), o_j (j = -1..n) into ``org`` and p - o_j into ``rel`` (n+2, 3); returns p.

    ``trig``: None, or (cos theta, sin theta (m, n), cos gamma, sin gamma (n+1,)): then
    cos/sin(theta_j + gamma_j) by the angle sum, without a transcendental call."""
    n1 = params.shape[0]
    frame = start
    for k in range(3):
        org[0, k] = frame[3][k]
    for j in range(n1):
        if trig is None or j == 0:
            c, s = _cos_sin(params, theta, i, j, c0, s0)
        else:
            ct, st, cg, sg = trig
            a, b = ct[i, j - 1], st[i, j - 1]
            c, s = a * cg[j] - b * sg[j], b * cg[j] + a * sg[j]
        z = frame[2]
        xp, frame = _row(frame, c, s, params[j, 1], params[j, 2], rots[j])
        y, o = frame[1], frame[3]
        for k in range(3):
            zax[j, k] = z[k]
            xax[j, k] = xp[k]
            yax[j, k] = y[k]
            org[j + 1, k] = o[k]
    p = frame[3]
    for j in range(n1 + 1):
        for k in range(3):
            rel[j, k] = p[k] - org[j, k]
    return p


@numba.njit(inline="always")
def _pose_jacobian(params, theta, i, c0, s0, rots, start, comps, zax, xax, yax, org, rel,
                   tip_row, jac_rows, trig):
    """Tip (3,) and Jacobian rows ``comps`` (nc, 5(n+1)) of pose i into ``tip_row`` and
    ``jac_rows`` (scratch ``zax`` .. ``rel`` and ``trig``: see ``_pose_axes``)."""
    n1 = params.shape[0]
    p = _pose_axes(params, theta, i, c0, s0, rots, start, zax, xax, yax, org, rel, trig)
    tip_row[0], tip_row[1], tip_row[2] = p[0], p[1], p[2]
    for k in range(comps.shape[0]):
        cc = comps[k]
        u, v = (cc + 1) % 3, (cc + 2) % 3  # (a x b)_cc = a_u b_v - a_v b_u
        row = jac_rows[k]
        for j in range(n1):
            b = 5 * j
            row[b] = zax[j, u] * rel[j, v] - zax[j, v] * rel[j, u]
            row[b + 1] = zax[j, cc]
            row[b + 2] = xax[j, cc]
            row[b + 3] = xax[j, u] * rel[j + 1, v] - xax[j, v] * rel[j + 1, u]
            row[b + 4] = yax[j, u] * rel[j + 1, v] - yax[j, v] * rel[j + 1, u]


@numba.njit(nogil=True)
def _tip_jacobian_block(params, theta, base, comps, out_tip, out_jac, lo, hi):
    """``tip_jacobian`` of poses lo..hi-1 (one task of the parallel loop)."""
    n1 = params.shape[0]
    rots, c0, s0, start = _chain_constants(params, base)
    zax, xax, yax, org, rel = _pose_scratch(n1)
    for i in range(lo, hi):
        _pose_jacobian(params, theta, i, c0, s0, rots, start, comps, zax, xax, yax, org, rel,
                       out_tip[i], out_jac[i], None)


@_compiled(types.void(_IN2, _IN2, _IN2, _IN1I, _OUT2, _OUT3), parallel=True)
def tip_jacobian(params, theta, base, comps, out_tip, out_jac):
    m = theta.shape[0]
    if m <= POSE_BLOCK:  # one block: this thread
        _tip_jacobian_block(params, theta, base, comps, out_tip, out_jac, 0, m)
        return
    for b in numba.prange((m + POSE_BLOCK - 1) // POSE_BLOCK):
        _tip_jacobian_block(params, theta, base, comps, out_tip, out_jac, b * POSE_BLOCK,
                            min(m, (b + 1) * POSE_BLOCK))


@numba.njit(nogil=True)
def _plane_rows_block(params, theta, base, normals, offsets, dnormals, plane_of, y, out_k,
                      out_e, zonly, lo, hi, first):
    """``plane_rows`` of poses lo..hi-1 (one task of the parallel loop): pose i's row into
    ``out_k[i - first]``, its distance into ``out_e[i]``."""
    n1 = params.shape[0]
    nr = 5 * n1
    N = out_k.shape[1]
    rots, c0, s0, start = _chain_constants(params, base)
    zax, xax, yax, org, rel = _pose_scratch(n1)
    comps = np.array([2]) if zonly else np.arange(3)
    tip_row = np.empty(3)
    jac = np.empty((comps.shape[0], nr))
    for i in range(lo, hi):
        _pose_jacobian(params, theta, i, c0, s0, rots, start, comps, zax, xax, yax, org, rel,
                       tip_row, jac, None)
        pl = plane_of[i]
        w0, w1, w2 = normals[pl, 0], normals[pl, 1], normals[pl, 2]
        k = out_k[i - first]
        if zonly:  # the normal is z: the z row alone (0 x + 0 y + 1 z, bit for bit)
            for c in range(nr):
                k[c] = jac[0, c]
        else:
            for c in range(nr):
                k[c] = w0 * jac[0, c] + w1 * jac[1, c] + w2 * jac[2, c]
        for c in range(nr, N):
            k[c] = 0.0
        if pl > 0:
            b = nr + 3 * (pl - 1)
            k[b] = (tip_row[0] * dnormals[pl, 0] + tip_row[1] * dnormals[pl, 1]
                    + tip_row[2] * dnormals[pl, 2])
            k[b + 1] = (tip_row[0] * dnormals[pl, 3] + tip_row[1] * dnormals[pl, 4]
                        + tip_row[2] * dnormals[pl, 5])
            k[b + 2] = -1.0
        out_e[i] = w0 * tip_row[0] + w1 * tip_row[1] + w2 * tip_row[2] - offsets[pl] - y[i]


@_compiled(types.void(_IN2, _IN2, _IN2, _IN2, _IN1, _IN2, _IN1I, _IN1, _OUT2, _OUT1,
                      types.boolean), parallel=True)
def plane_rows(params, theta, base, normals, offsets, dnormals, plane_of, y, out_k, out_e,
               zonly):
    m = theta.shape[0]
    for b in numba.prange((m + POSE_BLOCK - 1) // POSE_BLOCK):
        _plane_rows_block(params, theta, base, normals, offsets, dnormals, plane_of, y,
                          out_k, out_e, zonly, b * POSE_BLOCK, min(m, (b + 1) * POSE_BLOCK), 0)


@_compiled(types.void(_IN2, _IN2, _IN2, _IN2, _IN1, _IN2, _IN1I, _IN1, _OUT3, _OUT2, _OUT1,
                      types.boolean), parallel=True)
def plane_normal(params, theta, base, normals, offsets, dnormals, plane_of, y, out_g, out_t,
                 out_e, zonly):
    m = theta.shape[0]
    N = out_g.shape[1]
    for b in numba.prange((m + POSE_BLOCK - 1) // POSE_BLOCK):
        lo, hi = b * POSE_BLOCK, min(m, (b + 1) * POSE_BLOCK)
        k = np.empty((hi - lo, N))  # the block's rows stay in cache: no (m, N) array
        _plane_rows_block(params, theta, base, normals, offsets, dnormals, plane_of, y, k,
                          out_e, zonly, lo, hi, lo)
        kt = k.T
        out_g[b] = np.dot(kt, k)
        out_t[b] = np.dot(kt, out_e[lo:hi])


@_compiled(types.void(_IN2, _IN2, _IN2, _IN2, _IN2, _IN1I, _IN1I, _OUT2, _OUT3, _OUT3))
def tip_jacobian_columns(params, theta, cos_theta, sin_theta, base, comps, cols, out_tip,
                         out_jac, out_joint):
    m = theta.shape[0]
    n1 = params.shape[0]
    nc = comps.shape[0]
    ncol = cols.shape[0]
    rots, c0, s0, start = _chain_constants(params, base)
    zax, xax, yax, org, rel = _pose_scratch(n1)
    one = np.empty((nc, 5 * n1))  # the whole Jacobian of one pose (stays in L1)
    trig = (cos_theta, sin_theta, np.cos(params[:, 0]), np.sin(params[:, 0]))
    for i in range(m):
        _pose_jacobian(params, theta, i, c0, s0, rots, start, comps, zax, xax, yax, org, rel,
                       out_tip[i], one, trig)
        for k in range(nc):
            for t in range(ncol):
                out_jac[i, k, t] = one[k, cols[t]]
            for j in range(1, n1):  # joint j acts like gamma_j
                out_joint[i, k, j - 1] = one[k, 5 * j]
