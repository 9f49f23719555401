"""Benefit of pose selection: a selected pose set versus the paper's 8 x 12 grid + 24 random.

``selection_benefit`` touches both sets with a true robot, runs a Monte Carlo of NLS
calibrations at the fixed poses and compares the observability indices, the predicted and
actual parameter errors and the tip error over the whole workspace (``benefit_lines`` prints
the table). The selection itself is ``planecal.design.poses.select``. Units: mm and rad.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.problem import PlaneProblem, std_display
from planecal.data.ik import numerical_ik
from planecal.data.simulate import TouchPlan, candidate_poses, simulate
from planecal.design.parallel import map_tasks
from planecal.design.poses import IntArray, select
from planecal.identification.identify import identify, plane_jacobian
from planecal.identification.observability import indices, parameter_std

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PoseSetResult:
    """One pose set in ``selection_benefit`` (mm and rad).

    ``predicted_std`` (N,): sigma * sqrt(diag (J^T J)^-1) at the nominal model;
    ``rms_error`` (N,): RMS over the trials of (estimate - truth); ``workspace_rms`` (T,):
    per trial, the RMS over the workspace configurations of the 3-D tip error of the
    calibrated model against the true robot; ``plane_rms`` (T,): RMS plane distance after.
    """

    name: str
    count: int
    indices: dict[str, float]
    condition_number: float
    predicted_std: FloatArray
    rms_error: FloatArray
    workspace_rms: FloatArray
    plane_rms: FloatArray
    converged: int


@dataclass(frozen=True)
class Benefit:
    free: tuple[str, ...]
    selected: PoseSetResult
    paper: PoseSetResult
    nominal_workspace_rms: float  # of the uncalibrated nominal model, mm
    trials: int
    workspace_poses: int

    @property
    def nai_ratio(self) -> float:
        return self.selected.indices["O4"] / self.paper.indices["O4"]


def workspace_configurations(model: Model, count: int, rng: np.random.Generator) -> FloatArray:
    """(count, n) joint readings uniform within the model's joint limits (rad; +-pi if none)."""
    n = model.n_joints
    lim = model.joint_limits if model.joint_limits is not None else np.tile([-np.pi, np.pi],
                                                                            (n, 1))
    return rng.uniform(lim[:, 0], lim[:, 1], size=(count, n))


def _benefit_trial(args: tuple) -> tuple[FloatArray, float, float, bool]:
    """One noise draw at fixed poses: (parameter errors, workspace RMS, plane RMS, converged)."""
    nominal, true, sim, fixed, plan, Q, tip_true_ws, sigma, truth, seed = args
    free = nominal.free_names(fixed)
    m, n = sim.theta_true.shape
    joint_sigma = np.broadcast_to(np.asarray(plan.joint_noise_rad, dtype=float), (n,))
    r = np.random.default_rng(int(seed))
    tip = sim.target + r.normal(size=(m, 3)) * np.asarray(plan.plane_noise_mm)
    theta, _ = numerical_ik(true, tip, sim.tool_rotation, sim.theta_true)
    read = theta + r.normal(size=(m, n)) * joint_sigma
    cal = identify(PlaneProblem(model=nominal, theta=read, fixed=fixed, plane_sigma=sigma))
    err = np.array([cal.values[nm] for nm in free]) - truth
    d = tip_position(cal.model.params, Q) - tip_true_ws
    return err, float(np.sqrt(np.mean(np.sum(d**2, axis=1)))), cal.rms_after, cal.converged


def _trial_tasks(nominal: Model, true: Model, sim, fixed: tuple[str, ...], plan: TouchPlan,
                 seeds: Iterable[int], Q: FloatArray, tip_true_ws: FloatArray,
                 sigma: float) -> list[tuple]:
    truth = np.array([true.value(nm) for nm in nominal.free_names(fixed)])
    return [(nominal, true, sim, fixed, plan, Q, tip_true_ws, sigma, truth, int(seed))
            for seed in seeds]


def _pose_set_result(name: str, nominal: Model, sim, fixed: tuple[str, ...], sigma: float,
                     trials: list[tuple[FloatArray, float, float, bool]]) -> PoseSetResult:
    free = nominal.free_names(fixed)
    J = plane_jacobian(nominal, sim.theta_true, free)
    ind = indices(J)
    e = np.array([t[0] for t in trials])
    return PoseSetResult(name=name, count=sim.theta_true.shape[0], indices=ind.as_dict(),
                         condition_number=ind.condition_number,
                         predicted_std=parameter_std(J, sigma),
                         rms_error=np.sqrt(np.mean(e**2, axis=0)),
                         workspace_rms=np.array([t[1] for t in trials]),
                         plane_rms=np.array([t[2] for t in trials]),
                         converged=int(sum(int(t[3]) for t in trials)))


