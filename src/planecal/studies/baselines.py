"""The earlier plane methods the seed paper criticises (section 2), as baselines.

Both put the base frame on joint axis 1: the model's row 0 (plane frame -1 to frame 0) is
dropped, so tips are computed in frame 0 of the model (z_0 on axis 1, O_0 where the common
normal x_1 meets it, x_0 along x_1 at the nominal joint-1 zero). With the base there,

- gamma1 is not identifiable (a rotation of the whole arm about z_0 is a rotation of the
  plane) and d1 is not either (a shift along z_0 is a shift of the plane): both stay at
  their nominal value, as do the row-0 parameters, which "become the plane's job";
- one length must be fixed for scale, as in the paper's own method (``fixed``).

For the PUMA with ``a2`` fixed the robot parameters estimated are the 20 of Table 4 without
d0, alpha0, gamma1 (``axis1_free``).

Plane equation (paper section 2.1): unknowns (a, b, c) plus the robot parameters, residual
``[a b c] p_i - 1`` (algebraic: the distance of p_i from the plane divided by the plane's
distance from O_0), Gauss-Newton on the one engine (``planecal.core.solver``), started from the
nominal robot and the linear least-squares plane through its tips.

Plane normals (paper section 2.2, its ref. [13]): for point triples (i, j, k) the "small
plane" normal n = (p_j - p_i) x (p_k - p_i) (not normalised: the method's own weighting, in
which large triangles count most and nearly collinear triples give arbitrary normals),
residual ``n_ref x n_t`` for each triple t, with n_ref the first triple's normal
(``pairing='first'``) or the next triple's normal (``pairing='consecutive'``). No plane is
estimated; ``implied_plane`` is the total-least-squares plane through the calibrated tips.

Both are implemented as described, weaknesses included; ``compare_methods`` (bottom of
this module) sets them against the paper's method on one data set. Lengths mm, angles rad.

What "wandering" is here (measured, see ``compare_methods``): frame 0 of a base-on-axis-1
method has its x axis at the *nominal* joint-1 zero, because gamma1 cannot be identified.
The paper's frame 0 has x_0 along the common normal of the plane normal and axis 1, and
gamma1 is identified relative to it. So relative to the true robot's frame 0 the baseline's
plane is turned about z_0 by the gamma1 error (3.44 deg for Table 3), however well the tips
fit it. In the frame of the joint-1 zero itself ("encoder frame") the plane-equation fit
agrees with the paper's method: the two parameterisations describe the same family of
models, and the algebraic weighting (residual = distance / plane offset) moves the estimate
by a negligible Cov * grad(offset) * m / offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain, tip_jacobian, tip_position
from planecal.core.model import Model, parse_name
from planecal.core.planes import fit_plane_points
from planecal.core.problem import PlaneProblem
from planecal.core.solver import LoopProblem, solve
from planecal.errors import InputError, PlanecalError
from planecal.identification.crosscheck import distance_stats
from planecal.identification.identify import identify

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

COEFFICIENTS = ("a", "b", "c")
TRIPLE_KINDS = ("consecutive", "random", "grid")
PAIRINGS = ("first", "consecutive")


# ---------------------------------------------------------------------------------------
# base frame on axis 1
# ---------------------------------------------------------------------------------------
def axis1_model(model: Model) -> Model:
    """``model`` with row 0 set to the identity: tips come out in frame 0 (axis 1)."""
    p = np.array(model.params)
    p[0] = 0.0
    return model.with_vector(p.ravel(), name=f"{model.name} (base on axis 1)")


def axis1_free(model: Model, fixed: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Robot parameters a base-on-axis-1 method estimates.

    The paper's free set minus row 0, gamma1 and d1 (absorbed by the plane), minus ``fixed``.
    """
    drop = {"gamma1", "d1"}
    return tuple(nm for nm in model.free_names(fixed)
                 if parse_name(nm)[1] != 0 and nm not in drop)


