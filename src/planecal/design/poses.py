"""Pose study and pose selection for plane calibration (seed section 4.1, method note section 5).

All indices are those of ``planecal.identification.observability`` (one definition): O1..O5 of the
identification Jacobian with unit-norm columns. Here they are evaluated for *many subsets* of
one candidate Jacobian ``J`` (M, N), so everything goes through Gram matrices:
for a subset S, G_S = J_S^T J_S (N, N), the column norms are sqrt(diag G_S), and the squared
singular values of the column-scaled J_S are the eigenvalues of
C_S = diag(G_S)^-1/2 G_S diag(G_S)^-1/2. Many subsets are evaluated with one batched
``numpy.linalg.eigvalsh`` on stacked (N, N) matrices, never an SVD of a tall matrix.

- ``pose_study``: the paper's Figure 3: random subsets of 50..300 out of 5000 random
  reachable touch poses, the NAI distribution per size, a fitted saturating trend and grid
  versus random at equal size.
- ``select_poses``: greedy D-optimal start plus an exchange algorithm with rank-two
  (Woodbury / determinant-lemma) screening of every swap and exact evaluation of the few
  best (see its docstring for the column scaling).
- ``planecal.design.benefit.selection_benefit`` (a module above this one) compares a
  selected set with the paper's 8 x 12 grid + 24 random.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.data.simulate import TouchPlan, candidate_poses, simulate
from planecal.design.parallel import map_tasks
from planecal.errors import PlanecalError
from planecal.identification.identify import plane_jacobian
from planecal.identification.observability import indices_from_singular_values

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

INDEX_NAMES = ("O1", "O2", "O3", "O4", "O5", "A_optimality")
_CHUNK = 256  # subsets per batched eigvalsh call (bounds the (B, k, N) gather)


# -----------------------------------------------------------------------------------------
# indices of many subsets
# -----------------------------------------------------------------------------------------
def _check_index(index: str) -> None:
    if index not in INDEX_NAMES:
        raise PlanecalError(f"index '{index}' is not one of {', '.join(INDEX_NAMES)}")


def gram_singular_values(gram: FloatArray) -> FloatArray:
    """(B, N) singular values (descending) of the column-scaled Jacobians with Gram ``gram``.

    ``gram`` (B, N, N) = J_b^T J_b. Zero columns stay zero (their singular value is 0).
    """
    d = np.einsum("bii->bi", gram)
    w = np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 0.0)
    lam = np.linalg.eigvalsh(gram * w[:, :, None] * w[:, None, :])
    return np.sqrt(np.clip(lam[:, ::-1], 0.0, None))


def subset_singular_values(jacobian: FloatArray, subsets: npt.ArrayLike) -> FloatArray:
    """(B, N) singular values of the column-scaled ``jacobian[subset]`` for each row of subsets.

    ``jacobian`` (M, N); ``subsets`` (B, k) row indices (equal size k per call).
    """
    J = np.asarray(jacobian, dtype=float)
    S = np.atleast_2d(np.asarray(subsets, dtype=np.intp))
    out = np.empty((S.shape[0], J.shape[1]))
    for lo in range(0, S.shape[0], _CHUNK):
        rows = J[S[lo:lo + _CHUNK]]  # (b, k, N)
        out[lo:lo + _CHUNK] = gram_singular_values(np.swapaxes(rows, 1, 2) @ rows)
    return out


def index_values(singular_values: FloatArray, m: int, index: str = "O4") -> FloatArray:
    """(B,) index ``index`` of each row of (B, N) singular values of m-row Jacobians.

    Goes through ``observability.indices_from_singular_values`` (the one definition).
    """
    _check_index(index)
    s = np.atleast_2d(singular_values)
    return np.array([getattr(indices_from_singular_values(row, m), index) for row in s])


def subset_index(jacobian: FloatArray, subsets: npt.ArrayLike, index: str = "O4") -> FloatArray:
    """(B,) index of the column-scaled ``jacobian[subset]`` for each row of ``subsets`` (B, k)."""
    S = np.atleast_2d(np.asarray(subsets, dtype=np.intp))
    return index_values(subset_singular_values(jacobian, S), S.shape[1], index)


# -----------------------------------------------------------------------------------------
# pose study (paper Figure 3)
# -----------------------------------------------------------------------------------------
TREND_MODEL = "NAI(m) = a * (1 - sqrt(b / m))^2"
"""Fitted trend of the median NAI against the subset size m. With unit-norm columns the
scaled Gram matrix C_S tends to a fixed matrix as m grows, so the NAI saturates at a; for a
sample of m rows its smallest eigenvalue is biased low like a Wishart's,
lambda_min ~ lambda_inf (1 - sqrt(b / m))^2 (Marchenko-Pastur edge; b plays the role of an
effective number of parameters). The curve reaches 90% of a at m90 = b / (1 - sqrt(0.9))^2."""


@dataclass(frozen=True)
class Trend:
    """The fitted saturating trend ``TREND_MODEL`` of the median NAI."""

    model: str
    a: float
    b: float
    m90: float
    rms_relative: float  # RMS of (median - fit) / fit over the sizes

    def __call__(self, m: npt.ArrayLike) -> FloatArray:
        return _trend(np.asarray(m, dtype=float), self.a, self.b)


def _trend(m: FloatArray, a: float, b: float) -> FloatArray:
    return a * (1.0 - np.sqrt(np.clip(b, 0.0, None) / m)) ** 2


def fit_trend(sizes: npt.ArrayLike, nai: FloatArray) -> Trend:
    """Fit ``TREND_MODEL`` to the per-size medians of ``nai`` (S, draws)."""
    from scipy.optimize import curve_fit  # deferred: scipy.optimize takes ~0.3 s to import

    m = np.asarray(sizes, dtype=float)
    med = np.median(nai, axis=1)
    b0 = 0.25 * float(m.min())
    a0 = float(med.max()) / _trend(m.max(), 1.0, b0)
    (a, b), _ = curve_fit(_trend, m, med, p0=(a0, b0), bounds=([0.0, 0.0], [np.inf, m.min()]))
    fit = _trend(m, a, b)
    return Trend(model=TREND_MODEL, a=float(a), b=float(b),
                 m90=float(b / (1.0 - np.sqrt(0.9)) ** 2),
                 rms_relative=float(np.sqrt(np.mean(((med - fit) / fit) ** 2))))


@dataclass(frozen=True)
class PoseStudy:
    """Result of ``pose_study``.

    Attributes
    ----------
    sizes : (S,) subset sizes
    nai : (S, draws) NAI (O4) of the random subsets
    trend : the fitted saturating trend of the medians
    grids : (G,) grid shapes (rows, columns)
    grid_nai : (G, grid_draws) NAI of grid plans (new random probe tilts each draw)
    random_at_grid : (G, draws) NAI of random subsets of the candidates of the grid's size
    paper_nai : (grid_draws,) NAI of the paper's 8 x 12 grid + 24 random
    candidates : number of candidate poses
    free : names of the free parameters (Jacobian columns)
    full_nai : NAI of all candidates together (the large-m limit the trend's a estimates)
    """

    sizes: IntArray
    nai: FloatArray
    trend: Trend
    grids: tuple[tuple[int, int], ...]
    grid_nai: FloatArray
    random_at_grid: FloatArray
    paper_nai: FloatArray
    candidates: int
    free: tuple[str, ...]
    full_nai: float


DEFAULT_GRIDS = ((5, 10), (8, 12), (10, 12), (10, 15), (12, 16), (15, 20))
"""Grid shapes of the grid-versus-random comparison of ``pose_study``."""


def study_steps(sizes, grids) -> int:
    """Number of ``progress`` calls ``pose_study`` makes."""
    return len(list(sizes)) + len(grids)


def pose_study(model: Model, plan: TouchPlan, rng: np.random.Generator, *,
               candidates: int = 5000, sizes: Iterable[int] = range(50, 301, 10),
               draws: int = 100, fixed: tuple[str, ...] = ("a2",),
               grids: tuple[tuple[int, int], ...] = DEFAULT_GRIDS,
               grid_draws: int = 10, jacobian_model: Model | None = None,
               progress: Callable[[int], object] | None = None,
               jobs: int | None = None, scheduler: str | None = None) -> PoseStudy:
    """The paper's pose study (Figure 3) with a grid-versus-random comparison.

    ``candidates`` random reachable touch poses of ``model`` over ``plan.region_mm`` (probe
    tilts up to ``plan.tilt_max_deg``); ``draws`` random subsets per size in ``sizes``; the
    NAI (O4) of each. The Jacobian rows (M, N) are computed once at ``jacobian_model``
    (default ``model``), then each subset costs one gather, a (N, N) Gram product and a
    batched eigvalsh. Grid plans are ``simulate(model, TouchPlan(grid=g, random=0))`` over
    the same region, ``grid_draws`` times each (the probe tilts are random).
    ``progress(k)`` is called after each subset size and each grid plan (``study_steps``
    calls in all).

    Seeding. With ``jobs`` or ``scheduler`` given, the study is split into independent
    tasks (one per subset size, per grid draw, per grid's random subsets, per paper-plan
    draw), each with its own seed spawned (``np.random.SeedSequence``) from one draw of
    ``rng`` after the candidates, and run by ``design.parallel.map_tasks`` (a
    dask.distributed ``scheduler`` address, else ``jobs`` local processes): the result is
    the same for every ``jobs`` and ``scheduler``. Without either, everything is drawn in
    this process from the one stream of ``rng`` (the numbers of earlier versions, e.g. of
    ``planecal paper``); the two seedings give different draws of the same study.
    """
    jm = model if jacobian_model is None else jacobian_model
    free = jm.free_names(fixed)
    sizes = np.asarray(list(sizes), dtype=np.intp)
    if sizes.size == 0 or sizes.min() < 1 or sizes.max() > candidates:
        raise PlanecalError(f"subset sizes must be in 1..{candidates}")
    if draws < 1 or grid_draws < 0:
        raise PlanecalError("draws must be >= 1 and grid_draws >= 0")
    cand = candidate_poses(model, candidates, plan, rng)
    J = plane_jacobian(jm, cand.theta_read, free)
    M = J.shape[0]
    if jobs is not None or scheduler is not None:
        nai, grid_nai, rand_g, paper = _study_tasks(
            model, jm, plan, free, J, sizes, draws, grids, grid_draws, rng,
            jobs=1 if jobs is None else jobs, scheduler=scheduler, progress=progress)
    else:
        nai = np.empty((sizes.size, draws))
        for i, k in enumerate(sizes):
            subsets = np.argsort(rng.random((draws, M)), axis=1)[:, :k]
            nai[i] = subset_index(J, subsets)
            if progress:
                progress(1)
        grid_nai = np.empty((len(grids), grid_draws))
        rand_g = np.empty((len(grids), draws))
        for g, shape in enumerate(grids):
            gp = _grid_plan(plan, shape)
            for d in range(grid_draws):
                grid_nai[g, d] = _plan_nai(model, jm, gp, free, rng)
            k = shape[0] * shape[1]
            rand_g[g] = subset_index(J, np.argsort(rng.random((draws, M)), axis=1)[:, :k])
            if progress:
                progress(1)
        paper = np.empty(grid_draws)
        pp = _paper_plan(plan)
        for d in range(grid_draws):
            paper[d] = _plan_nai(model, jm, pp, free, rng)
    return PoseStudy(sizes=sizes, nai=nai, trend=fit_trend(sizes, nai), grids=tuple(grids),
                     grid_nai=grid_nai, random_at_grid=rand_g, paper_nai=paper,
                     candidates=M, free=free,
                     full_nai=float(subset_index(J, np.arange(M)[None])[0]))


def _grid_plan(plan: TouchPlan, shape: tuple[int, int]) -> TouchPlan:
    return TouchPlan(grid=shape, random=0, region_mm=plan.region_mm,
                     tilt_max_deg=plan.tilt_max_deg, min_wrist_deg=plan.min_wrist_deg,
                     plane_noise_mm=plan.plane_noise_mm, joint_noise_rad=plan.joint_noise_rad)


def _paper_plan(plan: TouchPlan) -> TouchPlan:
    return TouchPlan(grid=(8, 12), random=24, region_mm=plan.region_mm,
                     tilt_max_deg=plan.tilt_max_deg, min_wrist_deg=plan.min_wrist_deg)


def _plan_nai(model: Model, jm: Model, plan: TouchPlan, free: tuple[str, ...],
              rng: np.random.Generator) -> float:
    """NAI of one simulated touch plan (Jacobian at ``jm``)."""
    sim = simulate(model, plan, rng)
    return float(subset_index(plane_jacobian(jm, sim.theta_read, free),
                              np.arange(sim.count)[None])[0])


def _study_task(task: tuple) -> FloatArray:
    """One task of ``_study_tasks``: ('subsets', J, k, draws, seed) -> (draws,) NAI of random
    k-subsets of J's rows; ('plan', model, jm, plan, free, seed) -> (1,) NAI of one plan."""
    kind, *rest = task
    if kind == "subsets":
        J, k, draws, seed = rest
        rng = np.random.default_rng(seed)
        return subset_index(J, np.argsort(rng.random((draws, J.shape[0])), axis=1)[:, :k])
    model, jm, plan, free, seed = rest
    return np.array([_plan_nai(model, jm, plan, free, np.random.default_rng(seed))])


def _study_tasks(model: Model, jm: Model, plan: TouchPlan, free: tuple[str, ...],
                 J: FloatArray, sizes: IntArray, draws: int,
                 grids: tuple[tuple[int, int], ...], grid_draws: int,
                 rng: np.random.Generator, *, jobs: int, scheduler: str | None,
                 progress: Callable[[int], object] | None
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``pose_study``'s draws as independent, seeded tasks (see its docstring)."""
    tasks: list[tuple] = [("subsets", J, int(k), draws) for k in sizes]
    tasks += [("subsets", J, g0 * g1, draws) for g0, g1 in grids]
    tasks += [("plan", model, jm, _grid_plan(plan, shape), free)
              for shape in grids for _ in range(grid_draws)]
    tasks += [("plan", model, jm, _paper_plan(plan), free) for _ in range(grid_draws)]
    seeds = np.random.SeedSequence(int(rng.integers(0, 2**63 - 1))).spawn(len(tasks))
    tasks = [t + (s,) for t, s in zip(tasks, seeds, strict=True)]
    # progress counts sizes and grids (``study_steps`` calls), spread over all the tasks
    steps, total, state = sizes.size + len(grids), len(tasks), [0, 0]  # done, reported

    def tick(k: int) -> None:
        state[0] += k
        due = state[0] * steps // total - state[1]
        if progress is not None and due > 0:
            state[1] += due
            progress(due)

    out = map_tasks(_study_task, tasks, jobs=jobs, scheduler=scheduler, progress=tick)
    ns, ng = sizes.size, len(grids)
    nai = np.array(out[:ns]).reshape(ns, draws)
    rand_g = np.array(out[ns:ns + ng]).reshape(ng, draws)
    plans = np.concatenate(out[ns + ng:]) if grid_draws else np.empty(0)
    grid_nai = plans[:ng * grid_draws].reshape(ng, grid_draws)
    paper = plans[ng * grid_draws:]
    return nai, grid_nai, rand_g, paper


def study_table(study: PoseStudy) -> list[dict[str, object]]:
    """Rows for the CSV: per size the NAI quantiles and the trend; then grid comparisons."""
    rows: list[dict[str, object]] = []
    for k, v in zip(study.sizes, study.nai, strict=True):
        q = np.quantile(v, [0.1, 0.25, 0.5, 0.75, 0.9])
        rows.append({"kind": "random", "size": int(k), "draws": v.size,
                     "mean": float(v.mean()), "min": float(v.min()), "p10": q[0],
                     "p25": q[1], "median": q[2], "p75": q[3], "p90": q[4],
                     "max": float(v.max()), "trend": float(study.trend(k))})
    for g, shape in enumerate(study.grids):
        for kind, v in (("grid", study.grid_nai[g]), ("random_at_grid", study.random_at_grid[g])):
            if v.size:
                rows.append({"kind": f"{kind} {shape[0]}x{shape[1]}",
                             "size": shape[0] * shape[1], "draws": v.size,
                             "mean": float(v.mean()), "min": float(v.min()),
                             "median": float(np.median(v)), "max": float(v.max())})
    if study.paper_nai.size:
        v = study.paper_nai
        rows.append({"kind": "paper 8x12 + 24 random", "size": 120, "draws": v.size,
                     "mean": float(v.mean()), "min": float(v.min()),
                     "median": float(np.median(v)), "max": float(v.max())})
    rows.append({"kind": "all candidates", "size": study.candidates, "draws": 1,
                 "mean": study.full_nai, "median": study.full_nai})
    return rows


# -----------------------------------------------------------------------------------------
# pose selection: greedy start + exchange
# -----------------------------------------------------------------------------------------
def greedy_d_optimal(jacobian: FloatArray, count: int, *, ridge: float = 1e-3) -> IntArray:
    """(count,) rows of ``jacobian`` (M, N) chosen greedily for log det (Wynn / Fedorov).

    Columns are scaled by their RMS over all M candidates (a fixed scaling: a subset's
    column norms are close to sqrt(k / M) times the pool's), the information starts as
    ``ridge`` * I, and each step adds the row with the largest leverage a^T G^-1 a (the
    determinant lemma: det(G + a a^T) = det G (1 + a^T G^-1 a)), with a Sherman-Morrison
    update of G^-1. Cost O(count M N).
    """
    J = np.asarray(jacobian, dtype=float)
    M, N = J.shape
    rms = np.sqrt(np.mean(J**2, axis=0))
    A = J / np.where(rms > 0, rms, 1.0)
    Ginv = np.eye(N) / ridge
    P = A @ Ginv  # (M, N) rows G^-1 a
    lev = np.einsum("mi,mi->m", P, A)
    chosen = np.zeros(M, bool)
    order = np.empty(count, dtype=np.intp)
    for t in range(count):
        lev_t = np.where(chosen, -np.inf, lev)
        k = int(np.argmax(lev_t))
        order[t], chosen[k] = k, True
        u = P[k] / np.sqrt(1.0 + lev[k])  # G'^-1 = G^-1 - u u^T
        Au = A @ u
        P -= np.outer(Au, u)
        lev -= Au**2
        Ginv -= np.outer(u, u)
    return order


@dataclass(frozen=True)
class Selection:
    """Result of ``select``: chosen rows and the index along the way."""

    indices: IntArray  # (count,) sorted row numbers of the candidates
    index: str
    value: float  # the index of the chosen set (column-scaled Jacobian)
    start_value: float  # ... of the starting set (greedy or given)
    swaps: int
    evaluations: int  # exact (eigvalsh) evaluations of candidate swaps


def _swap_scores(J: FloatArray, sel: IntArray, free_mask: npt.NDArray[np.bool_], index: str,
                 G: FloatArray) -> FloatArray:
    """(M, k) screening gain of replacing sel[j] by candidate i (larger is better).

    Frozen column scaling w = diag(G)^-1/2 of the current set; C = W G W, rows
    a~ = W a. With U = [a~, r~], S = diag(1, -1), C' = C + U S U^T and M2 = S + U^T C^-1 U:
    det C' / det C = (1 + alpha)(1 - rho) + chi^2 (determinant lemma) and
    tr C'^-1 = tr C^-1 - tr(M2^-1 U^T C^-2 U) (Woodbury), with alpha = a~^T C^-1 a~,
    rho = r~^T C^-1 r~, chi = a~^T C^-1 r~ and the C^-2 analogues. The change of the
    scaling itself (diag G' = diag G + a^2 - r^2) enters to first order: -sum(a~^2 - r~^2)
    for log det C, and + sum diag(C^-1) (a~^2 - r~^2) for tr C^-1.
    O1 screens with log det C' (exact D-criterion up to the first-order scaling term); the
    eigenvalue indices O2..O5 and A_optimality screen with -tr C'^-1 (A-criterion), which
    is dominated by the smallest eigenvalues.
    """
    d = np.diag(G)
    w = 1.0 / np.sqrt(d)
    C = G * np.outer(w, w)
    lam, V = np.linalg.eigh(C)
    Ci = (V / lam) @ V.T
    A = J * w
    P = A @ Ci
    alpha = np.einsum("mi,mi->m", P, A)
    R, Pr = A[sel], P[sel]
    rho = alpha[sel]
    chi = P @ R.T
    det = (1.0 + alpha)[:, None] * (1.0 - rho)[None, :] + chi**2
    sq_a = np.einsum("mi,mi->m", A, A)
    if index == "O1":
        with np.errstate(divide="ignore", invalid="ignore"):
            gain = np.log(det) - (sq_a[:, None] - sq_a[sel][None, :])
    else:
        alpha2 = np.einsum("mi,mi->m", P, P)
        rho2 = alpha2[sel]
        chi2 = P @ Pr.T
        m2det = -det
        with np.errstate(divide="ignore", invalid="ignore"):
            drop = ((rho - 1.0)[None, :] * alpha2[:, None] - 2.0 * chi * chi2
                    + (1.0 + alpha)[:, None] * rho2[None, :]) / m2det
        dc = np.diag(Ci)
        scal = (A**2 @ dc)
        gain = drop - (scal[:, None] - scal[sel][None, :])
    bad = ~(det > 1e-12) | ~np.isfinite(gain)
    gain[bad | ~free_mask[:, None]] = -np.inf
    return gain


def select(jacobian: FloatArray, count: int, *, index: str = "O4",
           rng: np.random.Generator | None = None, start: npt.ArrayLike | str | None = None,
           max_swaps: int = 2000, screen: int = 48, rtol: float = 1e-9,
           progress: Callable[[int], object] | None = None) -> Selection:
    """Choose ``count`` rows of ``jacobian`` (M, N) maximising an observability index.

    Algorithm (a Fedorov / DETMAX-style exchange, Sun & Hollerbach's "active calibration"
    idea of cheap updates):

    1. Start: ``greedy_d_optimal`` (default), a given index array, or ``'random'`` (needs
       ``rng``).
    2. Exchange: for the current set S with Gram G = J_S^T J_S, score *every* swap (add a
       candidate outside S, remove a member) with the rank-two determinant-lemma /
       Woodbury screening of ``_swap_scores``: O(M N^2 + M k N) per sweep, no SVD per swap.
    3. The ``screen`` best swaps by that score are evaluated exactly: G' = G + a a^T - r r^T,
       *re-scaled by its own column norms* diag(G')^-1/2, eigvalsh, the index through
       ``observability.indices_from_singular_values``. The best one is taken if it raises
       the index by more than ``rtol`` (relative); otherwise the screen is widened 8x once;
       if still nothing improves, stop (a local optimum: no swap in the screen helps).

    Column scaling: the index is defined on the subset's own unit-norm columns, so the
    scaling changes with every swap. The screen freezes it at the current set's norms (and
    adds the first-order effect of the norm change); the acceptance test always uses the
    exact re-scaled index, so the index never decreases along the exchange.
    """
    _check_index(index)
    J = np.asarray(jacobian, dtype=float)
    M, N = J.shape
    if not N <= count <= M:
        raise PlanecalError(f"count {count}: need {N} (free parameters) <= count <= {M} "
                            "(candidates)")
    if start is None:
        sel = greedy_d_optimal(J, count)
    elif isinstance(start, str):
        if start != "random" or rng is None:
            raise PlanecalError("start must be None, 'random' (with rng) or an index array")
        sel = rng.choice(M, count, replace=False)
    else:
        sel = np.asarray(start, dtype=np.intp).copy()
        if sel.shape != (count,) or np.unique(sel).size != count or sel.min() < 0 \
                or sel.max() >= M:
            raise PlanecalError(f"start must hold {count} distinct rows in 0..{M - 1}")
    outside = np.ones(M, bool)
    outside[sel] = False
    G = J[sel].T @ J[sel]
    cur = float(index_values(gram_singular_values(G[None]), count, index)[0])
    first, swaps, evals = cur, 0, 0
    while swaps < max_swaps:
        if progress:  # one call per exchange round (the total is not known in advance)
            progress(1)
        if not np.all(np.diag(G) > 0):
            break
        gain = _swap_scores(J, sel, outside, index, G)
        best = None
        for width in (screen, 8 * screen):
            flat = gain.ravel()
            width = min(width, int(np.isfinite(flat).sum()))
            if width == 0:
                break
            top = np.argpartition(-flat, width - 1)[:width]
            ia, jr = np.unravel_index(top, gain.shape)
            add, rem = J[ia], J[sel[jr]]
            Gs = (G[None] + add[:, :, None] * add[:, None, :]
                  - rem[:, :, None] * rem[:, None, :])
            vals = index_values(gram_singular_values(Gs), count, index)
            evals += width
            b = int(np.argmax(vals))
            if vals[b] > cur * (1.0 + rtol) + 1e-300:
                best = (int(ia[b]), int(jr[b]), float(vals[b]))
                break
        if best is None:
            break
        a, j, cur = best
        outside[sel[j]], outside[a] = True, False
        sel[j] = a
        G = J[sel].T @ J[sel]  # recomputed, no drift
        swaps += 1
    return Selection(indices=np.sort(sel), index=index, value=cur, start_value=first,
                     swaps=swaps, evaluations=evals)


def select_poses(jacobian: FloatArray, count: int, *, index: str = "O4",
                 rng: np.random.Generator | None = None,
                 start: npt.ArrayLike | str | None = None) -> IntArray:
    """(count,) sorted row numbers of ``jacobian`` (M, N) chosen by ``select``."""
    return select(jacobian, count, index=index, rng=rng, start=start).indices
