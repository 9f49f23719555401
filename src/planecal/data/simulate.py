"""Simulated plane touches: a true robot, reachable touch poses, noisy joint readings.

Method note sections 6 and 8, seed paper section 4. Frame -1 is the plane frame, the plane
is p_z = 0. For the PUMA 560 (row 0 = Tz(740) Rx(90)) the robot base sits at z = +740 and
joint axis 1 is parallel to the plane. The probe axis is z_n (the last frame's z axis); at
every touch it points *into* the plane, tilted from -z by at most ``tilt_max_deg``.

Pipeline of ``simulate``: targets on the plane (8 x 12 grid plus uniform random points),
true tip = target + Gaussian endpoint noise, random probe orientation, closed-form
inverse kinematics of the nominal-structure PUMA as a start, damped Newton on the true
(perturbed, non-spherical-wrist) robot to the exact tip, reachability checks (joint
limits, wrist singularity), retries, then Gaussian joint-reading noise.

Lengths mm, angles rad inside; ``TABLE3_ERRORS_DISPLAY`` and ``TouchPlan`` use mm and deg.

Joint limits of the built-in PUMA (robots/puma560.yaml). Corke's limits (J1 +-160, J2
-45..225, J3 -225..45, J4 -110..170, J5 +-100, J6 +-266 deg) convert by
theta_TableI = q_Corke + (90, 180, 180, 0, 0, 0) deg: with these offsets every link frame
of Table 1 is a fixed rotation of Corke's (tests/test_simulate.py checks it). The J1 offset
is a placement choice: +90 makes the robot face the plane at mid-range of J1 (the note's
-90 faces it away, so only reach-over-backwards postures touch). Physical up is
z_0 = -y of the plane frame. J4 stays widened to +-180 because the wrist-flip symmetry
(q4 + 180, -q5, q6 + 180) fits the same rigid links, which would map J4 to 70..350 instead;
J5 +-100 is symmetric and so safe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.limits import (
    BYTES_PER_SIMULATED_TOUCH,
    MAX_SECONDS,
    check_limit,
    check_touch_count,
)
from planecal.core.model import Model
from planecal.core.problem import from_display
from planecal.data.ik import _puma_signs, _wrap, numerical_ik, puma_ik
from planecal.errors import PlanecalError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

TABLE3_ERRORS_DISPLAY: dict[str, float] = {
    "gamma1": -3.439, "gamma2": 7.028, "gamma3": -2.693,
    "gamma4": -6.932, "gamma5": -1.749, "gamma6": -14.331,
    "d0": 5.27, "d3": 1.19, "d4": -2.03, "d5": -0.19, "d6": -0.4,
    "a1": 0.27, "a2": 0.0, "a3": -0.67, "a4": 0.06, "a5": -0.01, "a6": -0.7,
    "alpha0": -4.963, "alpha1": 0.021, "alpha2": 0.104, "alpha3": 0.04,
    "alpha4": 0.0225, "alpha5": 0.008, "beta2": -0.275,
}
"""Seed Table 3, identified errors of the PUMA 560 w.r.t. Table 1 (mm, deg).

