"""Touch-pose design on any robot: candidate touches to choose from.

``generate_candidates`` draws noise-free random reachable touch poses of the nominal robot:
on the plane p_z = 0 of frame -1 for an identification model, spread over given planes for
a robot description. Pose selection (``design.select``) chooses among them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.describesim import TouchSide, simulate_description
from planecal.data.simulate import TouchPlan, candidate_poses
from planecal.design.clearance import KeepOut, description_arm, model_arm, violations
from planecal.design.defaults import DESCRIPTION_TILT_DEG
from planecal.design.parallel import map_tasks
from planecal.design.poses import PoseStudy, fit_trend, subset_index
from planecal.errors import InputError, PlanecalError
from planecal.identification.assemble import Assembled
from planecal.identification.observability import auto_fix
from planecal.identification.stages import assemble_in_terms
from planecal.robot.describe import RobotDescription, description_fk
from planecal.robot.terms import auto_fix_in_terms, parameter_terms

FloatArray = npt.NDArray[np.float64]

MODEL_TILT_DEG = 60.0
"""Default largest probe tilt from the plane normal for an identification model (deg)."""


def default_tilt(robot: Model | RobotDescription) -> float:
    """The default largest probe tilt (deg) of generated touches of ``robot``."""
    return DESCRIPTION_TILT_DEG if isinstance(robot, RobotDescription) else MODEL_TILT_DEG


KEEP_OUT_ROUNDS = 8
"""Rounds of drawing more candidates to replace those that do not keep clear."""
MIN_KEEP_RATE = 0.02
"""Below this share of random candidates keeping clear, a plane is refused (its region lies
in the robot's body or behind another plane)."""

Draw = Callable[[int], tuple[FloatArray, FloatArray, tuple[str, ...] | None, FloatArray]]
"""draw(k) -> k candidates: theta (k, n) rad, tips (k, 3) mm, plane labels, arm (k, f, 3)."""


def keep_clear(draw: Draw, count: int, keep_out: KeepOut, what: str
               ) -> tuple[FloatArray, FloatArray]:
    """``count`` candidates of ``draw`` that keep clear of ``keep_out`` (``violations``).

    Draws more while too few keep clear (at most ``KEEP_OUT_ROUNDS`` rounds, each sized by
    the share kept so far). Returns theta (count, n) and tips (count, 3); an ``InputError``
    naming ``what`` and an example reason when fewer than ``count`` keep clear, or fewer
    than ``MIN_KEEP_RATE`` of those drawn.
    """
    keep_t: list[FloatArray] = []
    keep_p: list[FloatArray] = []
    drawn, kept, example = 0, 0, ""
    for _ in range(KEEP_OUT_ROUNDS):
        ask = count if not drawn else min(
            int(np.ceil(1.2 * (count - kept) / max(kept / drawn, MIN_KEEP_RATE))) + 1,
            20 * count)
        theta, tips, labels, arm = draw(ask)
        why = violations(keep_out, tips, labels, arm=arm)
        ok = np.array([not r for r in why], dtype=bool)
        example = example or next((r for r in why if r), "")
        drawn += ok.size
        kept += int(ok.sum())
        keep_t.append(theta[ok])
        keep_p.append(tips[ok])
        if kept >= count or kept < MIN_KEEP_RATE * drawn:
            break
    if kept < count:
        raise InputError(
            f"{what}: only {kept} of {drawn} random reachable touches keep clear of the "
            f"robot's base and of the planes (e.g. {example}); give the plane a center and "
            "region away from the robot, or change --clearance-mm / --plane-clearance-mm "
            f"({keep_out.describe()}; the planes are taken as infinite: surfaces that do not "
            "reach each other are planned in separate runs)")
    return np.vstack(keep_t)[:count], np.vstack(keep_p)[:count]


def candidate_touches(desc: RobotDescription, sides: tuple[TouchSide, ...], count: int,
                      tilt_max_deg: float, rng: np.random.Generator,
                      keep_out: KeepOut | None = None) -> Touches:
    """``count`` noise-free random reachable touch poses spread over the planes (nominal IK).

    The count is split evenly over the planes (the first planes get the remainder). With
    ``keep_out`` (``design.clearance``), only touches that keep clear of the robot's base
    and of the planes (``keep_clear``).
    """
    k = len(sides)
    per = [count // k + (1 if i < count % k else 0) for i in range(k)]
    thetas, labels = [], []
    for side, c in zip(sides, per, strict=True):
        if c <= 0:
            continue

        def draw(m: int, side: TouchSide = side) -> tuple[FloatArray, FloatArray,
                                                          tuple[str, ...], FloatArray]:
            th = simulate_description(desc, (side,), rng, random=m,
                                      tilt_max_deg=tilt_max_deg).theta_true
            return (th, description_fk(desc, th), (side.plane.label,) * m,
                    description_arm(desc, th))

        if keep_out is None:
            th = draw(c)[0]
        else:
            th = keep_clear(draw, c, keep_out, f"plane '{side.plane.label}'")[0]
        thetas.append(th)
        labels += [side.plane.label] * c
    theta = np.vstack(thetas)
    return Touches(theta=theta, plane=tuple(labels),
                   pose=tuple(f"c{i}" for i in range(len(theta))), points=None)


def generate_candidates(robot: Model | RobotDescription, count: int, rng: np.random.Generator,
                        *, sides: tuple[TouchSide, ...] = (), tilt_max_deg: float | None = None,
                        region_mm: tuple[float, float, float, float] | None = None,
                        keep_out: KeepOut | None = None) -> Touches:
    """``count`` noise-free random reachable touch poses of the nominal ``robot``.

    An identification model: on its plane p_z = 0 of frame -1 over ``region_mm`` (default
    ``TouchPlan``'s), with the tip points x, y, z in frame -1; a description: spread over
    the planes ``sides`` (``data.describesim.robot_side``; plane column, no points).
    ``tilt_max_deg``: largest probe tilt from the plane normal (default ``default_tilt``).
    ``keep_out``: only touches that keep clear of the robot's base and the planes
    (``design.clearance``: ``description_keep_out`` or ``model_keep_out``); None: any.
    """
    if count < 1:
        raise InputError(f"candidate count {count}: must be >= 1")
    tilt = default_tilt(robot) if tilt_max_deg is None else float(tilt_max_deg)
    if isinstance(robot, RobotDescription):
        if not sides:
            raise InputError(f"{robot.name} is a robot description: give the touch planes "
                             "in its base frame")
        if region_mm is not None:
            raise InputError("a region in frame -1 is for an identification model; for a "
                             "robot description give each plane's region")
        return candidate_touches(robot, sides, count, tilt, rng, keep_out)
    if sides:
        raise InputError("touch planes in the base frame are for a robot description; an "
                         "identification model's plane is p_z = 0 of frame -1")
    kw: dict[str, Any] = {} if region_mm is None else {"region_mm": region_mm}
    plan = TouchPlan(grid=(0, 0), random=count, plane_noise_mm=(0.0, 0.0, 0.0),
                     joint_noise_rad=0.0, tilt_max_deg=tilt, **kw)
    model = robot

    def draw(m: int) -> tuple[FloatArray, FloatArray, None, FloatArray]:
        sim = candidate_poses(model, m, replace(plan, random=m), rng)
        return sim.theta_true, sim.target, None, model_arm(model, sim.theta_true)

    if keep_out is None:
        theta, points = draw(count)[:2]
    else:
        theta, points = keep_clear(draw, count, keep_out, "the plane")
    return Touches(theta=theta, pose=tuple(f"c{i}" for i in range(count)), points=points)


def design_problem_jacobian(desc: RobotDescription, touches: Touches,
                            fixed: tuple[str, ...] | None,
                            fixed_entries: dict[str, float | None] | None = None
                            ) -> tuple[FloatArray, tuple[str, ...], tuple[str, ...]]:
    """The design Jacobian of ``touches`` on ``desc`` with ``fixed`` held (None and no
    ``fixed_entries``: auto-fix).

    ``fixed_entries``: DH-table entries held in the user's terms (``stages.
    assemble_in_terms``). Returns J (m, N), the N free names and one line per parameter
    auto-fix held, in the user's terms (empty when something is held). The problem is the
    one ``assemble`` builds (reference plane fitted to the nominal tips, one more plane per
    label).
    """
    asm, _ = assemble_in_terms(desc, touches, fixed=tuple(fixed or ()),
                               fixed_entries=fixed_entries)
    problem = asm.problem
    J, _ = problem.projected_jacobian()
    free, values = problem.free, problem.phi_bar[problem.free_index()]
    reasons: tuple[str, ...] = ()
    if fixed is None and not fixed_entries:
        more, why = auto_fix(J, free, values=values)
        if more:
            keep = [k for k, nm in enumerate(free) if nm not in more]
            free = tuple(free[k] for k in keep)
            J = J[:, keep]
            reasons = reasons_in_terms(asm, why)
    return J, free, reasons


def reasons_in_terms(asm: Assembled, reasons: list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Auto-fix reasons of a description's assembly in the user's terms (unchanged for an
    identification model)."""
    if asm.conversion is None:
        return tuple(reasons)
    model = asm.problem.model
    return auto_fix_in_terms(asm.conversion, model, reasons,
                             parameter_terms(asm.conversion, model))


def description_pose_study(desc: RobotDescription, sides: tuple[TouchSide, ...],
                           rng: np.random.Generator, *, candidates: int = 1000,
                           sizes: Iterable[int] = range(30, 201, 10), draws: int = 100,
                           fixed: tuple[str, ...] | None = None, tilt_max_deg: float = 45.0,
                           progress: Callable[[int], object] | None = None,
                           jobs: int | None = None, scheduler: str | None = None,
                           fixed_entries: dict[str, float | None] | None = None
                           ) -> tuple[PoseStudy, tuple[str, ...]]:
    """The pose study (paper Figure 3) for a robot description on its planes.

    ``candidates`` random reachable noise-free touch poses spread over the planes
    (``candidate_touches``, nominal IK); the design Jacobian of all of them once
    (``design_problem_jacobian``, auto-fix when ``fixed`` is None); ``draws`` random subsets
    per size and the NAI (O4) of each. No grid plans (the grid comparison is the PUMA's).
    With ``jobs`` or ``scheduler`` the sizes are independent tasks with their own seeds
    (``design.parallel.map_tasks``), as in ``design.poses.pose_study``; the result is the
    same for every ``jobs`` and ``scheduler``. ``progress(1)`` after each size.

    Returns the study and the auto-fix reasons (one line per held parameter).
    """
    sizes_arr = np.asarray(list(sizes), dtype=np.intp)
    if sizes_arr.size == 0 or sizes_arr.min() < 1 or sizes_arr.max() > candidates:
        raise PlanecalError(f"subset sizes must be in 1..{candidates}")
    if draws < 1:
        raise PlanecalError("draws must be >= 1")
    cand = candidate_touches(desc, sides, candidates, tilt_max_deg, rng)
    J, free, reasons = design_problem_jacobian(desc, cand, fixed, fixed_entries)
    M = J.shape[0]
    if jobs is not None or scheduler is not None:
        seeds = np.random.SeedSequence(int(rng.integers(0, 2**63 - 1))).spawn(sizes_arr.size)
        tasks = [(J, int(k), draws, s) for k, s in zip(sizes_arr, seeds, strict=True)]
        out = map_tasks(_subsets_task, tasks, jobs=1 if jobs is None else jobs,
                        scheduler=scheduler, progress=progress)
        nai = np.array(out).reshape(sizes_arr.size, draws)
    else:
        nai = np.empty((sizes_arr.size, draws))
        for i, k in enumerate(sizes_arr):
            nai[i] = subset_index(J, np.argsort(rng.random((draws, M)), axis=1)[:, :k])
            if progress:
                progress(1)
    study = PoseStudy(sizes=sizes_arr, nai=nai, trend=fit_trend(sizes_arr, nai), grids=(),
                      grid_nai=np.empty((0, 0)), random_at_grid=np.empty((0, draws)),
                      paper_nai=np.empty(0), candidates=M, free=free,
                      full_nai=float(subset_index(J, np.arange(M)[None])[0]))
    return study, reasons


def _subsets_task(task: tuple) -> FloatArray:
    """(J, k, draws, seed) -> (draws,) NAI of random k-subsets of J's rows."""
    J, k, draws, seed = task
    rng = np.random.default_rng(seed)
    return subset_index(J, np.argsort(rng.random((draws, J.shape[0])), axis=1)[:, :k])
