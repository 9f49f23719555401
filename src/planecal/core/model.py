"""Identification model: rows, named parameters and their status.

A model has rows ``j = 0..n``. Row 0 is the base row (plane frame -1 to frame 0),
rows ``1..n`` are the revolute joints. Each row is

    A_j = Rz(theta_j + gamma_j) Tz(d_j) Tx(a_j) Rx(alpha_j) Ry(beta_j)

with a per-row convention ``dh`` (beta structurally 0) or ``hayati`` (d structurally 0).
Inside the library lengths are mm and angles radians; model files use mm and degrees.

Every parameter is *defined* (structurally zero by the frame definitions of the paper,
section 3.1), *fixed* (a user choice, e.g. ``a2`` for scale) or *free*.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from planecal.errors import PlanecalError

KINDS: tuple[str, ...] = ("gamma", "d", "a", "alpha", "beta")
"""Order of the five parameters of a row in ``Model.params``."""
LENGTH_KINDS = frozenset({"d", "a"})
ANGLE_KINDS = frozenset({"gamma", "alpha", "beta"})
CONVENTIONS = ("dh", "hayati")

Status = Literal["defined", "fixed", "free"]
FloatArray = npt.NDArray[np.float64]

_NAME_RE = re.compile(r"^(gamma|d|a|alpha|beta)(\d+)$")


class ModelError(PlanecalError):
    """A model description is inconsistent."""


@functools.lru_cache(maxsize=4096)  # hot (every index, unit lookup); errors are not cached
def parse_name(name: str) -> tuple[str, int]:
    """Split a parameter name such as ``'alpha3'`` into ``('alpha', 3)``."""
    m = _NAME_RE.match(name)
    if m is None:
        raise ModelError(
            f"'{name}' is not a parameter name; names are gamma, d, a, alpha or beta "
            "followed by a row number, e.g. a2 or gamma6"
        )
    return m.group(1), int(m.group(2))


def is_length(name: str) -> bool:
    """True for a robot length parameter (mm), False for an angle (rad).

    Robot parameter names only (``core.problem.is_length`` also knows the planes').
    """
    return parse_name(name)[0] in LENGTH_KINDS


@dataclass(frozen=True)
class Model:
    """A robot in identification form.

    Attributes
    ----------
    name : str
    params : (n+1, 5) float array
        Rows ``[gamma, d, a, alpha, beta]`` in mm and rad, row 0 the base row.
    conventions : tuple of str, length n+1
        ``'dh'`` or ``'hayati'`` per row.
    joint_limits : (n, 2) float array or None
        Lower and upper limit of each joint reading, rad.
    fixed : tuple of str
        Parameters the model file itself declares fixed (e.g. ``('a2',)``).
    """

    name: str
    params: FloatArray
    conventions: tuple[str, ...]
    joint_limits: FloatArray | None = None
    fixed: tuple[str, ...] = ()
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        params = np.array(self.params, dtype=float)
        if params.ndim != 2 or params.shape[1] != 5 or params.shape[0] < 2:
            raise ModelError(f"params must have shape (n+1, 5) with n >= 1, got {params.shape}")
        params.setflags(write=False)
        object.__setattr__(self, "params", params)
        if len(self.conventions) != params.shape[0]:
            raise ModelError(
                f"{len(self.conventions)} conventions for {params.shape[0]} rows"
            )
        for j, c in enumerate(self.conventions):
            if c not in CONVENTIONS:
                raise ModelError(f"row {j}: convention '{c}' is not one of {CONVENTIONS}")
        object.__setattr__(self, "conventions", tuple(self.conventions))
        if self.joint_limits is not None:
            lim = np.array(self.joint_limits, dtype=float)
            if lim.shape != (self.n_joints, 2):
                raise ModelError(
                    f"joint_limits must have shape ({self.n_joints}, 2), got {lim.shape}"
                )
            if np.any(lim[:, 0] > lim[:, 1]):
                raise ModelError("joint_limits: a lower limit is above its upper limit")
            lim.setflags(write=False)
            object.__setattr__(self, "joint_limits", lim)
        for nm in self.fixed:
            self.index(nm)
        object.__setattr__(self, "fixed", tuple(self.fixed))

    # -- shape -----------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return self.params.shape[0] - 1

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        """All 5(n+1) parameter names, in the order of ``vector``."""
        return tuple(f"{k}{j}" for j in range(self.params.shape[0]) for k in KINDS)

    @property
    def vector(self) -> FloatArray:
        """(5(n+1),) all parameters, mm and rad."""
        return self.params.ravel()

    def index(self, name: str) -> int:
        kind, j = parse_name(name)
        if j > self.n_joints:
            raise ModelError(
                f"'{name}' names row {j}, but the model has rows 0..{self.n_joints}"
            )
        return 5 * j + KINDS.index(kind)

    def value(self, name: str) -> float:
        return float(self.vector[self.index(name)])

    # -- status ----------------------------------------------------------------
    def defined_names(self) -> tuple[str, ...]:
        """Parameters that are structurally zero by the frame definitions.

        - base row ``dh`` (first axis parallel to the plane): gamma0 = a0 = beta0 = 0 and
          d1 = 0 (O_0 is where the common normal x_1 meets axis 1);
        - base row ``hayati`` (first axis perpendicular to the plane): gamma0 = a0 = d0 = 0
          and gamma1 = 0 (rotation about the plane normal is unobservable);
        - every other ``dh`` row: beta_j = 0; every ``hayati`` row: d_j = 0;
        - last row: alpha_n = 0 (end-frame orientation plays no role) and beta_n = 0.
        """
        n = self.n_joints
        out: list[str] = []
        if self.conventions[0] == "dh":
            out += ["gamma0", "a0", "beta0", "d1"]
        else:
            out += ["gamma0", "a0", "d0", "gamma1"]
        for j in range(1, n + 1):
            out.append("beta" + str(j) if self.conventions[j] == "dh" else "d" + str(j))
        out += [f"alpha{n}", f"beta{n}"]
        seen: list[str] = []
        for nm in self.names:  # keep model order, drop duplicates
            if nm in out and nm not in seen:
                seen.append(nm)
        return tuple(seen)

    def status(self, name: str, fixed: tuple[str, ...] = ()) -> Status:
        self.index(name)
        if name in self.defined_names():
            return "defined"
        if name in fixed or name in self.fixed:
            return "fixed"
        return "free"

    def free_names(self, fixed: tuple[str, ...] | list[str] = ()) -> tuple[str, ...]:
        """Free parameters once ``fixed`` (plus the model's own ``fixed``) are held."""
        for nm in fixed:
            self.index(nm)
        hold = set(fixed) | set(self.fixed) | set(self.defined_names())
        return tuple(nm for nm in self.names if nm not in hold)

    # -- derived models ----------------------------------------------------------
    def with_vector(self, vector: FloatArray, name: str | None = None) -> Model:
        vec = np.asarray(vector, dtype=float)
        if vec.shape != (self.params.size,):
            raise ModelError(f"vector must have shape ({self.params.size},), got {vec.shape}")
        return Model(
            name=self.name if name is None else name,
            params=vec.reshape(self.params.shape),
            conventions=self.conventions,
            joint_limits=self.joint_limits,
            fixed=self.fixed,
            meta=dict(self.meta),
        )

    def with_values(self, values: dict[str, float], name: str | None = None) -> Model:
        """Copy with some parameters replaced (mm, rad)."""
        vec = self.vector.copy()
        for nm, v in values.items():
            vec[self.index(nm)] = v
        return self.with_vector(vec, name=name)

    def with_corrections(self, corrections: dict[str, float], name: str | None = None) -> Model:
        """Copy with corrections added (mm, rad)."""
        vec = self.vector.copy()
        for nm, v in corrections.items():
            vec[self.index(nm)] += v
        return self.with_vector(vec, name=name)


def _wrap(angle: FloatArray | float) -> FloatArray:
    """Angle(s) wrapped to (-pi, pi]."""
    return np.asarray(-(np.mod(-np.asarray(angle) + np.pi, 2 * np.pi) - np.pi))


def canonical_vector(nominal: Model, vector: FloatArray,
                     movable: npt.NDArray[np.bool_] | None = None
                     ) -> tuple[FloatArray, FloatArray]:
    """The kinematically equivalent parameter vector nearest ``nominal``, and its sign map.

    Every angle (gamma, alpha, beta) is wrapped to within pi of its nominal value. Then, for
    each joint row j = 1..n whose offset is more than pi/2 from nominal, the equivalent row
    is used: ``gamma_j + pi`` with ``a_j, alpha_j, beta_j`` negated and ``gamma_(j+1) - pi``
    (Rz(pi) commutes with Tz and turns Tx(a) Rx(alpha) Ry(beta) into Tx(-a) Rx(-alpha)
    Ry(-beta) Rz(pi); the trailing Rz(pi) is a turn about the next joint's axis, which the
    next row's offset takes back). The tip is unchanged for every joint reading. A flip is
    made only when every parameter it changes is ``movable`` (default: all) or zero.

    Returns the (N_all,) vector (mm, rad) and the (N_all,) signs (+1 or -1) by which the
    parameters' deviations were multiplied, to transform a covariance:
    ``C' = diag(s) C diag(s)``.
    """
    n_rows = nominal.params.shape[0]
    vec = np.array(vector, dtype=float).copy()
    nom = nominal.params.reshape(-1)
    mov = np.ones(vec.size, dtype=bool) if movable is None else np.asarray(movable, bool)
    sign = np.ones(vec.size)
    angles = np.zeros((n_rows, 5), dtype=bool)
    angles[:, [0, 3, 4]] = True
    ang = angles.reshape(-1)[: vec.size]
    vec[ang] = nom[ang] + _wrap(vec[ang] - nom[ang])
    for j in range(1, n_rows):
        g = 5 * j
        dg = float(_wrap(vec[g] - nom[g]))
        if abs(dg) <= np.pi / 2:
            continue
        flip = [g + 2, g + 3, g + 4]
        nxt = g + 5 if j + 1 < n_rows else None
        changed = [g] + [k for k in flip if vec[k] != 0.0] + ([nxt] if nxt is not None else [])
        if not all(mov[k] for k in changed):
            continue
        step = np.pi if dg < 0 else -np.pi
        vec[g] += step
        vec[flip] = -vec[flip]
        sign[flip] = -sign[flip]
        if nxt is not None:
            vec[nxt] -= step
        for k in [g, g + 3, g + 4] + ([nxt] if nxt is not None else []):
            vec[k] = nom[k] + float(_wrap(vec[k] - nom[k]))
    return vec, sign