@dataclass(frozen=True)
class Plane:
    """The plane ``normal . p = offset`` in some frame: unit normal (3,), offset >= 0 mm."""

    normal: FloatArray
    offset: float

    @staticmethod
    def make(normal: FloatArray, offset: float) -> Plane:
        n = np.asarray(normal, dtype=float)
        scale = float(np.linalg.norm(n))
        n, h = n / scale, float(offset) / scale
        if h < 0:
            n, h = -n, -h
        return Plane(normal=n, offset=h)

    def distance(self, points: FloatArray) -> FloatArray:
        """(m,) signed distance of (m, 3) points, mm."""
        return np.asarray(points) @ self.normal - self.offset

    def in_frame(self, rotation: FloatArray, origin: FloatArray) -> Plane:
        """This plane in the frame F with axes ``rotation`` (3, 3) and ``origin`` (3,) here."""
        return Plane.make(rotation.T @ self.normal, float(self.offset - self.normal @ origin))

    def pose_error(self, other: Plane) -> tuple[float, float]:
        """(angle between normals rad, offset difference mm, self minus other)."""
        c = float(np.clip(abs(self.normal @ other.normal), -1.0, 1.0))
        sign = 1.0 if self.normal @ other.normal >= 0 else -1.0
        return float(np.arccos(c)), float(self.offset - sign * other.offset)


def fit_plane_tls(points: FloatArray) -> Plane:
    """Total-least-squares plane through (m, 3) points (centroid and least singular vector)."""
    n, e, _ = fit_plane_points(np.asarray(points, dtype=float))
    return Plane.make(n, e)


def frame0_pose(model: Model) -> tuple[FloatArray, FloatArray]:
    """Rotation (3, 3) and origin (3,) of frame 0 in frame -1 (the model's row 0)."""
    ch = chain(model.params, np.zeros((1, model.n_joints)))
    return ch.rotations[1][0], ch.origins[1][0]


def model_plane(model: Model) -> Plane:
    """The plane p_z = 0 of frame -1 of a paper-convention ``model``, in its frame 0."""
    rot, org = frame0_pose(model)
    return Plane.make(np.array([0.0, 0.0, 1.0]), 0.0).in_frame(rot, org)


def to_encoder_frame(plane_in_frame0: Plane, gamma1: float) -> Plane:
    """A frame-0 plane in the frame rotated by ``gamma1`` about z_0 (x along x_1 at reading 0)."""
    c, s = np.cos(gamma1), np.sin(gamma1)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return plane_in_frame0.in_frame(rz, np.zeros(3))


# ---------------------------------------------------------------------------------------
# plane equation (paper section 2.1)
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlaneEquationProblem:
    """Plane-equation calibration, base frame on axis 1.

    Attributes
    ----------
    model : Model
        Nominal robot (its row 0 is ignored); the start.
    theta : (m, n) joint readings of the touches, rad.
    fixed : parameters held at their nominal value besides row 0, gamma1, d1 (scale: a2).
    coefficients : which of ('a', 'b', 'c') are estimated; the others stay 0 (a 2-D arm
        moving in z_0 = 0 with a line constraint uses ('a', 'b')).
    """

    model: Model
    theta: FloatArray
    fixed: tuple[str, ...] = ()
    coefficients: tuple[str, ...] = COEFFICIENTS


@dataclass(frozen=True)
class BaselineFit:
    """Result of a baseline calibration (mm, rad).

    Attributes
    ----------
    method : 'plane_equation' | 'plane_normals'
    model : Model
        The calibrated robot, row 0 = identity (tips in frame 0).
    free : estimated robot parameter names; values : their estimates.
    plane : Plane in frame 0: estimated (plane equation) or implied by the calibrated tips.
    residuals : the method's own residuals at the solution ((m,) algebraic for the plane
        equation, (T, 3) cross products for the normals).
    distances : (m,) signed distance of the calibrated tips from ``plane``, mm.
    rms_distance : RMS of ``distances``, mm ("how well it fits its own plane").
    coefficients : (3,) [a b c] (plane equation; None for normals).
    triples : (T, 3) point triples used (normals; None for the plane equation).
    """

    method: str
    model: Model
    free: tuple[str, ...]
    values: dict[str, float]
    plane: Plane
    residuals: FloatArray
    distances: FloatArray
    rms_distance: float
    iterations: int
    converged: bool
    message: str
    coefficients: FloatArray | None = None
    triples: IntArray | None = None


def _check_theta(model: Model, theta: FloatArray) -> FloatArray:
    th = np.asarray(theta, dtype=float)
    if th.ndim != 2 or th.shape[1] != model.n_joints:
        raise InputError(f"theta must be (m, {model.n_joints}), got shape {th.shape}")
    return th