Only the non-defined parameters are listed (the table's structural zeros are left out).
a2 is 0: the paper fixed it (a2 = 432.3 mm from the Optotrak calibration)."""

_RANDOM_TRIES = 17  # orientations tried at a random target before the point is replaced
_BRANCHES: tuple[tuple[int, int, int], ...] = (
    (-1, -1, 1), (-1, -1, -1), (-1, 1, 1), (-1, 1, -1),
    (1, -1, 1), (1, -1, -1), (1, 1, 1), (1, 1, -1),
)
"""(arm, elbow, wrist) branches of ``puma_ik`` in the order they are tried. For the built-in
PUMA 560 (robot facing the plane at mid-range of joint 1) arm = elbow = -1 is the usual
posture: upper arm forward, elbow above the shoulder-wrist line (up = z_0 = -y)."""


class SimulationError(PlanecalError):
    """A touch plan cannot be realised by the robot (unreachable targets)."""


def table3_errors() -> dict[str, float]:
    """Seed Table 3 errors in mm and rad, keyed by parameter name."""
    return {k: from_display(k, v) for k, v in TABLE3_ERRORS_DISPLAY.items()}


def true_robot(
    nominal: Model,
    errors: str | Model = "table3",
    *,
    std_mm: float = 0.5,
    std_deg: float = 0.05,
    rng: np.random.Generator | None = None,
) -> Model:
    """The robot that generates the data.

    Parameters
    ----------
    nominal : Model
    errors : 'table3' | 'none' | 'random' | Model
        ``'table3'``: nominal + seed Table 3 errors (non-defined parameters only);
        ``'none'``: the nominal itself; ``'random'``: Gaussian errors of ``std_mm`` (lengths)
        and ``std_deg`` (angles) on every non-defined parameter (needs ``rng``); a ``Model``
        is returned as is once it is checked to have the rows and conventions of ``nominal``.
    """
    if isinstance(errors, Model):
        if errors.params.shape != nominal.params.shape or errors.conventions != nominal.conventions:
            raise PlanecalError(
                f"true model '{errors.name}' has rows {errors.conventions}, the nominal "
                f"'{nominal.name}' has {nominal.conventions}; they must match"
            )
        return errors
    defined = set(nominal.defined_names())
    if errors == "none":
        return nominal.with_vector(nominal.vector, name=f"{nominal.name} (true = nominal)")
    if errors == "table3":
        corr = table3_errors()
        missing = [k for k in corr if k not in nominal.names]
        if missing:
            raise PlanecalError(
                f"errors='table3' is for the PUMA 560; model '{nominal.name}' has no {missing}"
            )
        corr = {k: v for k, v in corr.items() if k not in defined}
        return nominal.with_corrections(corr, name=f"{nominal.name} + Table 3 errors")
    if errors == "random":
        if rng is None:
            raise PlanecalError("errors='random' needs an rng (numpy.random.Generator)")
        corr = {}
        for k in nominal.names:
            if k in defined:
                continue
            is_len = k.startswith(("d", "a")) and not k.startswith("alpha")
            corr[k] = rng.normal(0.0, std_mm if is_len else np.radians(std_deg))
        return nominal.with_corrections(corr, name=f"{nominal.name} + random errors")
    raise PlanecalError(
        f"errors={errors!r} is not one of 'table3', 'none', 'random' or a Model"
    )


# ---------------------------------------------------------------------------------------
# touch plans
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TouchPlan:
    """Where and how the probe touches the plane (mm and deg).

    Attributes
    ----------
    grid : (rows, columns)
        Grid touches: ``rows`` values of y by ``columns`` values of x at the centres of the
        grid cells of the region. (0, 0) for none.
    random : int
        Extra touches at uniform random points of the region.
    region_mm : (xmin, xmax, ymin, ymax)
        Touched region of the plane p_z = 0, frame -1, mm.
    tilt_max_deg : float
        Largest angle between the probe axis z_n and the inward normal -z (uniform in
        [0, tilt_max], azimuth and spin about the probe axis uniform).
    min_wrist_deg : float
        Keep both the joint-5 reading theta5 and the true angle theta5 + gamma5 at least this
        far from 0 and 180 deg (the PUMA wrist singularity).
    plane_noise_mm : (sx, sy, sz)
        Endpoint noise std in x, y, z of frame -1, mm (z is the plane reading noise).
    joint_noise_rad : float or (n,) floats
        Joint-reading noise std, rad.
    max_retries : int
        Random tilts/spins tried for a target (in batches of 16) before it is given up.
    """

    grid: tuple[int, int] = (8, 12)
    random: int = 24
    region_mm: tuple[float, float, float, float] = (-600.0, 600.0, -500.0, 500.0)
    tilt_max_deg: float = 60.0
    min_wrist_deg: float = 10.0
    plane_noise_mm: tuple[float, float, float] = (0.25, 0.25, 0.25)
    joint_noise_rad: float | tuple[float, ...] = 1e-4
    max_retries: int = 200

    def __post_init__(self) -> None:
        x0, x1, y0, y1 = self.region_mm
        if not all(abs(v) <= 1e5 for v in self.region_mm):
            raise PlanecalError(f"region_mm {self.region_mm}: give finite values within "
                                "+-1e5 mm")
        if not (x0 < x1 and y0 < y1):
            raise PlanecalError(f"region_mm {self.region_mm}: need xmin < xmax and ymin < ymax")
        if min(self.grid) < 0 or self.random < 0:
            raise PlanecalError("grid sizes and random count must be >= 0")
        if not 0.0 <= self.tilt_max_deg < 90.0:
            raise PlanecalError(f"tilt_max_deg {self.tilt_max_deg}: must be in [0, 90)")
        if min(self.plane_noise_mm) < 0 or np.min(self.joint_noise_rad) < 0:
            raise PlanecalError("noise standard deviations must be >= 0")

    @property
    def count(self) -> int:
        return self.grid[0] * self.grid[1] + self.random


@dataclass(frozen=True)
class Simulation:
    """Simulated touches (m poses).

    Attributes
    ----------
    theta_true : (m, n) true joint readings, rad (FK of the true robot puts the tip at
        ``tip_true`` to < 1e-9 mm)
    theta_read : (m, n) readings with joint noise, rad
    tip_true : (m, 3) true probe tip in frame -1, mm: target + endpoint noise (off the plane
        by the z noise)
    is_grid : (m,) bool, grid touch or random touch
    target : (m, 3) noise-free point on the plane, mm
    tool_rotation : (m, 3, 3) rotation of the last frame of the true robot at each touch
    """

    theta_true: FloatArray
    theta_read: FloatArray
    tip_true: FloatArray
    is_grid: BoolArray
    target: FloatArray
    tool_rotation: FloatArray

    @property
    def count(self) -> int:
        return self.theta_true.shape[0]


def touch_targets(plan: TouchPlan, rng: np.random.Generator) -> tuple[FloatArray, BoolArray]:
    """Grid then random points of the plan on p_z = 0.

    Returns
    -------
    points : (m, 3) mm, grid first (row-major: y outer, x inner), then random
    is_grid : (m,) bool
    """
    x0, x1, y0, y1 = plan.region_mm
    rows, cols = plan.grid
    ys = y0 + (np.arange(rows) + 0.5) * (y1 - y0) / max(rows, 1)  # cell centres
    xs = x0 + (np.arange(cols) + 0.5) * (x1 - x0) / max(cols, 1)
    gy, gx = np.meshgrid(ys, xs, indexing="ij")
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    rand = _random_points(plan, plan.random, rng)
    is_grid = np.r_[np.ones(len(grid), bool), np.zeros(len(rand), bool)]
    return np.vstack([grid, rand]), is_grid


def _random_points(plan: TouchPlan, count: int, rng: np.random.Generator) -> FloatArray:
    x0, x1, y0, y1 = plan.region_mm
    xy = rng.uniform((x0, y0), (x1, y1), size=(count, 2))
    return np.column_stack([xy, np.zeros(count)])


def probe_rotations(count: int, tilt_max: float, rng: np.random.Generator) -> FloatArray:
    """(count, 3, 3) random tool rotations whose z axis points into the plane.

    z = (sin t cos a, sin t sin a, -cos t), t uniform in [0, tilt_max] (rad), a and the
    spin about z uniform in [0, 2 pi).
    """
    t = rng.uniform(0.0, tilt_max, count)
    az = rng.uniform(0.0, 2 * np.pi, count)
    spin = rng.uniform(0.0, 2 * np.pi, count)
    z = np.column_stack([np.sin(t) * np.cos(az), np.sin(t) * np.sin(az), -np.cos(t)])
    x0 = np.array([1.0, 0.0, 0.0]) - z[:, :1] * z  # e_x minus its z part (|z_x| < 1)
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = np.cross(z, x0)
    x = np.cos(spin)[:, None] * x0 + np.sin(spin)[:, None] * y0
    return np.stack([x, np.cross(z, x), z], axis=2)


def _structural_start(true: Model) -> Model:
    """The true robot with its non-structural PUMA parameters snapped (IK start model)."""
    p = np.array(true.params)
    for j in range(1, p.shape[0]):
        p[j, 3] = np.round(p[j, 3] / (np.pi / 2)) * (np.pi / 2)
        p[j, 4] = 0.0
    p[1, 2] = p[4, 2] = p[5, 2] = p[5, 1] = 0.0
    return true.with_vector(p.ravel())


def _reachable(
    true: Model,
    start: Model,
    tip: FloatArray,
    rot: FloatArray,
    min_wrist: float,
) -> tuple[FloatArray, BoolArray]:
    """Try the 8 closed-form branches, refine on ``true``, check limits and wrist.

    Returns theta (m, n) (NaN where unreachable) and ok (m,).
    """
    m = tip.shape[0]
    theta = np.full((m, true.n_joints), np.nan)
    ok = np.zeros(m, bool)
    lim = true.joint_limits
    gamma5 = true.params[5, 0]
    for arm, elbow, wrist in _BRANCHES:
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            break
        th0 = puma_ik(start, tip[todo], rot[todo], arm=arm, elbow=elbow, wrist=wrist)
        th0 += start.params[1:, 0] - true.params[1:, 0]  # same joint angles q, true offsets
        th, conv = numerical_ik(true, tip[todo], rot[todo], th0)
        th = _wrap(th)
        good = conv & (np.minimum(np.abs(np.sin(th[:, 4] + gamma5)), np.abs(np.sin(th[:, 4])))
                       >= np.sin(min_wrist))
        if lim is not None:
            lo, hi = lim[:, 0], lim[:, 1]
            shifted = lo + np.mod(th - lo, 2 * np.pi)  # smallest equivalent reading >= lo
            good &= np.all(shifted <= hi, axis=1)
            th = np.where(np.isfinite(th), shifted, th)
        theta[todo[good]] = th[good]
        ok[todo[good]] = True
    return theta, ok


def _solve_targets(
    true: Model, start: Model, tip: FloatArray, plan: TouchPlan, rng: np.random.Generator,
    max_tries: int,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Reach every tip, drawing new tilts/spins for the failures (vectorised retries).

    Returns theta (m, n) rad (NaN rows where unreachable), rotations (m, 3, 3), ok (m,).
    """
    m = tip.shape[0]
    theta = np.full((m, true.n_joints), np.nan)
    rot = np.zeros((m, 3, 3))
    ok = np.zeros(m, bool)
    tilt, wrist = np.radians(plan.tilt_max_deg), np.radians(plan.min_wrist_deg)
    tries = 0
    while tries < max_tries:
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            break
        k = 1 if tries == 0 else min(16, max_tries - tries)  # orientations per target
        tries += k
        rep = np.repeat(todo, k)
        r = probe_rotations(rep.size, tilt, rng)
        th, good = _reachable(true, start, tip[rep], r, wrist)
        good = good.reshape(-1, k)
        first = np.argmax(good, axis=1)  # first successful orientation of each target
        hit = good.any(axis=1)
        pick = (np.arange(todo.size) * k + first)[hit]
        theta[todo[hit]], rot[todo[hit]] = th[pick], r[pick]
        ok[todo[hit]] = True
    return theta, rot, ok


def _noisy(plan: TouchPlan, targets: FloatArray, rng: np.random.Generator) -> FloatArray:
    """(m, 3) targets plus Gaussian endpoint noise, mm."""
    return targets + rng.normal(size=targets.shape) * np.asarray(plan.plane_noise_mm)


def simulate(
    true: Model,
    plan: TouchPlan,
    rng: np.random.Generator,
    *,
    nominal: Model | None = None,
) -> Simulation:
    """Simulate the touches of ``plan`` by the robot ``true``.

    Grid targets must all be reachable (``SimulationError`` otherwise, naming the region and
    tilt to reduce); an unreachable random target is replaced by a new random point.

    Parameters
    ----------
    true : Model
        The robot that touches (6-joint PUMA structure, e.g. ``true_robot(nominal)``).
    plan : TouchPlan
    rng : numpy.random.Generator
    nominal : Model, optional
        Model whose closed-form IK starts the Newton refinement; default the true robot with
        its non-structural parameters snapped to the PUMA structure (the closer start).
    """
    check_plane_simulation(true, plan, nominal)
    start = _structural_start(true) if nominal is None else nominal
    targets, is_grid = touch_targets(plan, rng)
    tips = _noisy(plan, targets, rng)
    theta, rot, ok = _solve_targets(true, start, tips, plan, rng, plan.max_retries)
    bad_grid = np.flatnonzero(is_grid & ~ok)
    if bad_grid.size:
        pts = ", ".join(f"({x:.0f}, {y:.0f})" for x, y in targets[bad_grid[:4], :2])
        raise SimulationError(
            f"{bad_grid.size} grid target(s) unreachable, e.g. at {pts} mm, after "
            f"{plan.max_retries} random tilts/spins each: reduce region_mm {plan.region_mm} "
            f"or tilt_max_deg {plan.tilt_max_deg}"
        )
    for _ in range(50):  # replace unreachable random targets by new random points
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            break
        targets[todo] = _random_points(plan, todo.size, rng)
        tips[todo] = _noisy(plan, targets[todo], rng)
        th, r, good = _solve_targets(true, start, tips[todo], plan, rng, _RANDOM_TRIES)
        theta[todo], rot[todo], ok[todo] = th, r, good
    if not ok.all():
        raise SimulationError(
            f"random targets unreachable: reduce region_mm {plan.region_mm} "
            f"or tilt_max_deg {plan.tilt_max_deg}"
        )
    return _finish(theta, tips, is_grid, targets, rot, plan, rng)


def check_plane_simulation(true: Model, plan: TouchPlan, nominal: Model | None = None) -> None:
    """Refuse, before any computing, a plane simulation planecal cannot do.

    The plane touches are solved with the PUMA's closed-form IK (6 joints, PUMA structure),
    and the plan's size is bounded by ``MAX_TOUCHES``, the memory and the time limit.
    """

    for m in (true, nominal):
        if m is not None:
            if m.n_joints != 6:
                raise SimulationError(
                    f"model '{m.name}' has {m.n_joints} joints; plane touches are simulated "
                    "for a 6-joint PUMA-structure arm only (use --measure points, or "
                    "planecal plan / select for other robots)")
            _puma_signs(m)
    check_simulation_size(plan.count, "plane")


SECONDS_PER_PLANE_TOUCH = 0.001
"""Time of one simulated plane touch (IK, retries): measured 0.28 ms (PUMA 560 model) and
0.57 ms (UR5 description, two planes) of CPU per touch at 1e5 touches on the shared 2-core
machine under load (benchmarks/RESULTS.md, issue 25), rounded up to 1 ms (the earlier 5 ms
was 10-20x pessimistic: it refused 1e5 touches at the default time limit)."""
SECONDS_PER_POINT_POSE = 0.001


def check_simulation_size(count: int, kind: str = "plane") -> None:
    """Refuse a simulation beyond the touch, memory or time limits (before allocating)."""

    what = f"{count} simulated {'touches' if kind == 'plane' else 'poses'}"
    check_touch_count(count, what, BYTES_PER_SIMULATED_TOUCH)
    per = SECONDS_PER_PLANE_TOUCH if kind == "plane" else SECONDS_PER_POINT_POSE
    check_limit(MAX_SECONDS, count * per, f"{what} (estimated time)")


def _finish(
    theta: FloatArray, tips: FloatArray, is_grid: BoolArray, targets: FloatArray,
    rot: FloatArray, plan: TouchPlan, rng: np.random.Generator,
) -> Simulation:
    """Add joint-reading noise and pack the result."""
    noise = np.broadcast_to(np.asarray(plan.joint_noise_rad, float), (theta.shape[1],))
    read = theta + rng.normal(size=theta.shape) * noise
    return Simulation(theta_true=theta, theta_read=read, tip_true=tips, is_grid=is_grid,
                      target=targets, tool_rotation=rot)


def candidate_poses(
    true: Model, count: int, plan: TouchPlan, rng: np.random.Generator
) -> Simulation:
    """``count`` random reachable touch poses on the plan's region (no grid), vectorised.

    Unreachable random points are replaced by new ones, so the poses are uniform over the
    reachable part of the region. Noise as in ``plan``.
    """
    check_plane_simulation(true, TouchPlan(grid=(0, 0), random=count,
                                           region_mm=plan.region_mm,
                                           tilt_max_deg=plan.tilt_max_deg))
    start = _structural_start(true)
    targets = np.zeros((0, 3))
    tips = np.zeros((0, 3))
    theta = np.zeros((0, true.n_joints))
    rot = np.zeros((0, 3, 3))
    for _ in range(50):
        need = count - len(targets)
        if need <= 0:
            break
        t = _random_points(plan, need, rng)
        tp = _noisy(plan, t, rng)
        th, r, ok = _solve_targets(true, start, tp, plan, rng, _RANDOM_TRIES)
        targets, tips = np.vstack([targets, t[ok]]), np.vstack([tips, tp[ok]])
        theta, rot = np.vstack([theta, th[ok]]), np.concatenate([rot, r[ok]])
    if len(targets) < count:
        raise SimulationError(
            f"found only {len(targets)} of {count} reachable poses: reduce region_mm "
            f"{plan.region_mm} or tilt_max_deg {plan.tilt_max_deg}"
        )
    return _finish(theta, tips, np.zeros(count, bool), targets, rot, plan, rng)
