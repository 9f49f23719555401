"""The problem types: touches, and the plane and point identification problems.

These are the bottom-layer data of every stage above: frozen dataclasses whose invariants
(shapes, finiteness, plane labels, pose ids, parameter names) are checked when they are
built, so that nothing numeric ever runs on arrays that do not fit together. A problem is
trimmed only by its ``subset(mask)`` (outlier removal, k-fold, validation), which keeps every
per-touch array in step.

- ``Touches``: joint readings (m, n) rad, with optional plane labels, pose ids, measured
  3-D points and file lines.
- ``PlaneProblem``: plane touches; the calibration equation p_z = 0 in frame -1 for the
  reference plane and n_k . p = e_k for the others (paper section 3.2.1; ``core.planes``).
- ``PointProblem``: 3-D marker points from an instrument (the open-loop model, ``core.pointmodel``
  / ``identification.points``).

Units: mm and rad.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import (
    plane_distance_rows,
    plane_normal_equations,
    tip_jacobian_z,
    tip_position,
)
from planecal.core.model import Model
from planecal.core.model import is_length as robot_is_length
from planecal.core.planes import PLANE_KINDS, PlaneSpec, is_plane_param, multi_plane_loop
from planecal.core.pointmodel import BASE_NAMES, point_defined_names, point_free_names
from planecal.core.solver import RowLoop
from planecal.errors import InputError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
_Rows = TypeVar("_Rows", npt.NDArray, Sequence)
LoopFunction = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray, FloatArray]]
"""g(phi (N_all,), theta (m, n)) -> (g (m, C), dg/dphi (m, C, N_all), dg/dtheta (m, C, n))."""


def is_length(name: str) -> bool:
    """True for a length parameter (mm), False for an angle (rad).

    Robot parameters by their kind (``d``, ``a`` are lengths); plane parameters
    ``<label>.u``, ``<label>.v`` are angles (a tilt of the normal) and ``<label>.e`` a length
    (the offset), see ``core.planes``.
    """
    if is_plane_param(name):
        return name.rpartition(".")[2] == PLANE_KINDS[2]
    return robot_is_length(name)


def to_display(name: str, value: float) -> float:
    """Internal value (mm, rad) of any parameter (robot or plane) to the boundary unit
    (mm, deg)."""
    return float(value) if is_length(name) else float(np.degrees(value))


def from_display(name: str, value: float) -> float:
    """Boundary value (mm, deg) to the internal unit (mm, rad)."""
    return float(value) if is_length(name) else float(np.radians(value))


def std_display(name: str, value: float) -> float:
    """Internal std (mm, rad) to the table unit of seed Table 4 (mm, mrad)."""
    return float(value) if is_length(name) else float(value) * 1e3


def _as_index(mask: npt.ArrayLike, m: int) -> IntArray:
    """Row indices from a boolean mask of length m or an integer index array."""
    arr = np.asarray(mask)
    if arr.dtype == bool:
        if arr.shape != (m,):
            raise ValueError(f"a boolean mask must have shape ({m},), not {arr.shape}")
        return np.flatnonzero(arr)
    idx = arr.astype(np.intp).reshape(-1)
    if idx.size and (idx.min() < -m or idx.max() >= m):
        raise IndexError(f"subset index out of range for {m} touches")
    return idx


def every_kth(rows: _Rows, most: int) -> _Rows:
    """Every k-th of ``rows`` (an array or sequence), k the smallest stride that leaves at
    most ``most`` of them (all of them when there are no more): the thinning rule of the
    checks and views that need only the spread of a large set of touches."""
    return rows[::max(1, -(-len(rows) // most))]


def label_codes(labels: Sequence[str]) -> tuple[list[str], IntArray]:
    """(the distinct labels in first-seen order, (m,) each label's position among them): a
    dict over the labels, never a sort of m strings."""
    where = {lab: k for k, lab in enumerate(dict.fromkeys(labels))}
    return list(where), np.fromiter(map(where.__getitem__, labels), dtype=np.intp,
                                    count=len(labels))


@dataclass(frozen=True)
class Touches:
    """Joint readings of touches, as read from a touch CSV.

    Attributes
    ----------
    theta : (m, n) joint readings, rad (finite).
    plane : tuple of str, length m, or None (the ``plane`` column)
    pose : tuple of str, length m, or None (the ``pose`` column)
    points : (m, 3) measured points, mm, or None (the ``x,y,z`` columns)
    lines : tuple of int, length m or empty (file line of each row, for messages)
    source : str (the file, for messages)
    """

    theta: FloatArray
    plane: tuple[str, ...] | None = None
    pose: tuple[str, ...] | None = None
    points: FloatArray | None = None
    lines: tuple[int, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        theta = np.asarray(self.theta, dtype=float)
        if theta.ndim != 2:
            raise InputError(f"{self.source or 'touches'}: joint readings must be an (m, n) "
                             f"array, got shape {theta.shape}")
        object.__setattr__(self, "theta", theta)
        m = theta.shape[0]
        for name in ("plane", "pose"):
            val = getattr(self, name)
            if val is not None:
                val = tuple(map(str, val))  # C loop: str of a str is itself
                if len(val) != m:
                    raise InputError(f"{self.source or 'touches'}: {len(val)} {name} labels "
                                     f"for {m} touches")
                object.__setattr__(self, name, val)
        if self.points is not None:
            pts = np.asarray(self.points, dtype=float)
            if pts.shape != (m, 3):
                raise InputError(f"{self.source or 'touches'}: points have shape {pts.shape}, "
                                 f"expected ({m}, 3)")
            object.__setattr__(self, "points", pts)
        lines = (tuple(np.asarray(self.lines, dtype=np.int64).tolist())
                 if len(self.lines) else ())
        if lines and len(lines) != m:
            raise InputError(f"{self.source or 'touches'}: {len(lines)} line numbers for "
                             f"{m} touches")
        object.__setattr__(self, "lines", lines)

    @property
    def count(self) -> int:
        """Number of touches m."""
        return int(self.theta.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.theta.shape[1])

    def subset(self, mask: npt.ArrayLike) -> Touches:
        """The touches selected by ``mask`` ((m,) bool, or integer indices), in that order."""
        idx = _as_index(mask, self.count)

        def pick(t: tuple | None) -> tuple | None:  # numpy's take, not a Python loop
            return None if t is None else tuple(np.array(t, dtype=object)[idx].tolist())

        lines = tuple(np.asarray(self.lines, dtype=np.int64)[idx].tolist()) if self.lines else ()

        return Touches(
            theta=self.theta[idx],
            plane=pick(self.plane),
            pose=pick(self.pose),
            points=None if self.points is None else self.points[idx],
            lines=lines,
            source=self.source,
        )


def plane_loop(model: Model) -> LoopFunction:
    """The single-plane loop function g(phi, theta) = p_z (frame -1) for ``solver.LoopProblem``."""
    shape = model.params.shape

    def g(phi: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tj = tip_jacobian_z(phi.reshape(shape), theta)  # the z row only (same numbers)
        return tj.tip[:, 2:3], tj.d_params, tj.d_theta

    def normal(phi: FloatArray, theta: FloatArray, y: FloatArray, block: int):
        return plane_normal_equations(phi.reshape(shape), theta, _Z_NORMAL, _Z_OFFSET,
                                      _Z_DNORMAL, np.zeros(theta.shape[0], dtype=np.intp), y,
                                      block)

    def distance_rows(phi: FloatArray, theta: FloatArray, y: FloatArray):
        return plane_distance_rows(phi.reshape(shape), theta, _Z_NORMAL, _Z_OFFSET,
                                   _Z_DNORMAL, np.zeros(theta.shape[0], dtype=np.intp), y)

    def distances(phi: FloatArray, theta: FloatArray) -> FloatArray:
        return tip_position(phi.reshape(shape), theta)[:, 2:3]

    loop = RowLoop(g, lambda a, b: loop, normal, distance_rows, distances)  # any rows alike
    return loop


_Z_NORMAL = np.array([[0.0, 0.0, 1.0]])  # the reference plane of frame -1: p_z = 0
_Z_OFFSET = np.zeros(1)
_Z_DNORMAL = np.zeros((1, 2, 3))


def _check_sigma(value: float | None, what: str) -> None:
    if value is not None and not (np.isfinite(value) and value > 0):
        raise InputError(f"{what} must be a finite number > 0, got {value!r}")


def _check_joint_sigma(value: FloatArray | None, n: int) -> FloatArray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or arr.size not in (1, n):
        raise InputError(f"joint noise: give one value or {n} (one per joint), got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError("joint noise must be finite and >= 0")
    return np.broadcast_to(arr, (n,)).copy()


@dataclass(frozen=True)
class PlaneProblem:
    """A plane calibration problem.

    Attributes
    ----------
    model : Model
        Nominal model; the start, and for ILM the prior mean phi_bar (paper eq. 5).
    theta : (m, n)
        Joint readings of the touches, rad.
    fixed : tuple of str
        Parameters held at their ``model`` value (besides the structurally defined ones).
    plane_sigma : float or None
        Plane/probe noise std, mm. NLS needs it only for the chi-square; ILM requires it.
    joint_sigma : (n,) or None
        Joint reading noise std, rad (ILM). None means 0.
    prior_std : dict name -> std (mm, rad), or None
        ILM prior std per free parameter; ``inf`` means no prior. Missing names get the
        default (``identification.identify.DEFAULT_PRIOR_STD``).
    test_theta : (mt, n) or None
        Joint readings of independent test touches, rad.
    plane_of : (m,) int or None
        Plane of each touch: 0 the reference plane (p_z = 0), k the plane ``planes[k - 1]``.
        None: every touch is on the reference plane.
    planes : tuple of PlaneSpec
        The non-reference planes (``core.planes``), 3 parameters each.
    test_plane_of : (mt,) int or None
        Plane of each test touch (as ``plane_of``).
    """

    model: Model
    theta: FloatArray
    fixed: tuple[str, ...] = ()
    plane_sigma: float | None = None
    joint_sigma: FloatArray | None = None
    prior_std: dict[str, float] | None = None
    test_theta: FloatArray | None = None
    plane_of: IntArray | None = None
    planes: tuple[PlaneSpec, ...] = ()
    test_plane_of: IntArray | None = None

    def __post_init__(self) -> None:
        n = self.model.n_joints
        theta = np.asarray(self.theta, dtype=float)
        if theta.ndim != 2 or theta.shape[1] != n:
            raise InputError(f"touches have shape {theta.shape}; the model has {n} joints")
        if not np.all(np.isfinite(theta)):
            raise InputError("joint readings must be finite (NaN or inf found)")
        object.__setattr__(self, "theta", theta)
        m = theta.shape[0]
        object.__setattr__(self, "fixed", tuple(self.fixed))
        object.__setattr__(self, "planes", tuple(self.planes))
        labels = [sp.label for sp in self.planes]
        if len(set(labels)) != len(labels):
            raise InputError(f"plane labels repeat: {labels}")
        object.__setattr__(self, "plane_of", self._check_plane_of(self.plane_of, m, "plane_of"))
        if self.test_theta is not None:
            tt = np.asarray(self.test_theta, dtype=float)
            if tt.ndim != 2 or tt.shape[1] != n:
                raise InputError(f"test touches have shape {tt.shape}; the model has {n} joints")
            if not np.all(np.isfinite(tt)):
                raise InputError("test joint readings must be finite (NaN or inf found)")
            object.__setattr__(self, "test_theta", tt)
            object.__setattr__(self, "test_plane_of",
                               self._check_plane_of(self.test_plane_of, tt.shape[0],
                                                    "test_plane_of"))
        elif self.test_plane_of is not None:
            raise InputError("test_plane_of is given without test_theta")
        _check_sigma(self.plane_sigma, "the plane noise sigma")
        object.__setattr__(self, "joint_sigma", _check_joint_sigma(self.joint_sigma, n))
        names = set(self.names)
        unknown = [nm for nm in self.fixed if nm not in names]
        if unknown:
            raise InputError(f"fixed parameter {unknown[0]!r} is not a parameter of this "
                             f"problem (parameters: {', '.join(self.names)})")
        if self.prior_std is not None:
            bad = [nm for nm in self.prior_std if nm not in names]
            if bad:
                raise InputError(f"prior std given for {bad[0]!r}, which is not a parameter "
                                 "of this problem")

    def _check_plane_of(self, plane_of: IntArray | None, m: int, what: str) -> IntArray | None:
        if plane_of is None:
            return None
        arr = np.asarray(plane_of)
        if arr.shape != (m,) or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
            raise InputError(f"{what} must be ({m},) integers, got shape {arr.shape}, "
                             f"dtype {arr.dtype}")
        arr = arr.astype(np.intp)
        if arr.size and (arr.min() < 0 or arr.max() > len(self.planes)):
            raise InputError(f"{what} holds plane {int(arr.max())}, but the problem has planes "
                             f"0..{len(self.planes)}")
        return arr

    @property
    def count(self) -> int:
        """Number of touches m."""
        return int(self.theta.shape[0])

    @functools.cached_property  # frozen: computed once per problem (a hot path)
    def names(self) -> tuple[str, ...]:
        """All parameter names: the robot's, then u, v, e of each extra plane."""
        return self.model.names + tuple(nm for sp in self.planes for nm in sp.names())

    @functools.cached_property  # frozen: computed once per problem (a hot path)
    def free(self) -> tuple[str, ...]:
        """The free parameters: neither defined, nor fixed, nor held by a plane spec."""
        plane_fixed = set(self.fixed) - set(self.model.names)
        robot_fixed = tuple(nm for nm in self.fixed if nm not in plane_fixed)
        out = self.model.free_names(robot_fixed)
        for sp in self.planes:
            hold = set(sp.defined()) | set(sp.held()) | plane_fixed
            out += tuple(nm for nm in sp.names() if nm not in hold)
        return out

    @property
    def phi_bar(self) -> FloatArray:
        """(N_all,) start of every parameter, in the order of ``names``."""
        return np.concatenate([self.model.vector] + [sp.start() for sp in self.planes])

    @property
    def labels(self) -> tuple[str, ...]:
        """Plane labels by ``plane_of`` value (0 = the reference plane)."""
        return ("reference",) + tuple(sp.label for sp in self.planes)

    def plane_index(self) -> IntArray:
        """(m,) plane of each touch (zeros when ``plane_of`` is None)."""
        return (np.zeros(self.count, dtype=np.intp) if self.plane_of is None
                else self.plane_of)

    def index(self, name: str) -> int:
        """Position of ``name`` in ``names`` (and in ``phi_bar``)."""
        if name in self.model.names or not is_plane_param(name):
            return self.model.index(name)
        return self.names.index(name)

    def free_index(self) -> IntArray:
        """(N,) positions of the free parameters in ``names`` (read-only, computed once)."""
        return self._free_index

    @functools.cached_property  # frozen: computed once per problem (a hot path)
    def _free_index(self) -> IntArray:
        idx = np.array([self.index(nm) for nm in self.free], dtype=np.intp)
        idx.setflags(write=False)
        return idx

    def length_mask(self, names: tuple[str, ...] | None = None) -> npt.NDArray[np.bool_]:
        """(N,) True where a parameter (default: the free ones) is a length (mm)."""
        if names is None:
            return self._free_length_mask.copy()
        return np.array([is_length(nm) for nm in names], dtype=bool)

    @functools.cached_property  # frozen: computed once per problem (a hot path)
    def _free_length_mask(self) -> npt.NDArray[np.bool_]:
        return np.array([is_length(nm) for nm in self.free], dtype=bool)

    def loop(self) -> LoopFunction:
        """The loop function g(phi_all, theta) of this problem (see ``core.solver``)."""
        if not self.planes:
            return plane_loop(self.model)
        return multi_plane_loop(self.model.params.shape, self.plane_index(), self.planes)

    def subset(self, mask: npt.ArrayLike) -> PlaneProblem:
        """The same problem on the touches selected by ``mask`` ((m,) bool or indices).

        Every per-touch array (``theta``, ``plane_of``) is trimmed together; test touches,
        planes, fixed names and noise are kept.
        """
        idx = _as_index(mask, self.count)
        return replace(self, theta=self.theta[idx],
                        plane_of=None if self.plane_of is None else self.plane_of[idx])

    def with_test(self, test_theta: FloatArray | None,
                  test_plane_of: IntArray | None = None) -> PlaneProblem:
        """The same problem with other independent test touches."""
        return replace(self, test_theta=test_theta, test_plane_of=test_plane_of)

    def solution_phi(self, values: dict[str, float]) -> FloatArray:
        """(N_all,) every parameter with ``values`` (free name -> value) set, the rest at start."""
        phi = self.phi_bar.copy()
        for nm, v in values.items():
            phi[self.index(nm)] = v
        return phi

    def jacobian(self, phi: FloatArray | None = None,
                 loop: LoopFunction | None = None) -> tuple[FloatArray, FloatArray]:
        """(J (m, N), r (m,)): d (plane distance) / d (free parameters), and the distances.

        At ``phi`` (all parameters; default the start), as it is: the Jacobian the
        observability indices of a calibration are computed on. ``loop`` as in
        ``projected_jacobian``.
        """
        phi = self.phi_bar if phi is None else np.asarray(phi, dtype=float)
        g, K, _ = (self.loop() if loop is None else loop)(phi, self.theta)
        return K[:, 0, self.free_index()], g[:, 0]

    def projected_jacobian(self, phi: FloatArray | None = None,
                           loop: LoopFunction | None = None) -> tuple[FloatArray, FloatArray]:
        """(J (m, N), r (m,)): the free-parameter Jacobian with its residual component removed.

        At ``phi`` (all parameters; default the start). The plane constraint is homogeneous
        in the lengths: scaling every length by (1 + e) changes p_z into (1 + e) p_z, so
        J v_scale = r exactly. That direction is "observed" only through the misfit of the
        current model, never through the geometry; removing the component of J along r
        removes this spurious information and nothing else worth having (one of m >> N
        dimensions). Used by the identifiability check, auto-fix and the observability
        report. ``loop``: this problem's loop function, when the caller holds one (e.g. a
        ``core.solver.MemoLoop`` that has the evaluation at ``phi`` already).
        """
        J, r = self.jacobian(phi, loop)
        nr = float(np.linalg.norm(r))
        if nr > 0:
            rhat = r / nr
            J = J - np.outer(rhat, rhat @ J)
        return J, r


@dataclass(frozen=True)
class PointProblem:
    """An open-loop calibration problem from measured 3-D marker points.

    Attributes
    ----------
    model : Model
        Nominal robot (rows 1..n are used; row 0 is replaced by the instrument frame). Its
        marker row n must place the measured marker (gamma_n, d_n, a_n). For ILM it is
        the prior mean of rows 1..n.
    theta : (m, n) joint readings, rad.
    points : (m, 3) measured marker positions in the instrument frame, mm.
    fixed : tuple of str
        Robot parameters held at their ``model`` value. ``model.fixed`` (a plane scale
        length, typically) is ignored: points determine the scale.
    point_sigma : float or (3,) or None
        Instrument noise std per axis of the instrument frame, mm. NLS needs it only for
        the chi-square; ILM requires it.
    joint_sigma : (n,) or None
        Joint reading noise std, rad (ILM). None means 0.
    prior_std : dict name -> std (mm, rad), or None
        ILM prior std per free parameter; ``inf`` = no prior. Defaults: no prior on the six
        instrument-frame parameters, the default prior on the robot's.
    test_theta, test_points : (mt, n) rad and (mt, 3) mm, or None
        Independent test poses, predicted with the fitted instrument frame.
    """

    model: Model
    theta: FloatArray
    points: FloatArray
    fixed: tuple[str, ...] = ()
    point_sigma: float | tuple[float, float, float] | None = None
    joint_sigma: FloatArray | None = None
    prior_std: dict[str, float] | None = None
    test_theta: FloatArray | None = None
    test_points: FloatArray | None = None

    def __post_init__(self) -> None:
        n = self.model.n_joints
        theta = np.asarray(self.theta, dtype=float)
        pts = np.asarray(self.points, dtype=float)
        if theta.ndim != 2 or theta.shape[1] != n:
            raise InputError(f"joint readings have shape {theta.shape}; the model has "
                             f"{n} joints")
        if pts.shape != (theta.shape[0], 3):
            raise InputError(f"points have shape {pts.shape}, expected ({theta.shape[0]}, 3)")
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(pts))):
            raise InputError("joint readings and points must be finite (NaN or inf found)")
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "fixed", tuple(self.fixed))
        if (self.test_theta is None) != (self.test_points is None):
            raise InputError("give both test_theta and test_points, or neither")
        if self.test_theta is not None:
            tt = np.asarray(self.test_theta, dtype=float)
            tp = np.asarray(self.test_points, dtype=float)
            if tt.ndim != 2 or tt.shape[1] != n or tp.shape != (tt.shape[0], 3):
                raise InputError(f"test poses have shapes {tt.shape} and {tp.shape}; expected "
                                 f"(mt, {n}) and (mt, 3)")
            object.__setattr__(self, "test_theta", tt)
            object.__setattr__(self, "test_points", tp)
        sig = self.sigma_vector
        if sig is not None and not (np.all(np.isfinite(sig)) and np.all(sig > 0)):
            raise InputError("the point noise sigma must be finite and > 0")
        object.__setattr__(self, "joint_sigma", _check_joint_sigma(self.joint_sigma, n))
        for nm in self.fixed:
            self.model.index(nm)  # raises for an unknown name
            if nm in BASE_NAMES:
                raise InputError(f"fixed parameter {nm} is part of the instrument frame, which "
                                 "a point calibration always estimates; do not fix it")
            if nm in point_defined_names(self.model):
                raise InputError(f"fixed parameter {nm} is structurally defined in the point "
                                 "model")

    @property
    def count(self) -> int:
        """Number of poses m."""
        return int(self.theta.shape[0])

    @functools.cached_property  # frozen: computed once per problem (a hot path)
    def free(self) -> tuple[str, ...]:
        """Free parameters of the point model (27 for the PUMA 560)."""
        return point_free_names(self.model, self.fixed)

    @property
    def sigma_vector(self) -> FloatArray | None:
        """(3,) instrument noise std per axis, mm, or None."""
        if self.point_sigma is None:
            return None
        return np.broadcast_to(np.asarray(self.point_sigma, dtype=float), (3,)).copy()

    def subset(self, mask: npt.ArrayLike) -> PointProblem:
        """The same problem on the poses selected by ``mask`` ((m,) bool or indices)."""
        idx = _as_index(mask, self.count)
        return replace(self, theta=self.theta[idx], points=self.points[idx])


