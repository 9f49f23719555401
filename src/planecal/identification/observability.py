"""Observability indices and identifiability of a plane-calibration Jacobian.

Everything here works on an identification Jacobian ``J`` (m, N): one row per touch
(d p_z / d parameter, mm/mm or mm/rad), one column per free parameter. The indices are
defined once, here (method note section 5), on ``J`` with unit-norm columns; the singular
values s_1 >= ... >= s_N are padded with zeros when m < N.

Identifiability rule (``identifiability``). A parameter combination is *undeterminable* when

- exact: it is a right singular vector of the column-scaled ``J_s`` (unit-norm columns) with
  s_i <= rtol * s_1 (always; without sigma this is the only test), or
- noise (sigma, the plane noise in mm, given): measured in bound units (lengths per
  ``length_bound`` = 1000 mm, angles per ``angle_bound`` = 1 rad) its predicted std
  sigma / s_i(J diag(bound)) exceeds 1, i.e. the touches cannot place it within 1 m or 1 rad.

A column whose norm is at most ``rtol`` times the largest column norm is treated as zero
(round-off, e.g. gamma6 when the probe stays normal to the plane).

``observability_report`` puts it together for a plane problem (``planecal observability``):
the indices of its Jacobian, the identifiability and predicted std of its projected Jacobian
(``PlaneProblem.projected_jacobian``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt

from planecal.core.model import parse_name
from planecal.core.planes import is_plane_param
from planecal.core.problem import PlaneProblem, is_length, std_display
from planecal.core.solver import GRAM_COND_LIMIT, svd_values_vectors
from planecal.errors import IdentifiabilityError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

LIST_WEIGHT = 0.1
"""Parameters with |weight| >= this are named in a direction."""
SINGLE_WEIGHT = 0.95
"""A direction is 'single' when one |weight| exceeds this (over 90% of its squared norm)."""
SCALE_COSINE = 0.99
"""A direction is 'scale' when |cos| with the vector of length values exceeds this."""
N_WEAK = 3



def _scipy_linalg():
    """scipy.linalg, imported at the first pivoted QR or null space (not at import: ~0.15 s
    that ``planecal --help`` should not pay)."""
    import scipy.linalg  # deferred: heavy (see the docstring)

    return scipy.linalg

def column_scaled(jacobian: FloatArray, *, rtol: float = 1e-10) -> tuple[FloatArray, FloatArray]:
    """Scale the columns of ``jacobian`` (m, N) to unit norm.

    Returns the scaled (m, N) matrix and the (N,) column norms (units of the column). Columns
    with norm <= ``rtol`` * the largest norm are returned as zero columns (their norm as is).
    """
    J = np.asarray(jacobian, dtype=float)
    if J.ndim != 2:
        raise ValueError(f"jacobian must be 2-D (m, N), got shape {J.shape}")
    norms = np.linalg.norm(J, axis=0)
    top = norms.max(initial=0.0)
    live = norms > rtol * top
    scaled = np.zeros_like(J)
    scaled[:, live] = J[:, live] / norms[live]
    return scaled, norms


def _svd(scaled: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(N,) singular values, zero-padded when m < N, and (N, N) right vectors as columns."""
    m, N = scaled.shape
    # thin SVD unless m < N, where the full V is needed for the missing directions; above
    # solver.TALL_ROWS rows through the triangular factor (no (m, N) left vectors)
    s, vt = svd_values_vectors(scaled, full_matrices=m < N)
    return np.concatenate([s, np.zeros(N - s.size)]), vt.T


@dataclass(frozen=True)
class Indices:
    """Observability indices of a column-scaled Jacobian (method note section 5).

    O1 = (s_1...s_L)^(1/L) / sqrt(m) (D-optimality), O2 = s_L / s_1, O3 = s_L
    (E-optimality), O4 = s_L^2 / s_1 (noise amplification index, the seed's NAI),
    O5 = 1 / sum 1/s_i, A_optimality = 1 / sum s_i^-2, condition_number = s_1 / s_L.
    """

    O1: float
    O2: float
    O3: float
    O4: float
    O5: float
    A_optimality: float
    condition_number: float
    singular_values: FloatArray

    def as_dict(self) -> dict[str, float]:
        """The RESULT.json ``observability`` object: keys O1..O5 and A_optimality."""
        return {"O1": self.O1, "O2": self.O2, "O3": self.O3, "O4": self.O4, "O5": self.O5,
                "A_optimality": self.A_optimality}