def _plane_equation_loop(shape: tuple[int, int]):
    n_rob = shape[0] * shape[1]

    def g(phi: FloatArray, theta: FloatArray):
        coef = phi[n_rob:]
        tj = tip_jacobian(phi[:n_rob].reshape(shape), theta)
        out = (tj.tip @ coef)[:, None]
        k_rob = np.einsum("i,mip->mp", coef, tj.d_params)
        K = np.concatenate([k_rob, tj.tip], axis=1)[:, None, :]
        Jq = np.einsum("i,min->mn", coef, tj.d_theta)[:, None, :]
        return out, K, Jq

    return g


def fit_plane_equation(problem: PlaneEquationProblem, *, max_iter: int = 100,
                       xtol: float = 1e-10) -> BaselineFit:
    """Minimise S = sum_i ([a b c] p_i - 1)^2 over (a, b, c) and the robot parameters.

    Gauss-Newton (the engine without joint noise and without prior); start: nominal robot,
    (a, b, c) from the linear least-squares fit of its tips.
    """
    bad = set(problem.coefficients) - set(COEFFICIENTS)
    if bad or not problem.coefficients:
        raise InputError(f"coefficients must be a non-empty subset of {COEFFICIENTS}, "
                         f"got {problem.coefficients}")
    base = axis1_model(problem.model)
    theta = _check_theta(base, problem.theta)
    free = axis1_free(base, problem.fixed)
    cmask = np.array([c in problem.coefficients for c in COEFFICIENTS])
    if theta.shape[0] <= len(free) + cmask.sum():
        raise InputError(f"{theta.shape[0]} touches cannot determine {len(free)} robot "
                         f"parameters and {cmask.sum()} plane coefficients")
    tips = tip_jacobian(base.params, theta).tip
    coef0 = np.zeros(3)
    coef0[cmask] = np.linalg.lstsq(tips[:, cmask], np.ones(len(tips)), rcond=None)[0]
    n_rob = base.vector.size
    idx = [base.index(nm) for nm in free] + [n_rob + k for k in np.flatnonzero(cmask)]
    m = theta.shape[0]
    loop = LoopProblem(
        g=_plane_equation_loop(base.params.shape), phi_bar=np.r_[base.vector, coef0],
        free=np.array(idx, dtype=np.intp), theta_bar=theta, y_bar=np.ones((m, 1)),
        sigma_theta=np.zeros(base.n_joints), sigma_y=np.array([1.0]),
        prior_std=np.full(len(idx), np.inf))
    sol = solve(loop, max_iter=max_iter, xtol=xtol)
    model = base.with_vector(sol.phi[:n_rob], name=f"{base.name} (plane equation)")
    coef = sol.phi[n_rob:]
    plane = Plane.make(coef, 1.0)
    tips = tip_jacobian(model.params, theta).tip
    dist = plane.distance(tips)
    return BaselineFit(
        method="plane_equation", model=model, free=free,
        values={nm: model.value(nm) for nm in free}, plane=plane,
        residuals=sol.misclosure[:, 0], distances=dist,
        rms_distance=float(np.sqrt(np.mean(dist**2))), iterations=sol.iterations,
        converged=sol.converged, message=sol.message, coefficients=coef)


