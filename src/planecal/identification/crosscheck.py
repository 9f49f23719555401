"""Frame-free comparison of two kinematic models (seed paper section 5.1), and the paper's
procedure for choosing the scale length of a plane calibration.

``crosscheck``: the tip points of both models at the same joint readings, all pairwise
inter-point distances, and the RMS and maximum of their difference. Distances do not depend
on the base frame, so a plane model (frame -1 on the plane) and an open-loop model (frame -1 =
the instrument) compare fairly.

The "mixed parameter set" (``mixed_model``): the *internal* parameters from one model, the base
and end link from the other. Internal parameters (``internal_names``) are those of rows
1..n-1 that neither calibration defines by its own frame choice: the geometry between
consecutive joint axes (a_j, alpha_j, d_j or beta_j) and the joint offsets gamma_2..gamma_{n-1}.
Not internal: row 0 (the base: plane or instrument frame), gamma_1 and d_1 (where frame 0
sits on axis 1 and where its x axis points), row n (the probe or marker on the last link),
and every structurally defined parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.spatial.distance import pdist

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.identification.points import rigid_fit

if TYPE_CHECKING:  # annotations only: imported at run time inside the functions
    from planecal.identification.identify import Calibration
    from planecal.identification.points import PointCalibration
    from planecal.studies.experiment import ExperimentSetup

FloatArray = npt.NDArray[np.float64]


def internal_names(model: Model) -> tuple[str, ...]:
    """Internal parameters of ``model`` (module docstring): rows 1..n-1 without gamma1, d1
    and the per-row structural zeros (beta of dh rows, d of hayati rows)."""
    n = model.n_joints
    out = []
    for j in range(1, n):
        for kind in ("gamma", "d", "a", "alpha", "beta"):
            nm = f"{kind}{j}"
            if nm in ("gamma1", "d1"):
                continue
            if (kind == "beta" and model.conventions[j] == "dh") or (
                    kind == "d" and model.conventions[j] == "hayati"):
                continue
            out.append(nm)
    return tuple(out)


def mixed_model(internal_from: Model, frame_from: Model, name: str | None = None) -> Model:
    """``frame_from`` with its internal parameters replaced by those of ``internal_from``.

    Both models must have the same rows and conventions.
    """
    from planecal.errors import InputError

    if (internal_from.params.shape != frame_from.params.shape
            or internal_from.conventions[1:] != frame_from.conventions[1:]):
        raise InputError(f"models '{internal_from.name}' and '{frame_from.name}' have different "
                         "rows; a mixed parameter set needs the same robot structure")
    vals = {nm: internal_from.value(nm) for nm in internal_names(frame_from)}
    return frame_from.with_values(
        vals, name=name or f"{frame_from.name} with internal parameters of {internal_from.name}")


def aligned_rms(tips: FloatArray, reference: FloatArray) -> float:
    """RMS 3-D distance (mm) of ``tips`` (m, 3) to ``reference`` after the best rigid fit."""
    R, t = rigid_fit(tips, reference)
    r = tips @ R.T + t - reference
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


@dataclass(frozen=True)
class CrossCheck:
    """Result of ``crosscheck``, mm.

    rms_mm, max_mm : RMS and maximum |d_a - d_b| over all pairs of inter-point distances.
    mean_mm : mean of d_a - d_b (a scale difference shows here).
    pairs, poses : number of pairs m(m-1)/2 and of poses m.
    aligned_rms_a_mm, aligned_rms_b_mm : each model's RMS tip error against ``true`` after
        the best rigid alignment (None without a true model).
    rms_a_true_mm, rms_b_true_mm : the inter-distance RMS of each model against ``true``.
    """

    rms_mm: float
    max_mm: float
    mean_mm: float
    pairs: int
    poses: int
    name_a: str
    name_b: str
    aligned_rms_a_mm: float | None = None
    aligned_rms_b_mm: float | None = None
    rms_a_true_mm: float | None = None
    rms_b_true_mm: float | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def distance_stats(pa: FloatArray, pb: FloatArray) -> tuple[float, float, float]:
    """RMS, maximum |.| and mean of the inter-point distance differences of two (m, 3) point
    sets at the same poses, mm (all m (m - 1) / 2 pairs; free of either frame)."""
    diff = pdist(pa) - pdist(pb)
    return (float(np.sqrt(np.mean(diff**2))), float(np.max(np.abs(diff))),
            float(np.mean(diff)))


def crosscheck(model_a: Model, model_b: Model, theta: FloatArray, *,
               true: Model | None = None) -> CrossCheck:
    """Compare two models by the inter-point distances of their tips at ``theta`` (m, n) rad.

    Needs m >= 2. With ``true`` (simulation) each model is also compared with the truth.
    """
    from planecal.errors import InputError

    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    if theta.shape[0] < 2:
        raise InputError("a cross-check needs at least 2 poses")
    for mdl in (model_a, model_b) + ((true,) if true is not None else ()):
        if mdl.n_joints != theta.shape[1]:
            raise InputError(f"model '{mdl.name}' has {mdl.n_joints} joints, the poses have "
                             f"{theta.shape[1]}")
    pa, pb = tip_position(model_a.params, theta), tip_position(model_b.params, theta)
    rms, mx, mean = distance_stats(pa, pb)
    m = theta.shape[0]
    out = CrossCheck(rms_mm=rms, max_mm=mx, mean_mm=mean, pairs=m * (m - 1) // 2, poses=m,
                     name_a=model_a.name, name_b=model_b.name)
    if true is not None:
        pt = tip_position(true.params, theta)
        out = replace(out, aligned_rms_a_mm=aligned_rms(pa, pt),
                      aligned_rms_b_mm=aligned_rms(pb, pt),
                      rms_a_true_mm=distance_stats(pa, pt)[0],
                      rms_b_true_mm=distance_stats(pb, pt)[0])
    return out


# ---------------------------------------------------------------------------------------
# the paper's choice of the scale length (section 5.1, Table 2)
# ---------------------------------------------------------------------------------------
PAPER_TABLE2 = {  # fixed: (condition number, NAI, cross-check RMS calibration, test) mm
    ("d4",): (58.35, 7.06e-4, 0.865, 0.799),
    ("a2",): (74.89, 4.24e-4, 0.746, 0.780),
    ("a2", "d4"): (54.32, 7.72e-4, 0.269, 0.325),
}
PAPER_OPEN_LOOP = {"rms_mm": 0.156, "std_a2_mm": 0.0677, "std_d4_mm": 0.0876,
                   "chi2": 110.6, "chi2_expected": 153}


@dataclass(frozen=True)
class ScaleChoice:
    """One plane calibration of the study: ``fixed`` held at their open-loop values.

    crosscheck_calibration / crosscheck_test: the mixed set (internal parameters from the
    open-loop model, base and probe from this plane model) against this plane model, at the
    calibration and test touches. crosscheck_true: this plane model against the true robot.
    """

    fixed: tuple[str, ...]
    values: dict[str, float]
    calibration: Calibration
    crosscheck_calibration: CrossCheck
    crosscheck_test: CrossCheck | None
    crosscheck_true: CrossCheck


@dataclass(frozen=True)
class ScaleLengthStudy:
    """Result of ``scale_length_study``: the open-loop fit, the candidates' std, the
    recommendation and one plane calibration per choice."""

    open_loop: PointCalibration
    candidate_std: dict[str, float]
    recommended: str
    choices: tuple[ScaleChoice, ...]
    open_loop_true: CrossCheck  # open-loop model against the true robot, at the touches


def scale_length_study(setup: ExperimentSetup, rng: np.random.Generator, *, points: int = 60,
                       point_noise_mm: float = 0.1, point_joint_noise_rad: float = 0.0,
                       candidates: tuple[str, ...] = ("a2", "d4")) -> ScaleLengthStudy:
    """The paper's procedure for the scale length, in simulation.

    1. Open-loop calibration (NLS) from ``points`` marker points of ``setup.true`` spread
       through the workspace, instrument noise ``point_noise_mm`` per axis.
    2. Read the std of each candidate length; recommend the smallest.
    3. Simulate the plane touches of ``setup`` (``experiment.run_experiment``'s data: plan,
       split into calibration and ``setup.n_test`` test touches) and run an NLS plane
       calibration with each candidate fixed alone, then with all fixed, at their
       open-loop values.
    4. Cross-check each with the mixed parameter set (seed Table 2).

    ``setup`` is an ``experiment.ExperimentSetup`` (e.g. ``paper_setup(nominal)``).
    """
    from planecal.core.problem import PlaneProblem, PointProblem
    from planecal.data.pointsim import simulate_points, workspace_poses
    from planecal.data.simulate import simulate
    from planecal.identification.identify import identify
    from planecal.identification.points import identify_points
    from planecal.studies.experiment import split

    theta_pts = workspace_poses(setup.true, points, rng)
    psim = simulate_points(setup.true, theta_pts, rng, noise_mm=point_noise_mm,
                           joint_noise_rad=point_joint_noise_rad)
    ol = identify_points(PointProblem(model=setup.nominal, theta=psim.theta_read,
                                      points=psim.points, point_sigma=point_noise_mm))
    cstd = {c: ol.std[c] for c in candidates}
    best = min(cstd, key=cstd.__getitem__)
    sim = simulate(setup.true, setup.plan, rng, nominal=setup.nominal)
    cal_idx, test_idx = split(sim.theta_read.shape[0], setup.n_test, rng)
    th_cal, th_test = sim.theta_read[cal_idx], sim.theta_read[test_idx]
    combos = [(c,) for c in candidates] + ([tuple(candidates)] if len(candidates) > 1 else [])
    choices = []
    for fixed in combos:
        vals = {c: ol.model.value(c) for c in fixed}
        cal = identify(PlaneProblem(model=setup.nominal.with_values(vals), theta=th_cal,
                                    fixed=fixed, plane_sigma=setup.plane_sigma,
                                    test_theta=th_test if len(th_test) else None))
        mixed = mixed_model(ol.model, cal.model)
        choices.append(ScaleChoice(
            fixed=fixed, values=vals, calibration=cal,
            crosscheck_calibration=crosscheck(mixed, cal.model, th_cal),
            crosscheck_test=crosscheck(mixed, cal.model, th_test) if len(th_test) > 1
            else None,
            crosscheck_true=crosscheck(cal.model, setup.true, th_cal, true=setup.true)))
    return ScaleLengthStudy(open_loop=ol, candidate_std=cstd, recommended=best,
                            choices=tuple(choices),
                            open_loop_true=crosscheck(ol.model, setup.true, th_cal,
                                                      true=setup.true))


def scale_study_text(study: ScaleLengthStudy) -> str:
    """Text table of the study next to the paper's numbers (seed section 5.1, Table 2)."""
    ol = study.open_loop
    P, N = ol.poses, len(ol.free)
    L = [f"open-loop calibration from {P} points, {N} parameters: RMS {ol.rms_after:.4f} mm "
         f"(paper {PAPER_OPEN_LOOP['rms_mm']} mm; noise level "
         f"sqrt(3)*sigma*sqrt((3P-N)/3P) = "
         f"{np.sqrt(3) * ol.settings['point_sigma_mm'][0] * np.sqrt((3 * P - N) / (3 * P)):.4f}"
         " mm)" + (f", chi-square {ol.chi2:.1f} / {ol.chi2_expected:.0f}" if ol.chi2 else ""),
         "  std of the candidate scale lengths: " + ", ".join(
             f"{c} {s:.4f} mm (paper {PAPER_OPEN_LOOP.get(f'std_{c}_mm', float('nan'))})"
             for c, s in study.candidate_std.items())
         + f"; recommended: fix {study.recommended}",
         f"  open-loop model against the truth: inter-distance RMS "
         f"{study.open_loop_true.rms_mm:.4f} mm",
         "",
         f"{'fixed':>8}{'cond':>9}{'NAI':>11}{'xcheck cal':>12}{'xcheck test':>12}"
         f"{'vs truth':>10}   paper (cond, NAI, cal, test)"]
    for ch in study.choices:
        cal = ch.calibration
        paper = PAPER_TABLE2.get(ch.fixed)
        ptxt = "" if paper is None else ", ".join("-" if v is None else f"{v:g}" for v in paper)
        test = ch.crosscheck_test.rms_mm if ch.crosscheck_test else float("nan")
        L.append(f"{'+'.join(ch.fixed):>8}{cal.condition_number:>9.2f}"
                 f"{cal.noise_amplification_index:>11.2e}{ch.crosscheck_calibration.rms_mm:>12.4f}"
                 f"{test:>12.4f}{ch.crosscheck_true.rms_mm:>10.4f}   {ptxt}")
    return "\n".join(L)