def indices_from_singular_values(s: FloatArray, m: int) -> Indices:
    """Indices from the (L,) singular values (descending, zeros allowed) of m rows."""
    s = np.asarray(s, dtype=float)
    if s.size == 0:  # no column or no row: nothing is observable
        return Indices(O1=0.0, O2=0.0, O3=0.0, O4=0.0, O5=0.0, A_optimality=0.0,
                       condition_number=np.inf, singular_values=s)
    s1, sl = float(s[0]), float(s[-1])
    if sl <= 0.0:
        o1 = o5 = a_opt = 0.0
        cond = np.inf
    else:
        o1 = float(np.exp(np.mean(np.log(s)))) / np.sqrt(m)
        r = sl / s  # in (0, 1]: no overflow for a near-singular pose set
        o5 = float(sl / np.sum(r))
        a_opt = float(sl * (sl / np.sum(r * r)))
        cond = s1 / sl
    return Indices(O1=o1, O2=sl / s1 if s1 > 0 else 0.0, O3=sl, O4=sl**2 / s1 if s1 > 0 else 0.0,
                   O5=o5, A_optimality=a_opt, condition_number=cond, singular_values=s)




def unit_column_singular_values(D: FloatArray) -> FloatArray:
    """(N,) singular values, descending, of ``D`` (M, N) with its columns scaled to unit norm.

    From the (N, N) Gram matrix (one product and ``eigvalsh``, no SVD of the (M, N) matrix)
    when its condition number is below ``GRAM_COND_LIMIT``, where that is exact to
    ~eps cond^2 relative (1e-8 at the limit); by the SVD otherwise (and for a zero column)."""
    D = np.asarray(D, dtype=float)
    G = D.T @ D  # the unit-column Gram matrix is G / (n n^T), n the column norms
    nr = np.sqrt(np.diag(G))
    if D.size and np.all(nr > 0):
        lam = np.linalg.eigvalsh(G / np.outer(nr, nr))[::-1]
        if lam[-1] > lam[0] / GRAM_COND_LIMIT**2:
            return cast(FloatArray, np.sqrt(lam))
    Dn = D / np.where(nr > 0, np.linalg.norm(D, axis=0), 1.0)
    return cast(FloatArray, np.linalg.svd(Dn, compute_uv=False))


def indices(jacobian: FloatArray, *, scaled: bool = False) -> Indices:
    """Observability indices of ``jacobian`` (m, N).

    ``scaled=False`` (default) scales the columns to unit norm first; pass ``scaled=True``
    when the columns already have unit norm.
    """
    J = np.asarray(jacobian, dtype=float)
    if not scaled:
        J = column_scaled(J)[0]
    # the values of the SVD with vectors (_svd): LAPACK's values-only path rounds differently
    # (1e-15), and published numbers (RESULT.json, the paper reproduction) stay bit-stable
    return indices_from_singular_values(_svd(J)[0], J.shape[0])


def indices_from_r(R: FloatArray, m: int) -> Indices:
    """``indices`` of a Jacobian J of ``m`` rows given by an (N, N) triangular factor ``R``
    (J^T J = R^T R: the same singular values and column norms; a blocked fit's
    ``solver.LoopSolution.r_factor``)."""
    return indices_from_singular_values(_svd(column_scaled(R)[0])[0], m)


SCREEN_RTOL = 1e-6
"""``clearly_identifiable`` vouches only for s_N / s_1 above this (100 x the exact test's
1e-8): the Gram-matrix singular values it uses are accurate to ~1e-9 s_1 there."""


