"""The paper's procedure for choosing the scale length of a plane calibration (seed paper
section 5.1, Table 2), in simulation: an open-loop calibration from 3-D points says which
candidate length is known best; plane calibrations with it fixed are cross-checked with the
mixed parameter set (``planecal.identification.crosscheck``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.core.problem import PlaneProblem, PointProblem
from planecal.data.pointsim import simulate_points, workspace_poses
from planecal.data.simulate import simulate
from planecal.identification.crosscheck import CrossCheck, crosscheck, mixed_model
from planecal.identification.identify import Calibration, identify
from planecal.identification.points import PointCalibration, identify_points
from planecal.studies.experiment import split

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


def scale_length_study(setup, rng: np.random.Generator, *, points: int = 60,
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
