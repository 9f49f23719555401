"""The one least-squares engine: the Gauss-Helmert iteration of the Implicit Loop Method.

Loop equations, C per pose (method note section 4):

    f_i(x_i, phi) = g(theta_i; phi) - y_i = 0,      x_i = [theta_i (n); y_i (C)]

with measurement noise Sigma_x = diag(sigma_theta^2, sigma_y^2) and a diagonal prior
phi ~ N(phi_bar, Sigma_phi) on the free parameters (an infinite std means no prior).

Nonlinear least squares is the same iteration with sigma_theta = 0 and no prior: then the
step is plain Gauss-Newton on the output residuals (see ``solve``).

Iteration k, linearised at (x^k, phi^k):

    J_i = [dg/dtheta, -I]     K_i = dg/dphi
    w_i = f_i(x^k, phi^k) + J_i (x_bar_i - x_i^k) + K_i (phi_bar - phi^k)
    Q_i = J_i Sigma_x J_i^T,  W_i = L_i^-1 with Q_i = L_i L_i^T
    D = stack_i(W_i K_i) S,   b = -stack_i(W_i w_i)
    q = argmin ||D q - b||^2 + ||P q||^2     (P = 1 where a prior exists, 0 where not)
    delta = S q,  lambda_i = Q_i^-1 (w_i + K_i delta),  v_i = -Sigma_x J_i^T lambda_i
    phi^(k+1) = phi_bar + delta,  x^(k+1) = x_bar + v

S is the prior std where a prior exists and a column scale (1 / column norm) where not, so the
linear solve always sees a well-scaled matrix.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from planecal.core.limits import BLOCKED_ROWS as LIMITS_BLOCKED_ROWS

FloatArray = npt.NDArray[np.float64]

# g(phi_all (N_all,), theta (m, n)) -> (g (m, C), K (m, C, N_all), Jq (m, C, n))
LoopFunction = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray, FloatArray]]


Evaluation = tuple[FloatArray, FloatArray, FloatArray]


class MemoLoop:
    """A loop function that remembers its evaluations: the first one (the start, used by the
    identifiability check, the solver's first step and the "before" residuals) and the last
    two (the solution: solver statistics, the check after the fit, the result's Jacobian;
    two, since a fit that stops unconverged may have evaluated a rejected trial last).

    Keyed on the bytes of phi and on theta by value: the very array (the usual case: every
    caller passes the problem's readings), else one that compares equal. The theta arrays
    are kept by reference, not copied (at 1e6 touches a copy is 48 MB per entry): the
    readings a memo has seen must not be written to while it lives (one ``identify`` call;
    planecal never writes them). The cached arrays are never written to by the users, so a
    hit returns the very arrays of the first evaluation (same numbers, no copy).
    """

    def __init__(self, g: LoopFunction):
        self.g = g
        self.first: tuple[bytes, FloatArray, Evaluation] | None = None
        self.recent: list[tuple[bytes, FloatArray, Evaluation]] = []

    def __call__(self, phi: FloatArray, theta: FloatArray) -> Evaluation:
        phi = np.asarray(phi, dtype=float)
        theta = np.asarray(theta, dtype=float)
        key = phi.tobytes()
        for k, th, v in ([self.first] if self.first else []) + self.recent:
            if k == key and th.shape == theta.shape and (
                    th is theta or np.array_equal(th, theta)):
                return v
        val = self.g(phi, theta)
        if self.first is None:
            self.first = (key, theta, val)
        else:
            self.recent = [(key, theta, val)] + self.recent[:1]
        return val


@dataclass(frozen=True)
class RowLoop:
    """A loop function that can also be evaluated on a range of its rows: ``rows(a, b)`` is
    the loop function of rows a..b-1 (theta (b - a, n)), which a blocked fit (``solve``
    above ``BLOCKED_ROWS`` equations) calls block by block. Loop functions whose rows carry
    data of their own (the plane label of each touch) need it; without it a fit is never
    blocked."""

    g: LoopFunction
    rows: Callable[[int, int], LoopFunction]
    normal: Callable[[FloatArray, FloatArray, FloatArray, int],
                     tuple[FloatArray, FloatArray, float, FloatArray] | None] | None = None
    """``normal(phi, theta (m, n), y (m,), block)``, ``block`` rows at a time:
    (G (N_all, N_all), t (N_all,), ee, e (m,)), the unwhitened normal equations of a
    one-output loop over every parameter in one pass with no Jacobian in memory (a fused
    kernel), or None where there is none (then ``normal_equations`` sums blocks of the loop
    function)."""

    distance_rows: Callable[[FloatArray, FloatArray, FloatArray],
                            tuple[FloatArray, FloatArray] | None] | None = None
    """``distance_rows(phi, theta (m, n), y (m,))``: (K (m, N_all), e (m,)) of a one-output
    loop, the Jacobian rows and misfits of these rows by a fused kernel, or None."""

    distances: Callable[[FloatArray, FloatArray], FloatArray] | None = None
    """``distances(phi, theta (m, n))``: (m, 1) outputs of a one-output loop without its
    Jacobian (``blocked_residuals``), or None (then the loop function's blocks)."""

    def __call__(self, phi: FloatArray, theta: FloatArray) -> Evaluation:
        return self.g(phi, theta)


def row_loop(g: LoopFunction, a: int, b: int) -> LoopFunction | None:
    """The loop function of rows a..b-1 of ``g`` (a ``RowLoop``, or a ``MemoLoop`` of one;
    never memoised), or None when ``g`` cannot be evaluated by rows."""
    inner = g.g if isinstance(g, MemoLoop) else g
    return inner.rows(a, b) if isinstance(inner, RowLoop) else None


@dataclass(frozen=True)
class LoopProblem:
    """A set of loop equations with its measurements and noise model.

    Attributes
    ----------
    g : LoopFunction
        Model of the outputs and its Jacobians.
    phi_bar : (N_all,)
        Start and prior mean of all parameters (mm, rad).
    free : (N,) int
        Indices of the free parameters in ``phi_bar``.
    theta_bar : (m, n)
        Measured joint readings, rad.
    y_bar : (m, C)
        Measured outputs (0 for a plane touch), mm.
    sigma_theta : (n,)
        Joint reading noise std, rad (0 = exact readings).
    sigma_y : (C,)
        Output noise std, mm. Must be > 0.
    prior_std : (N,)
        Prior std of each free parameter (mm, rad); ``inf`` = no prior.
    k_free_only : bool
        ``g`` returns K of the free parameters only, (m, C, N) in the order of ``free``,
        instead of all N_all (it computes less; default False).
    phi_start : (N_all,) or None
        Where the iteration starts (a warm start, e.g. the solution of a similar problem);
        None: at ``phi_bar``. The solution does not depend on it (to the stopping tolerance)
        where the problem has one minimum; only the number of steps does.
    """

    g: LoopFunction
    phi_bar: FloatArray
    free: npt.NDArray[np.intp]
    theta_bar: FloatArray
    y_bar: FloatArray
    sigma_theta: FloatArray
    sigma_y: FloatArray
    prior_std: FloatArray
    k_free_only: bool = False
    phi_start: FloatArray | None = None


@dataclass(frozen=True)
class LoopSolution:
    """Converged state of the Gauss-Helmert iteration.

    Attributes
    ----------
    phi : (N_all,) estimated parameters.
    theta : (m, n) corrected joint angles (equal to theta_bar when sigma_theta = 0).
    y : (m, C) corrected outputs.
    chi2 : float, sum v^T Sigma_x^-1 v + delta^T Sigma_phi^-1 delta at convergence.
    D : (m*C, N) scaled Jacobian at convergence; S : (N,) the column scale.
    prior_mask : (N,) bool, True where a prior exists.
    covariance : (N, N) posterior covariance S (D^T D + P^T P)^-1 S (mm, rad).
    misclosure : (m, C) f_i(x_bar_i, phi) at the measured values.
    normalised : (m, C) misclosure whitened by W_i (unit variance if the model is right).
    iterations : int; converged : bool; message : str
    blocked : the fit was blocked (``BLOCKED_ROWS``): ``D`` is then empty, (0, N), never
        held; ``r_factor`` (N, N) is its triangular factor (D^T D = R^T R: ``blocked_r``)
        and ``normal`` the whitened normal equations at the solution.
    """

    phi: FloatArray
    theta: FloatArray
    y: FloatArray
    chi2: float
    D: FloatArray
    S: FloatArray
    prior_mask: npt.NDArray[np.bool_]
    covariance: FloatArray
    misclosure: FloatArray
    normalised: FloatArray
    singular_values: FloatArray
    right_vectors: FloatArray
    iterations: int
    converged: bool
    message: str
    blocked: bool = False
    r_factor: FloatArray | None = None
    normal: Normal | None = None


@dataclass(frozen=True)
class Normal:
    """The whitened normal equations of an evaluation at phi (W = L^-1, K of the free
    parameters): G = sum (W K)^T W K (N, N), t = sum (W K)^T W e (N,), ee = sum (W e)^2,
    with e = g - y_bar (m, C), mm, kept whole (m C floats, not m C N)."""

    G: FloatArray
    t: FloatArray
    ee: float
    e: FloatArray
    G_all: FloatArray | None = None
    """(N_all, N_all) the same sum over every parameter's column (free or not; None when
    the loop function returns the free columns only)."""


BLOCKED_ROWS = LIMITS_BLOCKED_ROWS
"""Above this many equations a fit of a ``RowLoop`` is blocked: each evaluation runs over
``BLOCK_ROWS`` rows at a time and keeps only its normal equations (``Normal``) and
residuals (with joint noise, one output per point: its Jacobian once), never the whole
path's (m, N) Jacobians (216 MB at 1e6 touches and 27
columns, of which the full path holds several). The steps are the same normal equations;
the statistics come from the (N, N) triangular factor of the stacked system, by Householder
QR over the blocks (``blocked_qr``) or, where that is as exact, the Gram matrix's Cholesky
factor. Where a step or the covariance needs the stacked system itself (a Cholesky factor
refused), its triangular factor stands for it: the same minimisers, singular values and
right vectors."""
BLOCK_ROWS = 32_768
"""Rows per block of a blocked evaluation: 7 MB of Jacobian at 27 columns, within the
cache-friendly range of BLAS products (16k-128k rows took the same time per row)."""


def is_blocked(equations: int) -> bool:
    """A fit of this many equations (of a ``RowLoop``) is blocked: ``BLOCKED_ROWS``."""
    return equations > BLOCKED_ROWS


class Unblocked(Exception):
    """The loop function cannot be evaluated by rows: the fit runs whole."""


def _row_blocks(g: LoopFunction, m: int, block: int | None = None
                ) -> Iterator[tuple[int, int, LoopFunction]]:
    """(a, b, the loop function of rows a..b-1) of ``g`` for every block of ``block`` rows
    (default ``BLOCK_ROWS``) of its m; raises ``Unblocked`` when ``g`` cannot be evaluated
    by rows."""
    block = BLOCK_ROWS if block is None else block
    for a in range(0, m, block):
        b = min(a + block, m)
        gb = row_loop(g, a, b)
        if gb is None:
            raise Unblocked("the loop function cannot be evaluated by rows")
        yield a, b, gb


def _tsqr(blocks: Iterable[FloatArray]) -> FloatArray:
    """Upper-triangular R of the stacked ``blocks`` (each (rows, N)): Householder QR of
    [R; A_b] block by block (the sequential TSQR), as stable as one QR of the whole and
    with its R up to the signs of the rows."""
    R: FloatArray | None = None
    for A in blocks:
        R = cast(FloatArray, np.linalg.qr(A if R is None else np.vstack([R, A]), mode="r"))
    assert R is not None
    return R


def _gram_factor(G: FloatArray) -> FloatArray | None:
    """(N, N) R with R^T R = ``G``, the Cholesky factor of a Gram matrix, where it stands for
    the stacked matrix's own triangular factor (unit-column condition number below
    ``GRAM_COND_LIMIT``), else None."""
    nr = np.sqrt(np.diag(G))
    if not np.all(nr > 0):
        return None
    Gu = G / np.outer(nr, nr)
    c, info = _potrf(Gu, lower=False)
    if info != 0:
        return None
    lam = np.linalg.eigvalsh(Gu)
    return cast(FloatArray, np.triu(c) * nr) if lam[0] > lam[-1] / GRAM_COND_LIMIT**2 else None


def _normal(GA: FloatArray, tA: FloatArray, ee: float, e: FloatArray,
            free: npt.NDArray[np.intp], k_free_only: bool) -> Normal:
    """``Normal`` from the sums over every column the loop returns (all, or the free ones
    alone with ``k_free_only``)."""
    if k_free_only:
        return Normal(G=GA, t=tA, ee=ee, e=e)
    return Normal(G=GA[np.ix_(free, free)], t=tA[free], ee=ee, e=e, G_all=GA)


def normal_equations(g: LoopFunction, phi: FloatArray, theta: FloatArray,
                     free: npt.NDArray[np.intp], y_bar: FloatArray, L: FloatArray, *,
                     k_free_only: bool = False, block: int | None = None) -> Normal:
    """``Normal`` of the loop function ``g`` (a ``RowLoop``) at ``phi`` over the rows of
    ``theta`` (m, n), block by block; ``L`` (C,) the output noise std (W = diag(1 / L)).
    Raises ``Unblocked`` when ``g`` cannot be evaluated by rows."""
    block = BLOCK_ROWS if block is None else block
    m = theta.shape[0]
    GA: FloatArray | None = None
    tA: FloatArray | None = None
    ee = 0.0
    w = 1.0 / np.asarray(L, dtype=float)  # W = diag(w), (C,)
    inner = g.g if isinstance(g, MemoLoop) else g
    if isinstance(inner, RowLoop) and inner.normal is not None and y_bar.shape[1] == 1:
        fused = inner.normal(phi, theta, y_bar[:, 0], block)
        if fused is not None:  # one pass of a fused kernel
            w2 = float(w[0]) ** 2
            return _normal(fused[0] * w2, fused[1] * w2, fused[2] * w2, fused[3][:, None],
                           free, k_free_only)
    e = np.empty_like(y_bar, dtype=float)
    for a, b, gb in _row_blocks(g, m, block):
        out, K_all, _ = gb(phi, theta[a:b])
        eb = out - y_bar[a:b]
        e[a:b] = eb
        for c in range(K_all.shape[1]):  # every column: no copy of the free ones
            Kc = K_all[:, c, :]
            wc2 = float(w[c] if w.size > 1 else w[0]) ** 2
            GAc, tAc = (Kc.T @ Kc) * wc2, (Kc.T @ eb[:, c]) * wc2
            GA = GAc if GA is None else GA + GAc
            tA = tAc if tA is None else tA + tAc
            ee += float(eb[:, c] @ eb[:, c]) * wc2
    assert GA is not None and tA is not None
    return _normal(GA, tA, ee, e, free, k_free_only)


def blocked_residuals(g: LoopFunction, phi: FloatArray, theta: FloatArray, *,
                      block: int | None = None) -> FloatArray:
    """(m, C) outputs g(theta; phi) of a ``RowLoop``, block by block (no (m, N) Jacobian
    held). Raises ``Unblocked`` when ``g`` cannot be evaluated by rows."""
    inner = g.g if isinstance(g, MemoLoop) else g
    if isinstance(inner, RowLoop) and inner.distances is not None:
        return inner.distances(phi, theta)
    parts = [gb(phi, theta[a:b])[0] for a, b, gb in _row_blocks(g, theta.shape[0], block)]
    return np.concatenate(parts) if parts else np.zeros((0, 1))


def outputs(g: LoopFunction, phi: FloatArray, theta: FloatArray) -> FloatArray:
    """(m, C) outputs g(theta; phi): block by block for a ``RowLoop`` (no (m, N) Jacobian
    held at once), else in one evaluation."""
    return (blocked_residuals(g, phi, theta) if row_loop(g, 0, 1) is not None
            else g(phi, theta)[0])


def blocked_qr(g: LoopFunction, phi: FloatArray, theta: FloatArray,
               free: npt.NDArray[np.intp], y_bar: FloatArray, L: FloatArray, *,
               S: FloatArray | None = None, d: FloatArray | None = None,
               k_free_only: bool = False, block: int | None = None) -> FloatArray:
    """Upper-triangular R of the stacked whitened blocks A_b = W K_b (N columns), or, with
    the column scale ``S`` and ``d`` = phi_bar - phi (free) given, of the augmented
    [W K_b S | -(W e_b + W K_b d)] (N + 1 columns: R[:N, N] is Q^T b), at ``phi``.

    ``_tsqr`` over the blocks, in one evaluation pass. Raises ``Unblocked`` when ``g``
    cannot be evaluated by rows."""
    N = free.size

    def block_rows(gb: LoopFunction, a: int, b: int) -> FloatArray:
        fused = (gb.distance_rows(phi, theta[a:b], y_bar[a:b, 0])
                 if isinstance(gb, RowLoop) and gb.distance_rows is not None
                 and y_bar.shape[1] == 1 else None)
        if fused is not None:  # the rows and misfits at once (one output, W = 1 / L)
            A = (fused[0] if k_free_only else fused[0][:, free]) / float(L[0])
            We = fused[1] / float(L[0])
        else:
            out, K_all, _ = gb(phi, theta[a:b])
            K = K_all if k_free_only else K_all[:, :, free]
            A = _apply_winv(L, K).reshape(-1, N)
            We = _apply_winv(L, (out - y_bar[a:b])[:, :, None]).reshape(-1)
        if S is not None and d is not None:
            return np.column_stack([A * S, -(We + A @ d)])
        return A

    return _tsqr(block_rows(gb, a, b) for a, b, gb in _row_blocks(g, theta.shape[0], block))


GRAM_COND_LIMIT = 1e4
"""Largest condition number (of the unit-column matrix) for which the Cholesky factor of a
Gram matrix stands for the matrix's own triangular factor: the singular values, the std and
the indices then carry a relative error of at most ~eps cond^2 (1e-8 at the limit: four
orders below the 4 digits planecal reports, and below the sampling error of a std from a
million touches, ~1/sqrt(2m) = 7e-4). The UR5 two-plane MAP fit of ``benchmarks/scale.py``
has 4210, so its blocked statistics need no extra pass over the touches (1e3 took one)."""


def blocked_r(g: LoopFunction, phi: FloatArray, theta: FloatArray,
              free: npt.NDArray[np.intp], y_bar: FloatArray, L: FloatArray, G: FloatArray, *,
              k_free_only: bool = False, block: int | None = None) -> FloatArray:
    """(N, N) upper-triangular R with R^T R = D^T D, D = the stacked whitened Jacobian
    blocks W K (their Gram matrix ``G`` given, from ``normal_equations`` at the same
    ``phi``): the Cholesky factor of G where D's unit-column condition number is below
    ``GRAM_COND_LIMIT`` (no evaluation), else ``blocked_qr`` (one pass)."""
    R = _gram_factor(G)
    if R is not None:
        return R
    return blocked_qr(g, phi, theta, free, y_bar, L, k_free_only=k_free_only, block=block)


def _whiten(Jq: FloatArray, sigma_theta: FloatArray,
            sigma_y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Q_i = Jq Sigma_theta Jq^T + Sigma_y and its Cholesky factor, batched (m, C, C).

    With exact joints (sigma_theta = 0) Q = Sigma_y for every point: Q is (1, C, C) and L the
    (C,) vector of its square roots."""
    C = Jq.shape[1]
    if not sigma_theta.any():  # Q = Sigma_y, diagonal: L is its square root, (C,)
        # Q (1, C, C) broadcasts over the m points; callers use L in this case
        return _diagonal_q(sigma_y)
    Q = np.einsum("mcn,n,mdn->mcd", Jq, sigma_theta**2, Jq) + np.diag(sigma_y**2)
    L = np.sqrt(Q) if C == 1 else np.linalg.cholesky(Q)
    return Q, L


@functools.cache
def _lapack():
    """scipy's LAPACK wrappers, loaded at the first fit: importing scipy.linalg costs ~0.15 s,
    which ``planecal --help`` and commands that never fit should not pay."""
    from scipy.linalg import lapack  # deferred: heavy (see the docstring)

    return lapack


TALL_ROWS = 10_000
"""``svd_values_vectors`` of a matrix with more rows than this (and more rows than columns)
works on its (N, N) triangular factor R (A = Q R): the same singular values and right vectors
to rounding (~1e-15 relative), without the (m, N) left vectors no caller uses (216 MB at 1e6
touches and 27 columns) and in BLAS-3 products instead of a Householder sweep over m rows.
Above it a step and the posterior covariance also try the Jacobi-equilibrated normal
equations first (``_step``, ``_posterior_cov``). 10,000: below the 16,000-20,000 touches of
a large calibration's sample fits (``identification.stages.SAMPLE_TOUCHES``), which then no
longer solve a (20,000, N) least-squares problem by SVD at each refused step."""


def tall_r(A: FloatArray) -> FloatArray:
    """(N, N) upper-triangular R with A = Q R, Q (m, N) orthonormal, for a tall ``A`` (m, N).

    CholeskyQR2 (R1 from the Cholesky factor of A^T A, then once more on Q1 = A R1^-1: as
    accurate as Householder QR while cond(A) < ~1e7) of A with its columns scaled to unit
    norm (A = A' G, R = R' G: column scales do not limit it), when the first factor's pivots
    span less than ``STEP_PIVOT_RATIO``; Householder QR otherwise."""
    A = np.asarray(A, dtype=float)
    g = np.sqrt(np.einsum("ij,ij->j", A, A))
    if np.all(g > 0):
        return cast(FloatArray, _chol_qr2(A / g) * g)
    return _chol_qr2(A)


def _chol_qr2(A: FloatArray) -> FloatArray:
    c, info = _potrf(A.T @ A, lower=False)
    piv = np.abs(np.diag(c)) if info == 0 else np.zeros(1)
    if info != 0 or not piv.min() > STEP_PIVOT_RATIO * piv.max():
        return cast(FloatArray, np.linalg.qr(A, mode="r"))
    R1 = np.triu(c)
    Q1t = _lapack().dtrtrs(R1, A.T, lower=0, trans=1)[0]  # R1^T Q1^T = A^T: (N, m)
    c2, info2 = _potrf(Q1t @ Q1t.T, lower=False)
    if info2 != 0:
        return cast(FloatArray, np.linalg.qr(A, mode="r"))
    return cast(FloatArray, np.triu(c2) @ R1)


def svd_values_vectors(A: FloatArray, full_matrices: bool = False
                       ) -> tuple[FloatArray, FloatArray]:
    """(s, vt) of ``np.linalg.svd(A)`` without U; through ``tall_r`` above ``TALL_ROWS``
    rows."""
    m, N = A.shape
    if m > TALL_ROWS and m > N:
        A = tall_r(A)
    _, s, vt = np.linalg.svd(A, full_matrices=full_matrices)
    return s, signed_rows(vt)


def signed_rows(vt: FloatArray) -> FloatArray:
    """``vt`` with each row's sign chosen so that its entry of largest magnitude (the first
    of equal ones) is positive: a singular vector is defined up to its sign, and this one
    sign makes the error directions the same whichever factor (the Jacobian, its QR or
    Gram factor) they came from."""
    if vt.size == 0:
        return vt
    lead = vt[np.arange(vt.shape[0]), np.argmax(np.abs(vt), axis=1)]
    return vt * np.where(lead < 0, -1.0, 1.0)[:, None]


def _potrf(H: FloatArray, lower: bool = True):
    return _lapack().dpotrf(H, lower=lower)


def _potrs(c: FloatArray, b: FloatArray, lower: bool = True):
    return _lapack().dpotrs(c, b, lower=lower)


def _potri(c: FloatArray, lower: bool = True):
    return _lapack().dpotri(c, lower=lower)


def _diagonal_q(sigma_y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(Q (1, C, C), L (C,)) of exact joints, made once per sigma_y (read-only: a fit asks at
    every evaluation)."""
    return _diagonal_q_of(np.asarray(sigma_y, dtype=float).tobytes())


@functools.lru_cache(maxsize=16)
def _diagonal_q_of(key: bytes) -> tuple[FloatArray, FloatArray]:
    sigma_y = np.frombuffer(key)  # read-only float64 (C,)
    Q = np.diag(sigma_y**2)[None]
    Q.setflags(write=False)
    return Q, sigma_y


def _apply_winv(L: FloatArray, A: FloatArray) -> FloatArray:
    """W A = L^-1 A for batched lower-triangular L (m, C, C), or diagonal L (C,), A (m, C, k)."""
    if L.ndim == 1:  # a multiply is cheaper than a divide, a scalar one than a broadcast
        lo, hi = L.min(), L.max()
        return A * (1.0 / lo) if lo == hi else A * (1.0 / L)[None, :, None]
    if L.shape[1] == 1:
        return A / L
    return cast(FloatArray, np.linalg.solve(L, A))  # float64 in, float64 out


STEP_PIVOT_RATIO = 1e-6
"""Smallest ratio of the Cholesky pivots of the normal matrix that ``_step`` trusts: below it
cond(H) exceeds ~1e12, the normal equations would lose most digits of the step, and the step
is taken from the stacked least-squares problem (SVD) instead."""


def _step(DtD: FloatArray, Dtb: FloatArray, prior_mask: npt.NDArray[np.bool_], mu: float,
          q_k: FloatArray, WK: FloatArray | None, We: FloatArray | None, d: FloatArray,
          S: FloatArray, cache: dict | None = None,
          stacked: Callable[[], FloatArray] | None = None, rows: int = 0) -> FloatArray:
    """(N,) argmin ||D q - b||^2 + ||P q||^2 + mu ||q - q_k||^2, with D = WK S (M, N),
    b = -(We + WK d) (M,), P = diag(prior_mask).

    By the normal equations (D^T D + P + mu I) q = D^T b + mu q_k and their Cholesky factor
    (``DtD`` (N, N) = D^T D, ``Dtb`` (N,) = D^T b): D's columns are scaled (S), so the normal
    matrix is well conditioned for an identifiable problem and the step is exact to rounding.
    When it is not (``STEP_PIVOT_RATIO``, or the factorisation fails) the stacked system is
    solved by ``lstsq`` (SVD).

    Above ``TALL_ROWS`` rows: first the same normal equations in Jacobi-equilibrated form
    (H' = G^-1 H G^-1, G = diag(H)^1/2): a prior std far wider than the data's reach (a
    set-up parameter's) makes H's diagonal span many decades at many touches, which the
    pivot test refuses although the problem is well posed; H' removes exactly that. Then,
    if H' fails the test too, ``lstsq`` of the stacked system with D replaced by its
    triangular factor R and b by Q^T b (one Householder QR of [D | b], kept in ``cache``
    for the damped retries of the same step): the same minimisers and null space, so the
    same minimum-norm step (with ``lstsq``'s cut-off of the full system). Either gives the
    step to rounding; below ``TALL_ROWS`` rows nothing changes (bit-stable small fits).

    A blocked fit passes no ``WK`` and ``We`` but ``stacked``, which returns the triangular
    factor of [D | b] over the blocks (``blocked_qr``), and its ``rows``.
    """
    H = DtD.copy()
    H.flat[::H.shape[0] + 1] += prior_mask + mu  # the diagonal
    c = _safe_cholesky(H)
    rhs = Dtb + mu * q_k if mu else Dtb
    if c is not None:
        x, info = _potrs(c, rhs, lower=True)
        if info == 0:
            return cast(FloatArray, x)
    N = DtD.shape[0]
    M = WK.shape[0] if WK is not None else rows  # a blocked fit: the stacked system not held
    if WK is None or (M > TALL_ROWS and M > N):
        g = np.sqrt(np.diag(H))
        if np.all(g > 0):
            cs = _safe_cholesky(H / np.outer(g, g))
            if cs is not None:
                y, info = _potrs(cs, rhs / g, lower=True)
                if info == 0:
                    return cast(FloatArray, y / g)
        if cache is None or "R" not in cache:
            if WK is None or We is None:  # a blocked fit: the factor over its blocks
                if stacked is None:
                    raise Unblocked("a step needs the stacked system")
                Rb = stacked()
            else:
                Rb = cast(FloatArray, np.linalg.qr(np.column_stack([WK * S, -(We + WK @ d)]),
                                                   mode="r"))
            cache = {} if cache is None else cache
            cache["R"], cache["Qtb"] = Rb[:N, :N], Rb[:N, N]
        A = np.vstack([cache["R"], np.diag(prior_mask.astype(float)), np.sqrt(mu) * np.eye(N)])
        rhs = np.concatenate([cache["Qtb"], np.zeros(N), np.sqrt(mu) * q_k])
        cut = np.finfo(float).eps * (M + 2 * N)  # lstsq's default for the full system
        return cast(FloatArray, np.linalg.lstsq(A, rhs, rcond=cut)[0])
    assert We is not None  # with WK (only a blocked fit passes neither)
    A = np.vstack([WK * S, np.diag(prior_mask.astype(float)), np.sqrt(mu) * np.eye(N)])
    rhs = np.concatenate([-(We + WK @ d), np.zeros(N), np.sqrt(mu) * q_k])
    return cast(FloatArray, np.linalg.lstsq(A, rhs, rcond=None)[0])


COV_PIVOT_RATIO = 1e-4
"""Smallest pivot ratio of the equilibrated posterior information that ``_posterior_cov``
inverts by Cholesky (cond < ~1e8); below it the SVD of the stacked system."""


def _safe_cholesky(H: FloatArray, ratio: float = STEP_PIVOT_RATIO) -> FloatArray | None:
    """Lower Cholesky factor of the symmetric (N, N) ``H`` (LAPACK directly: scipy's wrappers
    cost more here), or None when ``H`` is not safely positive definite: the factorisation
    fails or its pivots span more than ``STEP_PIVOT_RATIO``."""
    c, info = _potrf(H, lower=True)
    if info != 0:
        return None
    piv = c.diagonal()  # > 0 after a successful factorisation
    return cast(FloatArray, c) if piv.min() > ratio * piv.max() else None


def _posterior_cov(info: FloatArray, D: FloatArray, prior_mask: npt.NDArray[np.bool_],
                   rows: int | None = None) -> FloatArray:
    """(N, N) posterior covariance of q, (D^T D + P^T P)^-1 (``info``), P = diag(prior_mask).

    By Cholesky when ``info`` is safely positive definite (``_safe_cholesky``). Otherwise
    from the SVD of the stacked [D; P] = U s V^T as V diag(1/s^2) V^T, which never forms
    D^T D: where the data see one combination of parameters with a huge weight and the rest
    only through the prior, forming D^T D + I loses the prior's 1 below the rounding of the
    data's part, and its pseudo-inverse would report a direction only the prior bounds as
    known exactly (std 1e-11 instead of the prior's). A direction neither the data nor a
    prior see (s ~ 0) is dropped, as by the pseudo-inverse (the rank check refuses it)."""
    c = _safe_cholesky(info)
    if c is not None:
        inv, err = _potri(c, lower=True)
        if err == 0:
            return cast(FloatArray, np.tril(inv) + np.tril(inv, -1).T)
    M = D.shape[0] if rows is None else rows
    g = np.sqrt(np.diag(info))
    if M > TALL_ROWS and np.all(g > 0):  # as ``_step``: a wide prior, not the data, may
        # span the diagonal; Jacobi-equilibrated, and trusted only while its condition
        # number stays below ~1e8 (the formed matrix then holds its smallest eigenvalue to
        # ~1e-8: a prior swamped by the data off the axes fails this and takes the SVD)
        c = _safe_cholesky(info / np.outer(g, g), COV_PIVOT_RATIO)
        if c is not None:
            inv, err = _potri(c, lower=True)
            if err == 0:
                return cast(FloatArray, (np.tril(inv) + np.tril(inv, -1).T) / np.outer(g, g))
    A = np.vstack([D, np.diag(prior_mask.astype(float))])
    _, s, vt = np.linalg.svd(A, full_matrices=False)
    # ``rows``: D is the triangular factor of a stacked D of that many rows (a blocked fit)
    size = max(A.shape) if rows is None else max(rows + D.shape[1], D.shape[1])
    keep = s > s[0] * size * np.finfo(float).eps if s.size else s > 0
    return cast(FloatArray, (vt[keep].T / s[keep] ** 2) @ vt[keep])


def _corrections(r: FloatArray, Q: FloatArray, L: FloatArray, Jq: FloatArray,
                 sig_t: FloatArray, sig_y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(v_theta (m, n), v_y (m, C)): v = -Sigma_x J^T lambda with lambda_i = Q_i^-1 r_i,
    r = e + K dd (``dd`` = phi_bar - phi + delta on the free parameters, mm/rad)."""
    lam: FloatArray
    if L.ndim == 1:  # diagonal Q = Sigma_y
        lam = r / L**2
    elif Q.shape[1] > 1:
        lam = cast(FloatArray, np.linalg.solve(Q, r[:, :, None])[:, :, 0])
    else:
        lam = r / Q[:, :, 0]
    v_theta = -(sig_t**2) * np.einsum("mcn,mc->mn", Jq, lam)
    return v_theta, (sig_y**2) * lam


def _merit(pb: LoopProblem, phi: FloatArray, S: FloatArray, prior_mask: npt.NDArray[np.bool_],
           sig_t: FloatArray, sig_y: FloatArray
           ) -> tuple[float, tuple[FloatArray, FloatArray, FloatArray]]:
    """Effective-variance chi-square at the measured values: the step-control merit.

    Returns the merit and the loop function's evaluation at (phi, theta_bar).

    sum_i ||L_i^-1 (g(theta_bar_i; phi) - y_bar_i)||^2 + ||P (phi - phi_bar) / S||^2, with
    Q_i linearised at theta_bar. It agrees with the Gauss-Helmert objective to first order.
    """
    ev = pb.g(phi, pb.theta_bar)
    return _merit_of(pb, phi, ev, S, prior_mask, sig_t, sig_y), ev


def _merit_of(pb: LoopProblem, phi: FloatArray, ev: tuple[FloatArray, FloatArray, FloatArray],
              S: FloatArray, prior_mask: npt.NDArray[np.bool_], sig_t: FloatArray,
              sig_y: FloatArray) -> float:
    """``_merit`` from an evaluation ``ev = pb.g(phi, pb.theta_bar)`` already at hand."""
    g, _, Jq = ev
    _, L = _whiten(Jq, sig_t, sig_y)
    e = _apply_winv(L, (g - pb.y_bar)[:, :, None])
    q = (phi[pb.free] - pb.phi_bar[pb.free]) / S
    return _with_prior(float(np.sum(e * e)), q, prior_mask)


STEP_FAILED = "step control failed: no step reduces the chi-square"


def _column_scale(G: FloatArray, prior_mask: npt.NDArray[np.bool_], prior: FloatArray
                  ) -> FloatArray:
    """S of the first step: the prior std where a prior exists, else 1 / the column norm
    of the whitened Jacobian (from its Gram matrix ``G``; 1 for a zero column)."""
    norms = np.sqrt(np.diag(G))
    norms = np.where(norms == 0, 1.0, norms)
    return cast(FloatArray, np.where(prior_mask, prior, 1.0 / norms))


def _with_prior(data: float, q: FloatArray, prior_mask: npt.NDArray[np.bool_]) -> float:
    """The merit: the data's whitened sum of squares and ||P q||^2 (inf if not finite)."""
    val = float(data + np.sum((q * prior_mask) ** 2))
    return val if np.isfinite(val) else np.inf


def _step_control(step: Callable[[float], FloatArray],
                  trial: Callable[[FloatArray], tuple[float, Any]], merit: float, M: int,
                  mu: float, scale: float) -> tuple[FloatArray, Any, float, float] | None:
    """The step control of every iteration (``solve``): the step ``step(mu)`` is tried,
    ``trial(q)`` -> (its merit, what the caller keeps of its evaluation), and accepted when
    it does not raise the merit; otherwise a Levenberg-Marquardt term mu is raised tenfold
    (from 1e-4 of the mean diagonal ``scale``), at most 30 times. Returns (q, the kept
    evaluation, its merit, mu), or None when no step reduces the chi-square."""
    for _ in range(30):
        q = step(mu)
        merit_c, kept = trial(q)
        if merit_c <= merit * (1 + 1e-6) + 1e-12 * M:
            return q, kept, merit_c, mu
        mu = max(10 * mu, 1e-4 * scale)
    return None


def _step_at(DtD: FloatArray, Dtb: FloatArray, prior_mask: npt.NDArray[np.bool_],
             q_k: FloatArray, WK: FloatArray | None, We: FloatArray | None, d: FloatArray,
             S: FloatArray, cache: dict, stacked: Callable[[], FloatArray] | None = None,
             rows: int = 0) -> Callable[[float], FloatArray]:
    """``_step`` of one linearisation as a function of mu (for ``_step_control``)."""
    def step(mu: float) -> FloatArray:
        return _step(DtD, Dtb, prior_mask, mu, q_k, WK, We, d, S, cache, stacked=stacked,
                     rows=rows)
    return step


def _converged(q: FloatArray, q_k: FloatArray, damped: bool, xtol: float) -> bool:
    """``solve``'s stopping rule: an undamped step whose change of the scaled estimate is
    below xtol (1 + |q|)."""
    dq = q - q_k
    return not damped and bool(np.sqrt(dq @ dq) <= xtol * (1 + np.sqrt(q @ q)))


def solve(problem: LoopProblem, *, max_iter: int = 50, xtol: float = 1e-10,
          directions: bool = True, start_normal: Normal | None = None) -> LoopSolution:
    """Run the Gauss-Helmert iteration to convergence.

    Each step is the Gauss-Helmert step of the method note. It is accepted when it does not
    increase the effective-variance chi-square (``_merit``); otherwise a Levenberg-Marquardt
    term mu ||q - q_k||^2 is added and raised tenfold until it does (mu returns to 0 as
    steps succeed, so the converged point is the undamped Gauss-Helmert one).

    Convergence: an undamped step whose change of the scaled estimate ``q`` is below
    ``xtol * (1 + |q|)``. The iteration stops after ``max_iter`` steps otherwise
    (``converged=False``).

    Each step solves the normal equations of the stacked system by Cholesky (``_step``).
    ``directions``: compute the SVD of the final scaled Jacobian (``singular_values``,
    ``right_vectors``, the error directions of paper section 5.3); when False both are empty
    (a (0,) and a (N, 0) array) and the SVD is skipped.

    ``start_normal``: a blocked fit's ``Normal`` at the start (``normal_equations`` with
    this problem's sigma_y at phi_start, or phi_bar without one), when the caller has it
    (``identify``'s rank check): one evaluation less.
    """
    pb = problem
    if is_blocked(pb.y_bar.size) and row_loop(pb.g, 0, 1) is not None:
        try:
            if not np.asarray(pb.sigma_theta).any():
                return _solve_blocked(pb, max_iter=max_iter, xtol=xtol,
                                      directions=directions, start_normal=start_normal)
            if pb.y_bar.shape[1] == 1:
                return _solve_blocked_joints(pb, max_iter=max_iter, xtol=xtol,
                                             directions=directions)
        except Unblocked:
            pass  # the loop function cannot be evaluated by rows: the whole fit as below
    free = np.asarray(pb.free)
    m, n = pb.theta_bar.shape
    M = pb.y_bar.size  # m C equations
    sig_t = np.asarray(pb.sigma_theta, dtype=float)
    sig_y = np.asarray(pb.sigma_y, dtype=float)
    prior = np.asarray(pb.prior_std, dtype=float)
    prior_mask = np.isfinite(prior)
    exact_joints = not sig_t.any()
    phi_bar_f = pb.phi_bar[free]

    phi = (pb.phi_bar if pb.phi_start is None else np.asarray(pb.phi_start, dtype=float)).copy()
    theta = pb.theta_bar.copy()
    y = pb.y_bar.copy()
    converged = False
    message = f"no convergence in {max_iter} iterations"
    S: FloatArray | None = None
    mu = 0.0
    merit = np.inf
    iterations = 0
    v_theta = np.zeros_like(theta)
    v_y = np.zeros_like(y)
    # every point is evaluated once: ev_bar is g at (phi, theta_bar) (the merit's evaluation,
    # and the linearisation point whenever theta = theta_bar, e.g. with exact joints)
    ev_bar: tuple[FloatArray, FloatArray, FloatArray] | None = None
    theta_is_bar = True
    # (r = e + K dd, Q, L, Jq) of the last accepted step: its measurement corrections (r,
    # not K: an (m, N) array less held from one step to the next)
    last: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None
    last = None
    for it in range(1, max_iter + 1):
        iterations = it
        if theta_is_bar and ev_bar is not None:
            ev = ev_bar
        else:
            ev = pb.g(phi, theta)
            if theta_is_bar:
                ev_bar = ev
        g, K_all, Jq = ev
        K = K_all if pb.k_free_only else K_all[:, :, free]
        # w = f + J_i (x_bar - x^k) + K (phi_bar - phi) = e + K d, with f = g - y,
        # J_i (x_bar - x^k) = Jq (theta_bar - theta) - (y_bar - y), e = g - y_bar + Jq
        # (theta_bar - theta) (the Jq term is 0 when theta = theta_bar: exact joints)
        d = phi_bar_f - phi[free]
        e = g - pb.y_bar
        if not theta_is_bar:
            e = e + np.einsum("mcn,mn->mc", Jq, pb.theta_bar - theta)
        Q, L = _whiten(Jq, sig_t, sig_y)
        WK = _apply_winv(L, K).reshape(M, free.size)
        We = _apply_winv(L, e[:, :, None]).reshape(M)
        # D = W K S and b = -W w enter only through D^T D = S G S and D^T b = -S h, with
        # G = (WK)^T WK and h = (WK)^T W w = (WK)^T W e + G d: one pass over WK each
        G = WK.T @ WK
        h = WK.T @ We + G @ d
        if S is None:
            S = _column_scale(G, prior_mask, prior)
            merit = (_merit_of(pb, phi, ev_bar, S, prior_mask, sig_t, sig_y)
                     if theta_is_bar and ev_bar is not None
                     else _merit(pb, phi, S, prior_mask, sig_t, sig_y)[0])
        q_k = (phi[free] - phi_bar_f) / S
        DtD, Dtb = G * np.outer(S, S), -S * h
        scale = float(np.trace(DtD)) / free.size or 1.0
        whole_step = _step_at(DtD, Dtb, prior_mask, q_k, WK, We, d, S, {})

        def whole_trial(q: FloatArray, S: FloatArray = S) -> tuple[float, Any]:
            phi_c = pb.phi_bar.copy()
            phi_c[free] = phi_bar_f + S * q
            merit_c, ev_c = _merit(pb, phi_c, S, prior_mask, sig_t, sig_y)
            return merit_c, (phi_c, ev_c)

        taken = _step_control(whole_step, whole_trial, merit, M, mu, scale)
        if taken is None:
            message = STEP_FAILED
            break
        q, (phi_c, ev_c), merit_c, mu = taken
        del whole_step, whole_trial  # they hold this step's (m, N) arrays
        damped = mu > 0
        # the corrections v of the measurements at the step (lambda_i = Q^-1 (w + K delta)):
        # with exact joints they move nothing the next step uses, so they are computed once,
        # from the last accepted step, after the loop
        last = (e + K @ (d + S * q), Q, L, Jq)
        del K, WK  # before the next step allocates its own (m, N) arrays
        phi = phi_c
        ev_bar = ev_c
        if exact_joints:  # v_theta = 0, theta = theta_bar
            theta_is_bar = True
        else:
            v_theta, v_y = _corrections(*last, sig_t, sig_y)
            theta = pb.theta_bar + v_theta
            theta_is_bar = not np.any(v_theta)
        merit = merit_c
        if _converged(q, q_k, damped, xtol):
            converged = True
            message = f"converged: step change below xtol={xtol:g}"
            break
        mu = mu / 10 if mu > 1e-9 * scale else 0.0
    if exact_joints and last is not None:
        v_theta, v_y = _corrections(*last, sig_t, sig_y)
    y = pb.y_bar + v_y
    assert S is not None

    # statistics at the converged point (one more linearisation, consistent with phi, theta)
    g, K_all, Jq = ev_bar if theta_is_bar and ev_bar is not None else pb.g(phi, theta)
    K = K_all if pb.k_free_only else K_all[:, :, free]
    Q, L = _whiten(Jq, sig_t, sig_y)
    WK = _apply_winv(L, K)  # a new array (never a view of K): scaled in place below
    C = K.shape[1]
    del K
    WK *= S
    D = WK.reshape(m * C, free.size)
    chi2_meas = float(np.sum(v_theta**2 / np.where(sig_t > 0, sig_t**2, np.inf))
                      + np.sum(v_y**2 / sig_y**2))
    q_final = (phi[free] - phi_bar_f) / S
    chi2 = chi2_meas + float(np.sum((q_final * prior_mask) ** 2))
    if directions:
        s, vt = svd_values_vectors(D)
    else:
        s, vt = np.zeros(0), np.zeros((0, free.size))
    info = D.T @ D
    info[np.diag_indices_from(info)] += prior_mask
    cov_q = _posterior_cov(info, D, prior_mask)
    covariance = (S[:, None] * cov_q) * S[None, :]
    g0, _, Jq0 = ev_bar if ev_bar is not None else pb.g(phi, pb.theta_bar)
    misclosure = g0 - pb.y_bar
    _, L0 = _whiten(Jq0, sig_t, sig_y)
    normalised = _apply_winv(L0, misclosure[:, :, None])[:, :, 0]
    return LoopSolution(
        phi=phi, theta=theta, y=y, chi2=chi2, D=D, S=S, prior_mask=prior_mask,
        covariance=covariance, misclosure=misclosure, normalised=normalised,
        singular_values=s, right_vectors=vt.T, iterations=iterations, converged=converged,
        message=message,
    )


def _solve_blocked(pb: LoopProblem, *, max_iter: int, xtol: float, directions: bool,
                   start_normal: Normal | None = None) -> LoopSolution:
    """``solve`` with exact joints over ``BLOCK_ROWS`` rows at a time (``BLOCKED_ROWS``).

    The same iteration as ``solve`` in the exact-joint case: the same steps (``_step`` on
    the same normal equations, summed over blocks instead of formed from the stacked
    system), the same step control and stopping rule, so the same solution to rounding.
    The measurement corrections are the residuals at the solution (``solve`` takes them
    from the linearisation of the last step, which differs by the square of a step below
    ``xtol``). Raises ``Unblocked`` when the loop function cannot be evaluated by rows."""
    free = np.asarray(pb.free)
    M = pb.y_bar.size
    sig_y = np.asarray(pb.sigma_y, dtype=float)
    prior = np.asarray(pb.prior_std, dtype=float)
    prior_mask = np.isfinite(prior)
    phi_bar_f = pb.phi_bar[free]
    _, L = _diagonal_q(sig_y)

    def at(phi: FloatArray) -> Normal:
        return normal_equations(pb.g, phi, pb.theta_bar, free, pb.y_bar, L,
                                k_free_only=pb.k_free_only)

    def merit_of(nq: Normal, phi: FloatArray, S: FloatArray) -> float:
        return _with_prior(nq.ee, (phi[free] - phi_bar_f) / S, prior_mask)

    phi = (pb.phi_bar if pb.phi_start is None else np.asarray(pb.phi_start, dtype=float)).copy()
    converged = False
    message = f"no convergence in {max_iter} iterations"
    S: FloatArray | None = None
    mu = 0.0
    merit = np.inf
    iterations = 0
    nq = at(phi) if start_normal is None else start_normal
    for it in range(1, max_iter + 1):
        iterations = it
        d = phi_bar_f - phi[free]
        G = nq.G
        h = nq.t + G @ d
        if S is None:
            S = _column_scale(G, prior_mask, prior)
            merit = merit_of(nq, phi, S)
        q_k = (phi[free] - phi_bar_f) / S
        DtD, Dtb = G * np.outer(S, S), -S * h
        scale = float(np.trace(DtD)) / free.size or 1.0

        def stacked(phi: FloatArray = phi, d: FloatArray = d, S: FloatArray = S) -> FloatArray:
            return blocked_qr(pb.g, phi, pb.theta_bar, free, pb.y_bar, L, S=S, d=d,
                              k_free_only=pb.k_free_only)

        def trial(q: FloatArray, S: FloatArray = S) -> tuple[float, Any]:
            phi_c = pb.phi_bar.copy()
            phi_c[free] = phi_bar_f + S * q
            nq_c = at(phi_c)
            return merit_of(nq_c, phi_c, S), (phi_c, nq_c)

        taken = _step_control(
            _step_at(DtD, Dtb, prior_mask, q_k, None, None, d, S, {}, stacked=stacked, rows=M),
            trial, merit, M, mu, scale)
        if taken is None:
            message = STEP_FAILED
            break
        q, (phi, nq), merit, mu = taken
        damped = mu > 0
        if _converged(q, q_k, damped, xtol):
            converged = True
            message = f"converged: step change below xtol={xtol:g}"
            break
        mu = mu / 10 if mu > 1e-9 * scale else 0.0
    assert S is not None
    # statistics at the solution, from its normal equations and triangular factor
    v_y = nq.e  # lambda_i = Q^-1 r_i, v_y = Sigma_y lambda_i = r_i with exact joints
    q_final = (phi[free] - phi_bar_f) / S
    chi2 = nq.ee + float(np.sum((q_final * prior_mask) ** 2))
    info = nq.G * np.outer(S, S)
    info[np.diag_indices_from(info)] += prior_mask
    R = blocked_r(pb.g, phi, pb.theta_bar, free, pb.y_bar, L, nq.G,
                  k_free_only=pb.k_free_only) * S  # of D = W K S: D^T D = R^T R
    cov_q = _posterior_cov(info, R, prior_mask, rows=M)  # [R; P] has [D; P]'s SVD
    covariance = (S[:, None] * cov_q) * S[None, :]
    if directions:
        s, vt = svd_values_vectors(R)
    else:
        s, vt = np.zeros(0), np.zeros((0, free.size))
    return LoopSolution(
        phi=phi, theta=pb.theta_bar.copy(), y=pb.y_bar + v_y, chi2=chi2,
        D=np.zeros((0, free.size)), S=S, prior_mask=prior_mask, covariance=covariance,
        misclosure=nq.e, normalised=_apply_winv(L, nq.e[:, :, None])[:, :, 0],
        singular_values=s, right_vectors=vt.T, iterations=iterations, converged=converged,
        message=message, blocked=True, r_factor=R, normal=nq,
    )


def _solve_blocked_joints(pb: LoopProblem, *, max_iter: int, xtol: float,
                          directions: bool) -> LoopSolution:
    """``solve`` with joint noise (the Gauss-Helmert iteration) for one output per point
    (C = 1: plane touches), over ``BLOCK_ROWS`` rows at a time.

    The same iteration as ``solve``: per step one evaluation at the linearisation point
    (phi, theta), which keeps the free-parameter Jacobian K (m, N) once (for the
    measurement corrections after the step, r = e + K dd) but none of the whole path's
    copies and whitened products, and one evaluation per trial at (phi, theta_bar) for the
    merit. The whitening is per touch, Q_i = Jq_i Sigma_theta Jq_i^T + sigma_y^2. The
    statistics at the solution come from its triangular factor (``_r_of_rows`` on the
    stored K), and ``normal`` carries the normal equations at (phi, theta_bar), whitened by
    sigma_y alone, for the caller's rank check and sensitivities."""
    free = np.asarray(pb.free)
    m, n = pb.theta_bar.shape
    N = free.size
    M = m
    sig_t = np.asarray(pb.sigma_theta, dtype=float)
    sig_y = float(np.asarray(pb.sigma_y, dtype=float)[0])
    prior = np.asarray(pb.prior_std, dtype=float)
    prior_mask = np.isfinite(prior)
    phi_bar_f = pb.phi_bar[free]
    y_bar = pb.y_bar[:, 0]
    st2 = sig_t**2
    K: FloatArray | None = None  # the Jacobian (every column) at the linearisation point
    e = np.empty(m)
    Q = np.empty(m)
    Jq = np.empty((m, n))

    def linearise(phi: FloatArray, theta: FloatArray, at_bar: bool
                  ) -> tuple[FloatArray, FloatArray]:
        """K, e, Q, Jq at (phi, theta) into the arrays above; returns (G, t) whitened.
        Every column of K is kept and summed (a copy of the free ones would cost more than
        the few extra columns), the free ones are picked from the sums."""
        nonlocal K
        GA: FloatArray | None = None
        tA: FloatArray | None = None
        for a, b, gb in _row_blocks(pb.g, m):
            out, K_all, Jq_b = gb(phi, theta[a:b])
            if K is None:
                K = np.empty((m, K_all.shape[2]))
            K[a:b] = K_all[:, 0, :]
            Jq[a:b] = Jq_b[:, 0, :]
            Q[a:b] = (Jq[a:b] ** 2) @ st2 + sig_y**2
            e[a:b] = out[:, 0] - y_bar[a:b]
            if not at_bar:
                e[a:b] += np.einsum("mn,mn->m", Jq[a:b], pb.theta_bar[a:b] - theta[a:b])
            w = 1.0 / np.sqrt(Q[a:b])
            WK = K[a:b] * w[:, None]
            GAb, tAb = WK.T @ WK, WK.T @ (e[a:b] * w)
            GA = GAb if GA is None else GA + GAb
            tA = tAb if tA is None else tA + tAb
        assert GA is not None and tA is not None
        if pb.k_free_only:
            return GA, tA
        return GA[np.ix_(free, free)], tA[free]

    def cols() -> npt.NDArray[np.intp]:
        """The free columns' positions in K."""
        return np.arange(N) if pb.k_free_only else free

    def at_bar(phi: FloatArray) -> tuple[float, FloatArray, FloatArray, Normal]:
        """The merit's sum at (phi, theta_bar), the misfit (m,) and its whitening Q (m,),
        and the normal equations there (whitened by sigma_y, every column)."""
        total = 0.0
        g0 = np.empty(m)
        Q0 = np.empty(m)
        GA: FloatArray | None = None
        tA: FloatArray | None = None
        for a, b, gb in _row_blocks(pb.g, m):
            out, K_all, Jq_b = gb(phi, pb.theta_bar[a:b])
            g0[a:b] = out[:, 0] - y_bar[a:b]
            Q0[a:b] = (Jq_b[:, 0, :] ** 2) @ st2 + sig_y**2
            total += float(np.sum(g0[a:b] ** 2 / Q0[a:b]))
            Kc = K_all[:, 0, :]
            GAb, tAb = Kc.T @ Kc, Kc.T @ g0[a:b]
            GA = GAb if GA is None else GA + GAb
            tA = tAb if tA is None else tA + tAb
        assert GA is not None and tA is not None
        w2 = 1.0 / sig_y**2
        GA, tA = GA * w2, tA * w2
        ee = float(g0 @ g0) * w2
        return total, g0, Q0, _normal(GA, tA, ee, g0[:, None], free, pb.k_free_only)

    def merit_of(total: float, phi: FloatArray, S: FloatArray) -> float:
        return _with_prior(total, (phi[free] - phi_bar_f) / S, prior_mask)

    phi = (pb.phi_bar if pb.phi_start is None else np.asarray(pb.phi_start, dtype=float)).copy()
    theta = pb.theta_bar.copy()
    theta_is_bar = True
    v_theta = np.zeros_like(theta)
    v_y = np.zeros(m)
    converged = False
    message = f"no convergence in {max_iter} iterations"
    S: FloatArray | None = None
    mu = 0.0
    merit = np.inf
    iterations = 0
    bar: tuple[float, FloatArray, FloatArray, Normal] | None = None
    for it in range(1, max_iter + 1):
        iterations = it
        G, t = linearise(phi, theta, theta_is_bar)
        d = phi_bar_f - phi[free]
        h = t + G @ d
        if S is None:
            S = _column_scale(G, prior_mask, prior)
            if theta_is_bar:  # the linearisation is at theta_bar: its own merit
                merit = merit_of(float(np.sum(e * e / Q)), phi, S)
            else:
                bar = at_bar(phi)
                merit = merit_of(bar[0], phi, S)
        q_k = (phi[free] - phi_bar_f) / S
        DtD, Dtb = G * np.outer(S, S), -S * h
        scale = float(np.trace(DtD)) / free.size or 1.0

        def stacked(d: FloatArray = d, S: FloatArray = S) -> FloatArray:
            assert K is not None
            Kb = K

            def augmented(a: int, b: int) -> FloatArray:
                w = 1.0 / np.sqrt(Q[a:b])
                WK = Kb[a:b][:, cols()] * w[:, None]
                return np.column_stack([WK * S, -(e[a:b] * w + WK @ d)])
            return _tsqr(augmented(a, min(a + BLOCK_ROWS, m)) for a in range(0, m, BLOCK_ROWS))

        def trial_bar(q: FloatArray, S: FloatArray = S) -> tuple[float, Any]:
            phi_c = pb.phi_bar.copy()
            phi_c[free] = phi_bar_f + S * q
            bar_c = at_bar(phi_c)
            return merit_of(bar_c[0], phi_c, S), (phi_c, bar_c)

        taken = _step_control(
            _step_at(DtD, Dtb, prior_mask, q_k, None, None, d, S, {}, stacked=stacked, rows=M),
            trial_bar, merit, M, mu, scale)
        if taken is None:
            message = STEP_FAILED
            break
        q, (phi_c, bar_c), merit_c, mu = taken
        damped = mu > 0
        # the corrections of the measurements at the step: lambda_i = Q_i^-1 (e + K dd)
        assert K is not None
        dd = np.zeros(K.shape[1])
        dd[cols()] = d + S * q
        lam = (e + K @ dd) / Q
        v_theta = -st2 * Jq * lam[:, None]
        v_y = sig_y**2 * lam
        theta = pb.theta_bar + v_theta
        theta_is_bar = not np.any(v_theta)
        phi, merit, bar = phi_c, merit_c, bar_c
        if _converged(q, q_k, damped, xtol):
            converged = True
            message = f"converged: step change below xtol={xtol:g}"
            break
        mu = mu / 10 if mu > 1e-9 * scale else 0.0
    assert S is not None
    # statistics at the converged point (one more linearisation, consistent with phi, theta)
    G, _ = linearise(phi, theta, theta_is_bar)
    chi2_meas = float(np.sum(v_theta**2 / np.where(sig_t > 0, st2, np.inf))
                      + np.sum(v_y**2) / sig_y**2)
    q_final = (phi[free] - phi_bar_f) / S
    chi2 = chi2_meas + float(np.sum((q_final * prior_mask) ** 2))
    info = G * np.outer(S, S)
    info[np.diag_indices_from(info)] += prior_mask
    assert K is not None
    R = _r_of_rows(K, cols(), 1.0 / np.sqrt(Q), G) * S  # of D = W K S: D^T D = R^T R
    cov_q = _posterior_cov(info, R, prior_mask, rows=M)
    covariance = (S[:, None] * cov_q) * S[None, :]
    if directions:
        s, vt = svd_values_vectors(R)
    else:
        s, vt = np.zeros(0), np.zeros((0, N))
    if bar is None:
        bar = at_bar(phi)
    _, g0, Q0, nq = bar
    return LoopSolution(
        phi=phi, theta=theta, y=pb.y_bar + v_y[:, None], chi2=chi2,
        D=np.zeros((0, N)), S=S, prior_mask=prior_mask, covariance=covariance,
        misclosure=g0[:, None], normalised=(g0 / np.sqrt(Q0))[:, None],
        singular_values=s, right_vectors=vt.T, iterations=iterations, converged=converged,
        message=message, blocked=True, r_factor=R, normal=nq,
    )


def _r_of_rows(K: FloatArray, cols: npt.NDArray[np.intp], w: FloatArray, G: FloatArray
               ) -> FloatArray:
    """(N, N) R with R^T R = D^T D for D = diag(w) K[:, cols] (K held, the Gram ``G`` of D
    given):
    the Gram's Cholesky factor where as exact (``GRAM_COND_LIMIT``), else Householder QR
    over ``BLOCK_ROWS`` blocks."""
    R = _gram_factor(G)
    if R is not None:
        return R
    return _tsqr(K[a:a + BLOCK_ROWS][:, cols] * w[a:a + BLOCK_ROWS, None]
                 for a in range(0, K.shape[0], BLOCK_ROWS))