def clearly_identifiable(jacobian: FloatArray, *, sigma: float | None = None,
                         length_mask: BoolArray | None = None, rtol: float = 1e-8,
                         length_bound: float = 1000.0, angle_bound: float = 1.0,
                         names: tuple[str, ...] | None = None) -> bool:
    """True when ``identifiability(jacobian, ...)`` is certainly ``ok``: a cheap screen.

    From the (N, N) Gram matrix of the unit-column J_s (one product and ``eigvalsh``, no SVD
    of the (m, N) matrix): no column below ``SCREEN_RTOL`` of the largest, s_N > SCREEN_RTOL
    s_1 (>> the exact test's ``rtol``), and, with sigma, the noise test through the bound
    s_N(J diag(bound)) >= s_N(J_s) min(norm * bound) > sigma (with 1 % to spare). Every
    direction then passes both tests of ``identifiability`` (and of the thin-SVD check of
    ``points.check_identifiable_points``, whose predicted std per direction is at most
    sigma / (s_N min(norm * bound))). False means "not certain": run the full test, which
    also names the directions; the verdict is the same either way.
    """
    J = np.asarray(jacobian, dtype=float)
    return gram_clearly_identifiable(J.T @ J, J.shape[0], sigma=sigma, length_mask=length_mask,
                                     rtol=rtol, length_bound=length_bound,
                                     angle_bound=angle_bound, names=names)


def gram_clearly_identifiable(G: FloatArray, m: int, *, sigma: float | None = None,
                              length_mask: BoolArray | None = None, rtol: float = 1e-8,
                              length_bound: float = 1000.0, angle_bound: float = 1.0,
                              names: tuple[str, ...] | None = None) -> bool:
    """``clearly_identifiable`` of a Jacobian of ``m`` rows given by its (N, N) Gram matrix
    ``G`` = J^T J alone (a blocked fit never holds J)."""
    N = G.shape[0]
    if m < N or N == 0 or not rtol <= SCREEN_RTOL:
        return False
    if length_mask is None:
        if names is None:
            return False
        length_mask = np.array([is_length(nm) for nm in names])
    norms = np.sqrt(np.diag(G))
    if not (np.all(np.isfinite(norms)) and np.all(norms > SCREEN_RTOL * norms.max())):
        return False
    lam = np.linalg.eigvalsh(G / np.outer(norms, norms))
    if not lam[0] > (SCREEN_RTOL * 10) ** 2 * lam[-1]:
        return False
    if sigma is None or sigma <= 0:
        return True
    s_low = 0.99 * np.sqrt(lam[0])
    bound = norms * np.where(np.asarray(length_mask, dtype=bool), length_bound, angle_bound)
    return bool(s_low * bound.min() > 1.01 * sigma)