def selection_benefit(nominal: Model, true: Model, rng: np.random.Generator, *,
                      count: int = 120, candidates: int = 5000, trials: int = 100,
                      index: str = "O4", fixed: tuple[str, ...] = ("a2",),
                      plan: TouchPlan | None = None, workspace: int = 2000, jobs: int = 1,
                      scheduler: str | None = None,
                      progress: Callable[[int], object] | None = None) -> Benefit:
    """Selected poses against the paper's 8 x 12 grid + 24 random, in the paper's setup.

    Both sets are touched by ``true`` on ``plan`` (default ``TouchPlan()``: the paper's
    region, tilts up to 60 deg, sigma_plane 0.25 mm, sigma_theta 0.1 mrad). The selected
    set is ``select`` (index ``index``) of ``count`` out of ``candidates`` random reachable
    poses, using the Jacobian at the *nominal* model (what a user can compute). Indices
    and predicted std are at the nominal model. Monte Carlo: ``trials`` noise draws at the
    fixed poses (same per-trial seeds for both sets), NLS with ``fixed`` held at nominal
    on all ``count`` touches; the workspace error uses ``workspace`` joint configurations
    uniform within the joint limits (the whole workspace, not only the plane).

    The 2 x ``trials`` noise draws are independent tasks, each with its own seed, run by
    ``design.parallel.map_tasks`` (a dask.distributed ``scheduler`` address, else ``jobs``
    local processes): the result does not depend on either. ``progress(1)`` after each.
    """
    plan = TouchPlan() if plan is None else plan
    if plan.count != count:
        plan = TouchPlan(grid=plan.grid, random=max(count - plan.grid[0] * plan.grid[1], 0),
                         region_mm=plan.region_mm, tilt_max_deg=plan.tilt_max_deg,
                         min_wrist_deg=plan.min_wrist_deg, plane_noise_mm=plan.plane_noise_mm,
                         joint_noise_rad=plan.joint_noise_rad)
    sigma = float(plan.plane_noise_mm[2])
    paper_sim = simulate(true, plan, rng, nominal=nominal)
    cand = candidate_poses(true, candidates, plan, rng)
    free = nominal.free_names(fixed)
    sel = select(plane_jacobian(nominal, cand.theta_true, free), count, index=index).indices
    chosen = _subset_simulation(cand, sel)
    Q = workspace_configurations(true, workspace, rng)
    seeds = rng.integers(0, 2**63 - 1, size=trials)

    tip_true_ws = tip_position(true.params, Q)
    tasks = (_trial_tasks(nominal, true, chosen, fixed, plan, seeds, Q, tip_true_ws, sigma)
             + _trial_tasks(nominal, true, paper_sim, fixed, plan, seeds, Q, tip_true_ws,
                            sigma))
    done = map_tasks(_benefit_trial, tasks, jobs=jobs, scheduler=scheduler, progress=progress)
    d0 = tip_position(nominal.params, Q) - tip_true_ws
    return Benefit(
        free=free,
        selected=_pose_set_result(f"selected ({index})", nominal, chosen, fixed, sigma,
                                  done[:trials]),
        paper=_pose_set_result("8x12 grid + 24 random", nominal, paper_sim, fixed, sigma,
                               done[trials:]),
        nominal_workspace_rms=float(np.sqrt(np.mean(np.sum(d0**2, axis=1)))),
        trials=trials, workspace_poses=workspace)


def _subset_simulation(sim, idx: IntArray):
    return replace(sim, theta_true=sim.theta_true[idx], theta_read=sim.theta_read[idx],
                   tip_true=sim.tip_true[idx], is_grid=sim.is_grid[idx],
                   target=sim.target[idx], tool_rotation=sim.tool_rotation[idx])


def benefit_lines(b: Benefit) -> list[str]:
    """Text table of a ``Benefit`` (mm and mrad)."""

    s, p = b.selected, b.paper
    out = [f"{'':24}{'selected':>14}{'grid+random':>14}{'ratio':>8}"]
    for key in ("O1", "O2", "O3", "O4", "O5", "A_optimality"):
        out.append(f"{key:24}{s.indices[key]:>14.4g}{p.indices[key]:>14.4g}"
                   f"{s.indices[key] / p.indices[key]:>8.2f}")
    out.append(f"{'condition number':24}{s.condition_number:>14.2f}{p.condition_number:>14.2f}")
    ws_s, ws_p = float(np.mean(s.workspace_rms)), float(np.mean(p.workspace_rms))
    out.append(f"{'workspace RMS tip err mm':24}{ws_s:>14.4f}{ws_p:>14.4f}{ws_s / ws_p:>8.2f}")
    out.append(f"{'  (median over trials)':24}{np.median(s.workspace_rms):>14.4f}"
               f"{np.median(p.workspace_rms):>14.4f}")
    out.append(f"{'plane RMS after mm':24}{np.mean(s.plane_rms):>14.4f}"
               f"{np.mean(p.plane_rms):>14.4f}")
    out.append(f"(nominal model workspace RMS {b.nominal_workspace_rms:.2f} mm; {b.trials} "
               f"trials; {b.workspace_poses} workspace configurations)")
    out.append("")
    out.append(f"{'param':>8}{'pred std sel':>14}{'pred std grid':>14}{'RMS err sel':>13}"
               f"{'RMS err grid':>13}   (mm / mrad)")
    for k, nm in enumerate(b.free):
        vals = [std_display(nm, v[k]) for v in (s.predicted_std, p.predicted_std,
                                                 s.rms_error, p.rms_error)]
        out.append(f"{nm:>8}{vals[0]:>14.4f}{vals[1]:>14.4f}{vals[2]:>13.4f}{vals[3]:>13.4f}")
    return out