# ---------------------------------------------------------------------------------------
# plane normals (paper section 2.2)
# ---------------------------------------------------------------------------------------
def consecutive_triples(m: int) -> IntArray:
    """(m // 3, 3) disjoint triples of consecutive poses: (0, 1, 2), (3, 4, 5), ..."""
    return np.arange(3 * (m // 3), dtype=np.intp).reshape(-1, 3)


def random_triples(m: int, count: int, rng: np.random.Generator) -> IntArray:
    """(count, 3) triples of distinct poses drawn uniformly (triples may share poses)."""
    return np.array([rng.choice(m, 3, replace=False) for _ in range(count)], dtype=np.intp)


def grid_triples(rows: int, cols: int, start: int = 0, step: int = 1) -> IntArray:
    """Right-angle triples of grid neighbours: (r, c), (r, c + step), (r + step, c).

    The grid poses are ``start + r * cols + c`` (row-major, as ``simulate.touch_targets``);
    cells are taken every ``step`` rows and columns, so step = 2 gives disjoint triples.
    """
    r, c = np.meshgrid(np.arange(0, rows - step, step), np.arange(0, cols - step, step),
                       indexing="ij")
    k = start + r.ravel() * cols + c.ravel()
    return np.column_stack([k, k + step, k + step * cols]).astype(np.intp)


def select_triples(kind: str, m: int, *, rng: np.random.Generator | None = None,
                   count: int | None = None, grid_shape: tuple[int, int] | None = None,
                   step: int = 1) -> IntArray:
    """Triples by name: 'consecutive' (m // 3 disjoint), 'random' (``count``, default m // 3,
    needs ``rng``), 'grid' (neighbour triples of the first rows x cols poses, ``grid_shape``).
    """
    if kind == "consecutive":
        return consecutive_triples(m)
    if kind == "random":
        if rng is None:
            raise InputError("triples='random' needs an rng (numpy.random.Generator)")
        return random_triples(m, count or m // 3, rng)
    if kind == "grid":
        if grid_shape is None or grid_shape[0] * grid_shape[1] > m:
            raise InputError(f"triples='grid' needs grid_shape (rows, cols) with rows*cols <= "
                             f"{m}, got {grid_shape}")
        return grid_triples(*grid_shape, step=step)
    raise InputError(f"triples '{kind}' is not one of {', '.join(TRIPLE_KINDS)}")


@dataclass(frozen=True)
class PlaneNormalsProblem:
    """Plane-normals calibration, base frame on axis 1.

    Attributes
    ----------
    model : nominal robot (row 0 ignored); the start.
    theta : (m, n) joint readings, rad.
    triples : (T, 3) int pose indices of the small planes (see ``select_triples``).
    fixed : as for ``PlaneEquationProblem`` (a2 for scale).
    pairing : 'first' (n_0 x n_t, t = 1..T-1) or 'consecutive' (n_t x n_(t+1)).
    """

    model: Model
    theta: FloatArray
    triples: IntArray
    fixed: tuple[str, ...] = ()
    pairing: str = "first"


def _pairs(T: int, pairing: str) -> tuple[IntArray, IntArray]:
    if pairing == "first":
        return np.zeros(T - 1, dtype=np.intp), np.arange(1, T, dtype=np.intp)
    if pairing == "consecutive":
        return np.arange(T - 1, dtype=np.intp), np.arange(1, T, dtype=np.intp)
    raise InputError(f"pairing '{pairing}' is not one of {', '.join(PAIRINGS)}")


def _normals_loop(shape: tuple[int, int], n: int):
    """Loop function on stacked readings: one row = the 6 poses of a triple pair (E, 6n)."""

    def g(phi: FloatArray, theta6: FloatArray):
        E = theta6.shape[0]
        tj = tip_jacobian(phi.reshape(shape), theta6.reshape(E * 6, n))
        p = tj.tip.reshape(E, 2, 3, 3)  # pair member, triple point, xyz
        dp = tj.d_params.reshape(E, 2, 3, 3, -1)
        dq = tj.d_theta.reshape(E, 2, 3, 3, n)
        u, v = p[:, :, 1] - p[:, :, 0], p[:, :, 2] - p[:, :, 0]
        nrm = np.cross(u, v)  # (E, 2, 3)

        def dnormal(d):  # d: (E, 2, 3 points, 3 xyz, k) -> (E, 2, 3, k)
            du, dv = d[:, :, 1] - d[:, :, 0], d[:, :, 2] - d[:, :, 0]
            return (np.cross(du, v[..., None], axis=2) + np.cross(u[..., None], dv, axis=2))

        def dresidual(dn):  # r = n_a x n_b
            return (np.cross(dn[:, 0], nrm[:, 1, :, None], axis=1)
                    + np.cross(nrm[:, 0, :, None], dn[:, 1], axis=1))

        r = np.cross(nrm[:, 0], nrm[:, 1])
        K = dresidual(dnormal(dp))
        # joint derivatives: pose (member, point) has its own n columns
        dq_full = np.zeros((E, 2, 3, 3, 6, n))
        for a in range(2):
            for b in range(3):
                dq_full[:, a, b, :, 3 * a + b, :] = dq[:, a, b]
        Jq = dresidual(dnormal(dq_full.reshape(E, 2, 3, 3, 6 * n)))
        return r, K, Jq

    return g


def fit_plane_normals(problem: PlaneNormalsProblem, *, max_iter: int = 100,
                      xtol: float = 1e-10) -> BaselineFit:
    """Minimise sum_t |n_ref(t) x n_t|^2 over the robot parameters (Gauss-Newton, engine).

    The calibrated plane is not a result of the method; ``plane`` is the total-least-squares
    plane through the calibrated tips of all m poses (frame 0).
    """
    base = axis1_model(problem.model)
    theta = _check_theta(base, problem.theta)
    tri = np.asarray(problem.triples, dtype=np.intp)
    m, n = theta.shape
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.shape[0] < 2:
        raise InputError(f"triples must be (T >= 2, 3) pose indices, got shape {tri.shape}")
    if tri.min() < 0 or tri.max() >= m:
        raise InputError(f"triples index poses 0..{m - 1}, got {tri.min()}..{tri.max()}")
    first, second = _pairs(tri.shape[0], problem.pairing)
    free = axis1_free(base, problem.fixed)
    if 2 * len(first) <= len(free):
        raise InputError(f"{len(first)} normal pairs (2 equations each) cannot determine "
                         f"{len(free)} parameters: use more triples")
    poses = np.concatenate([tri[first], tri[second]], axis=1)  # (E, 6)
    theta6 = theta[poses].reshape(len(first), 6 * n)
    loop = LoopProblem(
        g=_normals_loop(base.params.shape, n), phi_bar=base.vector.copy(),
        free=np.array([base.index(nm) for nm in free], dtype=np.intp), theta_bar=theta6,
        y_bar=np.zeros((len(first), 3)), sigma_theta=np.zeros(6 * n),
        sigma_y=np.ones(3), prior_std=np.full(len(free), np.inf))
    try:
        sol = solve(loop, max_iter=max_iter, xtol=xtol)
    except np.linalg.LinAlgError as err:
        raise PlanecalError(f"plane normals: the linear solve failed ({err}); the triples "
                            "are probably (nearly) collinear") from err
    model = base.with_vector(sol.phi, name=f"{base.name} (plane normals)")
    tips = tip_jacobian(model.params, theta).tip
    plane = fit_plane_tls(tips)
    dist = plane.distance(tips)
    return BaselineFit(
        method="plane_normals", model=model, free=free,
        values={nm: model.value(nm) for nm in free}, plane=plane,
        residuals=sol.misclosure, distances=dist,
        rms_distance=float(np.sqrt(np.mean(dist**2))), iterations=sol.iterations,
        converged=sol.converged, message=sol.message, triples=tri)


# ---------------------------------------------------------------------------------------
# comparison with the paper's method on one data set
# ---------------------------------------------------------------------------------------
def interdistance_rms(params_a: FloatArray, params_b: FloatArray, theta: FloatArray) -> float:
    """RMS over all pose pairs of the difference of tip inter-distances, mm.

    Tips of the two parameter sets (n+1, 5) at the same (m, n) readings; the distances do
    not depend on either base frame, so base-on-axis-1 models compare with plane models.
    """

    return distance_stats(tip_position(params_a, theta), tip_position(params_b, theta))[0]


@dataclass(frozen=True)
class MethodRow:
    """One method against the truth (mm, rad).

    own_rms : RMS distance of the calibrated tips from the method's own plane ("fit").
    true_tips_rms : RMS distance of the true tips from the calibrated plane, both in the
        true robot's frame 0 (the paper's frame: x_0 along the plane/axis-1 common normal).
    normal_error, offset_error : calibrated plane against the true plane in that frame.
    normal_error_encoder, offset_error_encoder, true_tips_rms_encoder : the same in the
        frame whose x axis is x_1 at joint-1 reading 0 (the frame a baseline lives in).
    crosscheck_rms, crosscheck_rms_test : ``interdistance_rms`` against the true model at
        the calibration and test readings.
    parameter_errors : estimate - true of the internal parameters (``axis1_free``).
    """

    method: str
    own_rms: float
    true_tips_rms: float
    normal_error: float
    offset_error: float
    true_tips_rms_encoder: float
    normal_error_encoder: float
    offset_error_encoder: float
    crosscheck_rms: float
    crosscheck_rms_test: float | None
    parameter_errors: dict[str, float]
    converged: bool
    plane_std: tuple[float, float] | None = None  # paper: reported std of (alpha0, d0)

    @property
    def rms_length_error(self) -> float:
        v = [e for nm, e in self.parameter_errors.items() if parse_name(nm)[0] in ("a", "d")]
        return float(np.sqrt(np.mean(np.square(v)))) if v else 0.0

    @property
    def rms_angle_error(self) -> float:
        v = [e for nm, e in self.parameter_errors.items() if parse_name(nm)[0] not in ("a", "d")]
        return float(np.sqrt(np.mean(np.square(v)))) if v else 0.0


@dataclass(frozen=True)
class MethodComparison:
    """``compare_methods`` result: one row per method, in the order paper, equation, normals."""

    rows: tuple[MethodRow, ...]
    internal: tuple[str, ...]
    triples: IntArray
    poses: int

    def row(self, method: str) -> MethodRow:
        for r in self.rows:
            if r.method == method:
                return r
        raise KeyError(method)


def _row(method: str, plane0: Plane, gamma1: float, tips0: FloatArray, own: FloatArray,
         params: FloatArray, true: Model, internal: tuple[str, ...], values: dict[str, float],
         theta: FloatArray, test_theta: FloatArray | None, converged: bool,
         plane_std: tuple[float, float] | None = None) -> MethodRow:
    true0 = model_plane(true)
    g1 = true.value("gamma1")
    enc, true_enc = to_encoder_frame(plane0, gamma1), to_encoder_frame(true0, g1)
    c, s = np.cos(g1), np.sin(g1)
    tips_enc = tips0 @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    ang, off = plane0.pose_error(true0)
    ang_e, off_e = enc.pose_error(true_enc)
    return MethodRow(
        method=method, own_rms=float(np.sqrt(np.mean(own**2))),
        true_tips_rms=float(np.sqrt(np.mean(plane0.distance(tips0) ** 2))),
        normal_error=ang, offset_error=off,
        true_tips_rms_encoder=float(np.sqrt(np.mean(enc.distance(tips_enc) ** 2))),
        normal_error_encoder=ang_e, offset_error_encoder=off_e,
        crosscheck_rms=interdistance_rms(params, true.params, theta),
        crosscheck_rms_test=None if test_theta is None
        else interdistance_rms(params, true.params, test_theta),
        parameter_errors={nm: values[nm] - true.value(nm) for nm in internal},
        converged=converged, plane_std=plane_std)


def compare_methods(true: Model, nominal: Model, theta: FloatArray, *,
                    tip_true: FloatArray | None = None, fixed: tuple[str, ...] = ("a2",),
                    plane_sigma: float = 0.25, test_theta: FloatArray | None = None,
                    triples: str | IntArray = "grid", grid_shape: tuple[int, int] = (8, 12),
                    pairing: str = "first", rng: np.random.Generator | None = None
                    ) -> MethodComparison:
    """The paper's method (NLS), the plane equation and the plane normals on one data set.

    Parameters
    ----------
    true : the robot that made the touches (paper convention, frame -1 on the plane).
    nominal : the start model of every method.
    theta : (m, n) joint readings of the calibration touches, rad.
    tip_true : (m, 3) true tips in the true frame -1, mm; default FK of ``true`` at ``theta``.
    fixed : held at nominal (scale); plane_sigma : plane noise for the NLS, mm.
    test_theta : (mt, n) readings of test touches for the cross-check, or None.
    triples, grid_shape, pairing, rng : the normals' triples (``select_triples``) and pairing.
    """

    theta = _check_theta(nominal, theta)
    if tip_true is None:
        tip_true = tip_jacobian(true.params, theta).tip
    rot_t, org_t = frame0_pose(true)
    tips0 = (np.asarray(tip_true) - org_t) @ rot_t  # true tips in the true frame 0
    internal = axis1_free(nominal, fixed)
    tri = (select_triples(triples, len(theta), rng=rng, grid_shape=grid_shape)
           if isinstance(triples, str) else np.asarray(triples, dtype=np.intp))
    rows = []
    cal = identify(PlaneProblem(model=nominal, theta=theta, fixed=fixed,
                                plane_sigma=plane_sigma))
    rows.append(_row("paper", model_plane(cal.model), cal.model.value("gamma1"), tips0,
                     cal.residuals_after, cal.model.params, true, internal,
                     {nm: cal.model.value(nm) for nm in internal}, theta, test_theta,
                     cal.converged, (cal.std.get("alpha0", np.nan), cal.std.get("d0", np.nan))))
    for fit in (fit_plane_equation(PlaneEquationProblem(model=nominal, theta=theta,
                                                        fixed=fixed)),
                fit_plane_normals(PlaneNormalsProblem(model=nominal, theta=theta, triples=tri,
                                                      fixed=fixed, pairing=pairing))):
        rows.append(_row(fit.method, fit.plane, fit.model.value("gamma1"), tips0,
                         fit.distances, fit.model.params, true, internal, fit.values, theta,
                         test_theta, fit.converged))
    return MethodComparison(rows=tuple(rows), internal=internal, triples=tri,
                            poses=len(theta))