def parameter_std(jacobian: FloatArray, sigma: float, *, rtol: float = 1e-10) -> FloatArray:
    """(N,) predicted std of each parameter, sigma * sqrt(diag (J^T J)^-1), in column units.

    ``inf`` for a parameter that lies in an (rtol-) null direction.
    """
    Js, norms = column_scaled(jacobian, rtol=rtol)
    s, V = _svd(Js)
    live = s > rtol * s[0]
    var = (V[:, live] ** 2) @ (1.0 / s[live] ** 2)
    dead = np.any(np.abs(V[:, ~live]) > 1e-8, axis=1) | (norms <= rtol * norms.max(initial=0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        std = sigma * np.sqrt(var) / norms
    return np.where(dead, np.inf, std)


@dataclass(frozen=True)
class NullDirection:
    """A parameter combination the touches cannot (or can only weakly) determine.

    ``weights`` are the signed components of the unit direction, restricted to the named
    ``parameters`` (|weight| >= 0.1, largest first): in column-scaled units (each parameter's
    share of the effect on the touches) for exact and weak directions, in bound units (m,
    rad) for noise-only ones; see ``identifiability``. ``singular_value`` is ||J_s y|| of
    the unit direction y in scaled units. ``predicted_std`` is the one-std displacement of
    the first parameter along the direction, in its unit (mm or rad; huge or inf for an
    exact null), None without sigma. ``kind``: 'scale', 'single' (one |weight| > 0.95) or
    'combination'.
    """

    parameters: tuple[str, ...]
    weights: tuple[float, ...]
    kind: str
    singular_value: float
    predicted_std: float | None
    advice: str


@dataclass(frozen=True)
class Identifiability:
    """Result of ``identifiability``: rank, tolerance and the named null directions."""

    names: tuple[str, ...]
    rank: int
    tolerance: float
    singular_values: FloatArray
    null_directions: tuple[NullDirection, ...]
    weak_directions: tuple[NullDirection, ...]
    n_rows: int = 0
    null_space: FloatArray | None = None
    """(N, k) orthonormal basis of the undeterminable subspace in column-scaled units; the
    scale direction first when ``null_directions[0].kind == 'scale'``."""

    @property
    def ok(self) -> bool:
        return not self.null_directions

    def message(self) -> str:
        """One paragraph naming every null direction and its fix (or the weakest one)."""
        N = len(self.names)
        head = ""
        if self.n_rows < N:
            head = (f"Only {self.n_rows} touch rows for {N} free parameters: at least {N} are "
                    "needed, several times more in practice. ")
        if self.ok:
            text = (f"All {N} free parameters are identifiable (rank {self.rank}, "
                    f"{self.n_rows} touch rows)")
            if self.weak_directions:
                text += "; the weakest direction is " + _describe(self.weak_directions[0])
            return head + text + "."
        k = len(self.null_directions)
        parts = [f"[{i + 1}] {_describe(d)}: {d.advice}"
                 for i, d in enumerate(self.null_directions)]
        return (head + f"The touches cannot determine {k} direction{'s' if k > 1 else ''} of "
                f"the {N} free parameters (rank {self.rank} of {N}, {self.n_rows} touch rows): "
                + " ".join(parts))


def _describe(d: NullDirection) -> str:
    terms = ", ".join(f"{p} {w:+.2f}" for p, w in zip(d.parameters, d.weights, strict=True))
    std = "" if d.predicted_std is None else f", predicted std {d.predicted_std:.3g}"
    return f"{d.kind} ({terms}; s = {d.singular_value:.2g}{std})"


def _row(name: str) -> int:
    """Row of a robot parameter; -1 for a plane parameter (``<label>.u|v|e``)."""
    if is_plane_param(name):
        return -1
    return parse_name(name)[1]


def _scale_candidates(Js: FloatArray, names: tuple[str, ...], weights: FloatArray,
                      protect: tuple[str, ...] = ()) -> list[tuple[str, float]]:
    """Lengths that can fix the scale, best first, with the O4 of the rest once fixed.

    Candidates are the robot-link lengths in the direction (not base row 0, whose lengths
    depend on where the plane is, nor d1, free only in the perpendicular base case where it
    is the plane's height along axis 1, nor the probe row); all its lengths if there is none.
    """
    rows = [_row(nm) for nm in names]
    inside = [k for k, nm in enumerate(names) if is_length(nm) and abs(weights[k]) > 1e-3
              and nm not in protect]
    links = [k for k in inside if 0 < rows[k] < max(rows)  # plane offsets (row -1) excluded
             and names[k] != "d1"]
    o4 = {k: indices(np.delete(Js, k, axis=1), scaled=True).O4 for k in links or inside}
    o4 = {k: v if v > 1e-12 else 0.0 for k, v in o4.items()}  # 0 while other nulls remain
    best = sorted(o4, key=lambda k: (-o4[k], -abs(weights[k])))  # ties: larger share
    return [(names[k], o4[k]) for k in best]


def _advice(kind: str, names: tuple[str, ...], u: FloatArray, lead: str,
            scale_names: list[str]) -> str:
    if kind == "scale":
        eg = " or ".join(f"option fixed={nm}" for nm in (scale_names[:2] or [lead]))
        return (f"lengths are determined only up to a common scale; fix one known link "
                f"length, e.g. {eg}, or give a known plane separation.")
    if kind == "single":
        return (f"fix {lead} (option fixed={lead}) or change the poses so that it moves the tip "
                "along the plane normal.")
    rows = sorted({_row(nm) for nm, w in zip(names, u, strict=True) if abs(w) >= LIST_WEIGHT})
    return (f"only a combination is determined; fix {lead} (option fixed={lead}) or add poses "
            f"that separate the effects of rows {', '.join(map(str, rows))}.")


def _direction(b: FloatArray, to_scaled: FloatArray, Js: FloatArray, norms: FloatArray,
               names: tuple[str, ...], Ls: FloatArray | None, sigma: float | None,
               kind: str | None = None) -> NullDirection:
    """Name the direction ``b`` (N,) given in the metric where it was found.

    ``to_scaled`` (N,) maps it to column-scaled units (ones for the scaled metric),
    ``norms`` (N,) are the column norms (zero columns as 1), ``Ls`` the vector of length values
    in scaled units or None.
    """
    u = b / np.linalg.norm(b)
    if u[np.argmax(np.abs(u))] < 0:
        u = -u
    y = to_scaled * u
    s_eff = float(np.linalg.norm(Js @ y) / np.linalg.norm(y))
    if kind is None:
        if Ls is not None and abs(y @ Ls) > SCALE_COSINE * np.linalg.norm(Ls) * np.linalg.norm(y):
            kind = "scale"
        elif np.max(np.abs(u)) > SINGLE_WEIGHT:
            kind = "single"
        else:
            kind = "combination"
    order = [k for k in np.argsort(-np.abs(u), kind="stable") if abs(u[k]) >= LIST_WEIGHT]
    listed = tuple(names[k] for k in order)
    scale_names = [nm for nm, _ in _scale_candidates(Js, names, y)] if kind == "scale" else []
    std = None
    if sigma is not None:  # the lead parameter's displacement along x = y / norms, per 1 std
        Jx = float(np.linalg.norm(Js @ y))
        std = sigma * abs(y[order[0]]) / norms[order[0]] / Jx if Jx > 0 else np.inf
    return NullDirection(
        parameters=listed, weights=tuple(float(u[k]) for k in order),
        kind=kind, singular_value=s_eff, predicted_std=std,
        advice=_advice(kind, names, u, listed[0], scale_names))


def _sparse_basis(W: FloatArray) -> FloatArray:
    """Rotate an orthonormal (N, k) basis to one with an identity at k pivot rows.

    Pivots come from column-pivoted QR of W^T (Golub-Klema-Stewart subset selection): the
    parameters with the largest share of the subspace, in pivot order.
    """
    piv = _scipy_linalg().qr(W.T, pivoting=True, mode="r")[1][: W.shape[1]]
    return W @ np.linalg.inv(W[piv, :])


def _orth(M: FloatArray, rtol: float = 1e-6) -> FloatArray:
    """Orthonormal basis of the span of the (normalised) columns of M (N, k)."""
    lengths = np.linalg.norm(M, axis=0)
    M = M[:, lengths > 1e-12]
    if M.shape[1] == 0:
        return M
    u, sv, _ = np.linalg.svd(M / lengths[lengths > 1e-12], full_matrices=False)
    return u[:, sv > rtol * sv[0]]


def identifiability(jacobian: FloatArray, names: tuple[str, ...], *,
                    values: FloatArray | None = None, sigma: float | None = None,
                    length_mask: BoolArray | None = None, rtol: float = 1e-8,
                    length_bound: float = 1000.0, angle_bound: float = 1.0) -> Identifiability:
    """Rank and named null directions of a plane Jacobian.

    Parameters
    ----------
    jacobian : (m, N)
        d p_z / d parameter, mm/mm and mm/rad.
    names : N parameter names (``Model.names`` style, e.g. ``'a2'``).
    values : (N,) parameter values (mm, rad), needed to recognise the scale direction.
    sigma : plane noise std, mm; enables the noise test.
    length_mask : (N,) True for lengths; default from the names.
    rtol : relative tolerance of the exact test (and of zero columns).
    length_bound, angle_bound : mm and rad; the physical bounds of the noise test.

    Rule. *Exact*: right singular vectors of the column-scaled ``J_s`` with s_i <= rtol*s_1.
    *Noise* (sigma given): with ``J_b = J diag(bound)`` (J per 1 m and per 1 rad), a unit
    combination w in bound units has predicted std sigma / ||J_b w||; the right singular
    vectors of J_b with singular value < sigma are combinations the data cannot place within
    1 m / 1 rad. The undeterminable subspace is the span of both.

    Naming. Exact directions are named in column-scaled units (each weight is the share of
    the parameter's effect on the touches; unit-free), noise-only directions in bound units
    (m and rad, where the test is made). The scale direction comes first when the exact
    subspace holds the vector of length values (cos > 0.99); the rest is rotated to a sparse
    basis (GKS pivots, largest share first). ``weak_directions``: the ``N_WEAK`` weakest
    singular directions of J_s in the complement, named in scaled units.
    """
    names = tuple(names)
    Js, norms = column_scaled(jacobian, rtol=rtol)
    m, N = Js.shape
    if len(names) != N:
        raise ValueError(f"{len(names)} names for {N} Jacobian columns")
    lmask = (np.array([is_length(nm) for nm in names]) if length_mask is None
             else np.asarray(length_mask, dtype=bool))
    vals = None if values is None else np.asarray(values, dtype=float)
    safe = np.where(np.any(Js != 0.0, axis=0), norms, 1.0)
    ones = np.ones(N)
    Ls = None
    if vals is not None and np.any(lmask & (vals != 0)):
        Ls = safe * np.where(lmask, vals, 0.0)
    s, V = _svd(Js)
    tol = rtol * s[0] if s[0] > 0 else rtol
    W = V[:, s <= tol]
    found: list[NullDirection] = []
    parts: list[FloatArray] = []
    if W.shape[1] and Ls is not None:
        proj = W @ (W.T @ Ls)
        if np.linalg.norm(proj) > SCALE_COSINE * np.linalg.norm(Ls):
            found.append(_direction(proj, ones, Js, safe, names, Ls, sigma, kind="scale"))
            parts.append(proj[:, None] / np.linalg.norm(proj))
            W = W @ _scipy_linalg().null_space((W.T @ proj)[None, :])
    if W.shape[1]:
        B = _sparse_basis(W)
        found += [_direction(b, ones, Js, safe, names, Ls, sigma) for b in B.T]
        parts.append(W)
    exact = np.column_stack(parts) if parts else np.zeros((N, 0))
    if sigma is not None and sigma > 0:
        to_scaled = safe * np.where(lmask, length_bound, angle_bound)
        sb, Vb = _svd(Js * to_scaled)
        Wb = Vb[:, sb < sigma]
        if exact.shape[1] and Wb.shape[1]:  # drop what the exact test found, bound metric
            E = _orth(exact / to_scaled[:, None])
            Wb = _orth(Wb - E @ (E.T @ Wb))
            Wb = Wb[:, np.linalg.norm(Js @ (to_scaled[:, None] * Wb), axis=0) < sigma]
        if Wb.shape[1]:
            found += [_direction(b, to_scaled, Js, safe, names, Ls, sigma)
                      for b in _sparse_basis(Wb).T]
            parts.append(_orth(to_scaled[:, None] * Wb))
    basis = _orth(np.column_stack(parts)) if parts else np.zeros((N, 0))
    Q = _scipy_linalg().null_space(basis.T) if basis.shape[1] else np.eye(N)
    weak: tuple[NullDirection, ...] = ()
    if Q.shape[1]:
        _, _, vt = np.linalg.svd(Js @ Q, full_matrices=False)
        weak = tuple(_direction(Q @ v, ones, Js, safe, names, Ls, sigma)
                     for v in vt[::-1][:N_WEAK])
    return Identifiability(names=names, rank=N - basis.shape[1], tolerance=float(tol),
                           singular_values=s, null_directions=tuple(found),
                           weak_directions=weak, n_rows=m, null_space=basis)


def auto_fix(jacobian: FloatArray, names: tuple[str, ...], *, values: FloatArray | None = None,
             sigma: float | None = None, protect: tuple[str, ...] = (),
             rtol: float = 1e-8) -> tuple[tuple[str, ...], list[str]]:
    """Choose a minimal set of parameters to fix so that the rest is identifiable.

    Rule, one parameter per step until ``identifiability`` is ok (each step removes one
    undeterminable dimension, so the count equals the nullity, the minimum):

    1. While a null direction other than scale exists: take the first one (the sparse basis
       is in Golub-Klema-Stewart pivot order, largest share of the undeterminable subspace
       first) that names an unprotected parameter, and fix its largest-weight unprotected
       parameter.
    2. Then the scale direction: fix the robot-link length (not base row 0, whose lengths
       depend on where the plane is, nor the probe row; any length in the direction if none
       is left) whose removal gives the largest noise amplification index O4 of the rest.

    ``values`` (N,) mm and rad are needed for step 2 (without them scale is treated as any
    combination). Returns the fixed names in the order chosen and one reason line per name.
    Raises ``IdentifiabilityError`` if an undeterminable direction lies in ``protect``.
    """
    names = tuple(names)
    J = np.asarray(jacobian, dtype=float)
    vals = None if values is None else np.asarray(values, dtype=float)
    keep = list(range(len(names)))
    fixed: list[str] = []
    reasons: list[str] = []
    for _ in range(len(names)):
        sub = tuple(names[k] for k in keep)
        sv = None if vals is None else vals[keep]
        ident = identifiability(J[:, keep], sub, values=sv, sigma=sigma, rtol=rtol)
        if ident.ok:
            break
        dirs = [d for d in ident.null_directions if d.kind != "scale"]
        if dirs:
            pick, d = _first_unprotected(dirs, protect, ident)
            terms = ", ".join(d.parameters)
            why = (f"{pick}: the touches cannot determine it ({d.kind} direction of {terms}, "
                   f"s = {d.singular_value:.2g})")
        else:
            pick, o4 = _scale_pick(J[:, keep], sub, ident, protect, rtol)
            why = (f"{pick}: lengths are found only up to a common scale; {pick} is the link "
                   f"length whose fixing leaves the best-conditioned rest (NAI O4 = {o4:.3g})")
        k = sub.index(pick)
        if sv is not None:
            v = float(sv[k]) if is_length(pick) else float(np.degrees(sv[k]))
            v = 0.0 if abs(v) < 1e-9 else v  # float noise of a zero value prints as 0
            why += f"; held at {v:.6g} {'mm' if is_length(pick) else 'deg'}"
        fixed.append(pick)
        reasons.append(why + ".")
        keep.pop(k)
    if names and not keep:  # e.g. every touch at (nearly) one pose: nothing left to fit
        raise IdentifiabilityError(
            "auto-fix: the touches determine none of the free parameters (every one would "
            "have to be held); the touches are probably all at one pose or nearly so: touch "
            "the plane(s) at many different poses (planecal plan proposes them)", [])
    return tuple(fixed), reasons


def _first_unprotected(dirs: list[NullDirection], protect: tuple[str, ...],
                       ident: Identifiability) -> tuple[str, NullDirection]:
    for d in dirs:
        for p in d.parameters:  # largest weight first
            if p not in protect:
                return p, d
    raise IdentifiabilityError(
        "auto-fix: the undeterminable directions lie in protected parameters "
        f"({', '.join(protect)}). " + ident.message(),
        [d.__dict__ for d in ident.null_directions])


def _scale_pick(J: FloatArray, names: tuple[str, ...], ident: Identifiability,
                protect: tuple[str, ...], rtol: float) -> tuple[str, float]:
    """The scale candidate with the largest O4 once fixed (see ``_scale_candidates``)."""
    assert ident.null_space is not None
    if not ident.null_space.shape[1]:  # named, but below the basis's rounding (degenerate)
        pick, _ = _first_unprotected(list(ident.null_directions), protect, ident)
        return pick, 0.0
    Js = column_scaled(J, rtol=rtol)[0]
    cand = _scale_candidates(Js, names, ident.null_space[:, 0], protect)
    if not cand:
        raise IdentifiabilityError(
            "auto-fix: the scale direction lies entirely in protected parameters "
            f"({', '.join(protect)}). " + ident.message(),
            [d.__dict__ for d in ident.null_directions])
    return cand[0]


HALVES = 8
"""Random halves of the touches averaged (median) for the 'half the poses' predicted std."""


@dataclass(frozen=True)
class ObservabilityReport:
    """How well a set of touches determines the parameters (``observability_report``).

    ``indices`` are those of the plain Jacobian at the start (what a calibration reports);
    ``identifiability`` and the predicted std are of the Jacobian with its component along
    the nominal residual removed (``PlaneProblem.projected_jacobian``). Std in mm and rad,
    one per free parameter: ``std`` for these m touches, ``half_std`` the median over
    ``halves`` random halves (m // 2 touches; inf when m // 2 < N), ``double_std`` for 2 m
    touches of the same kind (std / sqrt 2).
    """

    robot: str
    poses: int
    free: tuple[str, ...]
    fixed: tuple[str, ...]
    sigma: float
    indices: Indices
    identifiability: Identifiability
    std: FloatArray
    half_std: FloatArray
    double_std: FloatArray
    halves: int = HALVES

    @property
    def singular_values(self) -> FloatArray:
        """(N,) singular values of the column-scaled plain Jacobian (of ``indices``)."""
        return self.indices.singular_values

    def as_dict(self) -> dict:
        """JSON-ready data (mm; std of angles in mrad), as ``planecal observability --out``."""
        def direction(d: NullDirection) -> dict:
            return {"kind": d.kind, "parameters": list(d.parameters), "weights": list(d.weights),
                    "singular_value": d.singular_value, "predicted_std": d.predicted_std,
                    "advice": d.advice}

        ind, ident = self.indices, self.identifiability
        return {
            "robot": self.robot, "poses": self.poses, "free": list(self.free),
            "fixed": list(self.fixed), "sigma_plane_mm": self.sigma,
            "observability": ind.as_dict(), "condition_number": ind.condition_number,
            "singular_values": ind.singular_values.tolist(),
            "identifiability": {"ok": ident.ok, "rank": ident.rank, "message": ident.message(),
                                "null_directions": [direction(d) for d in ident.null_directions],
                                "weak_directions": [direction(d) for d in ident.weak_directions]},
            "predicted_std_mm_mrad": {
                nm: {"std": std_display(nm, self.std[k]),
                     "half_poses": std_display(nm, self.half_std[k]),
                     "double_poses": std_display(nm, self.double_std[k])}
                for k, nm in enumerate(self.free)},
        }


def observability_report(problem: PlaneProblem, sigma: float, rng: np.random.Generator, *,
                         halves: int = HALVES) -> ObservabilityReport:
    """Indices, identifiability and predicted std of ``problem``'s touches at its start.

    ``sigma``: the plane/probe noise std (mm) of the identifiability noise test and of the
    predicted std. ``rng`` draws the random halves.
    """
    J, _ = problem.jacobian()
    Jp, _ = problem.projected_jacobian()
    free = problem.free
    m = problem.count
    ident = identifiability(Jp, free, values=problem.phi_bar[problem.free_index()],
                            sigma=sigma, length_mask=problem.length_mask())
    std = parameter_std(Jp, sigma)
    half = np.full((halves, len(free)), np.inf)
    if m // 2 >= len(free):
        for h in range(halves):
            idx = rng.choice(m, m // 2, replace=False)
            half[h] = parameter_std(Jp[idx], sigma)
    return ObservabilityReport(
        robot=problem.model.name, poses=m, free=free, fixed=tuple(problem.fixed),
        sigma=float(sigma), indices=indices(J), identifiability=ident, std=std,
        half_std=np.median(half, axis=0), double_std=std / np.sqrt(2.0), halves=halves)
