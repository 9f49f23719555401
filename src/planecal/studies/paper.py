"""The seed paper reproduced in simulation: every number a simulation can be held against.

``reproduce(rng, quick=False)`` runs the paper's simulated PUMA 560 experiment
(``experiment.paper_setup``: true robot = Table 1 + Table 3, 8 x 12 grid + 24 random touches,
sigma_plane 0.25 mm, sigma_theta 0.1 mrad, a2 fixed) several times with independent seeds and
collects, next to the published value, each run's value of

- section 5.2: NLS RMS plane distance on the 100 calibration and 20 test touches, condition
  number and noise amplification index; the NLS and ILM chi-square on all 120 touches;
- section 5.3: the best and worst ILM error directions (fraction of the prior std left);
- section 5.1 and Table 2: the open-loop calibration and the scale-length study
  (``scalestudy.scale_length_study``), and the ILM cross-check with the mixed parameter set;
- Tables 3 and 4: the identified errors and the std of the parameter errors;
- Figure 1 (``line2d``), the 3-D baseline comparison (``baselines.compare_methods``) and
  Figure 3 (``poses.pose_study``, when that module is present).

Run ``k`` uses only ``numpy.random.default_rng(run_seeds[k])``, in this order:
``run_experiment``, ``calibrate_simulation`` on all 120 touches, ``scale_length_study``,
``line_example``. The report (``render``, ``summary``, ``write_report``: a pure function of
the result to ``index.md`` and PNGs) is in ``planecal.output.paper_report``.

A planecal value "differs" from the paper when the published value lies more than
``SPREAD_FACTOR`` run-to-run standard deviations from planecal's mean: the paper reports one
real data set, so it is compared with the distribution of single runs, not with their mean.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.core.problem import Touches, std_display, to_display
from planecal.data.io import load_model
from planecal.data.simulate import TABLE3_ERRORS_DISPLAY, TouchPlan
from planecal.design.poses import pose_study
from planecal.identification.crosscheck import crosscheck, mixed_model
from planecal.identification.pipeline import CalibrationRun
from planecal.studies.baselines import compare_methods
from planecal.studies.experiment import (
    PAPER,
    TABLE4,
    ExperimentSetup,
    calibrate_simulation,
    paper_setup,
    run_experiment,
)
from planecal.studies.handover import pipeline_run, tracker_points
from planecal.studies.line2d import LineResult, LineSetup, line_example
from planecal.studies.scalestudy import PAPER_OPEN_LOOP, scale_length_study

if TYPE_CHECKING:  # annotations only: design.poses is imported where it is used
    from planecal.design.poses import PoseStudy

FloatArray = npt.NDArray[np.float64]

SPREAD_FACTOR = 2.0
RUNS = {False: 10, True: 2}  # runs of the main experiment: full, quick

# seed Table 1 as printed (mm, deg); "0" marks a defined zero, "0.0" a value
PAPER_TABLE1: tuple[tuple[str, ...], ...] = (
    ("0", "740.0", "0", "90.0", "0"), ("0.0", "0", "0.0", "-90.0", "0"),
    ("0.0", "0", "431.8", "0.0", "0.0"), ("0.0", "149.09", "-20.32", "90.0", "0"),
    ("0.0", "433.07", "0.0", "-90.0", "0"), ("0.0", "0.0", "0.0", "90.0", "0"),
    ("0.0", "175.25", "-12.0", "0", "0"),
)
KINDS = ("gamma", "d", "a", "alpha", "beta")

# seed Table 2: fixed -> (condition number, NAI, cross-check RMS calibration, test) mm
PAPER_TABLE2 = {("d4",): (58.35, 7.06e-4, 0.865, 0.799), ("a2",): (74.89, 4.24e-4, 0.746, 0.780),
                ("a2", "d4"): (54.32, 7.72e-4, 0.269, 0.325)}
PAPER_ILM_CROSSCHECK_MM = 0.5303
PAPER_DIRECTIONS_PCT = (0.77, 69.63)
BASELINE_METHODS = ("paper", "plane_equation", "plane_normals")
BASELINE_METRICS = (  # key, label, unit scale (to display), format
    ("own_rms", "RMS distance from its own plane, mm", 1.0, ".3f"),
    ("true_tips_rms", "RMS distance of the true tips from the calibrated plane, mm", 1.0, ".3f"),
    ("normal_error", "plane normal error, deg", np.degrees(1.0), ".3f"),
    ("offset_error", "plane offset error, mm", 1.0, "+.3f"),
    ("true_tips_rms_encoder", "same RMS in the joint-1-zero frame, mm", 1.0, ".3f"),
    ("normal_error_encoder", "normal error in the joint-1-zero frame, deg", np.degrees(1.0), ".3f"),
    ("crosscheck_rms", "cross-check RMS vs true model, calibration touches, mm", 1.0, ".3f"),
    ("crosscheck_rms_test", "cross-check RMS vs true model, test touches, mm", 1.0, ".3f"),
    ("rms_length_error", "RMS error of the internal lengths, mm", 1.0, ".3f"),
    ("rms_angle_error", "RMS error of the internal angles, mrad", 1e3, ".3f"),
)


@dataclass(frozen=True)
class Quantity:
    """One published number and planecal's value in each run.

    ``runs`` (k,) in the display unit of ``label``; ``paper`` None when the paper gives none;
    ``reason``: one sentence on why planecal and the paper differ (shown when ``differs``).
    """

    key: str
    label: str
    paper: float | None
    runs: FloatArray
    fmt: str = ".4f"
    reason: str = ""

    @property
    def mean(self) -> float:
        return float(np.mean(self.runs))

    @property
    def spread(self) -> float:
        """Run-to-run standard deviation (ddof 1; 0 for one run)."""
        return float(np.std(self.runs, ddof=1)) if self.runs.size > 1 else 0.0

    @property
    def differs(self) -> bool:
        if self.paper is None:
            return False
        return abs(self.paper - self.mean) > SPREAD_FACTOR * self.spread

    def text(self) -> str:
        """'mean ± spread' in the quantity's format."""
        return f"{self.mean:{self.fmt}} ± {self.spread:{self.fmt.lstrip('+')}}"


@dataclass(frozen=True)
class Table1Row:
    """Seed Table 1 row j as printed, planecal's built-in values (display units), statuses."""

    row: int
    paper: tuple[str, ...]
    planecal: tuple[float, ...]
    defined: tuple[bool, ...]

    @property
    def matches(self) -> bool:
        for p, v, d in zip(self.paper, self.planecal, self.defined, strict=True):
            if (p == "0") != d or abs(float(p) - v) > 5e-3:
                return False
        return True


@dataclass(frozen=True)
class ParameterRow:
    """Tables 3 and 4: one free parameter; arrays (k,) over runs, display units.

    Table 3: ``paper`` = (error,), ``nls``/``ilm`` = identified error (estimate - nominal),
    ``nls_std``/``ilm_std`` = the std each calibration reports. Table 4: ``paper`` = (NLS,
    ILM) std, ``nls``/``ilm`` = reported std, ``nls_std``/``ilm_std`` = (1,) the empirical std
    of the error (estimate - true) over the runs.
    """

    name: str
    paper: tuple[float, ...]
    nls: FloatArray
    ilm: FloatArray
    nls_std: FloatArray
    ilm_std: FloatArray


@dataclass(frozen=True)
class Reproduction:
    """Result of ``reproduce``: every number of the report (display units: mm, deg, mrad, %).

    ``quantities``: key -> Quantity (sections 5.1-5.3, Table 2, Figure 1, Figure 3);
    ``baselines``: method -> metric key -> Quantity (no paper values); ``line``: the Figure 1
    example of run 0; ``poses``: ``poses.PoseStudy`` or None when that module is absent.
    """

    quick: bool
    run_seeds: tuple[int, ...]
    pose_seed: int
    setup: ExperimentSetup
    table1: tuple[Table1Row, ...]
    table3: tuple[ParameterRow, ...]
    table4: tuple[ParameterRow, ...]
    quantities: dict[str, Quantity]
    baselines: dict[str, dict[str, Quantity]]
    line: LineResult
    poses: PoseStudy | None
    recommended: tuple[str, ...]  # the scale length the open-loop std recommends, per run
    notes: dict[str, str] = field(default_factory=dict)
    example: CalibrationRun | None = None  # run 0's NLS through planecal calibrate's pipeline
    example_points: Touches | None = None  # a simulated laser tracker on run 0's true robot

    @property
    def runs(self) -> int:
        return len(self.run_seeds)


# why planecal differs from the paper, by quantity key (used only where it differs)
REASONS = {
    "rms_cal": "The paper's data are real (wrist backlash, probe and plane imperfections); ours "
               "carry exactly 0.25 mm plane and 0.1 mrad joint noise.",
    "rms_test": "Besides real versus simulated noise, the test RMS of 20 touches has a heavy "
                "tail: one test pose outside the wrist configurations of the calibration can "
                "miss by millimetres (largest single miss per run in the per-run table).",
    "cond": "The conditioning depends on the touched region, the grid spacing and the probe "
            "tilts, none of which the paper gives (we touch +-600 x +-500 mm with tilts up to "
            "60 deg).",
    "nai": "As for the condition number: the region, grid and tilts are not in the paper.",
    "nls_chi2": "Real data with wrist backlash and an imperfect plane; in simulation the noise "
                "is exactly the assumed one, so the chi-square sits at its expectation.",
    "ilm_chi2": "Real data with wrist backlash and an imperfect plane; in simulation the noise "
                "is exactly the assumed one, so the chi-square sits at its expectation.",
    "dir_best": "The best direction (a length combination, named in Section 5.3) is observed "
                "through the touched region and tilts, which the paper does not give.",
    "dir_worst": "The worst direction is a wrist-angle combination (named in Section 5.3) that our "
                 "touches barely see; how much the paper's touches saw it depends on its probe "
                 "orientations, which the paper does not give.",
    "ilm_xcheck": "One real data set against simulated ones; the cross-check varies by a factor "
                  "of about 3 between our runs.",
    "ol_rms": "The Optotrak's noise and marker poses are not ours (0.1 mm per axis, 60 random "
              "workspace poses).",
    "ol_chi2": "The paper's chi-square comes from a sigma it chose (it calls the value 'a little "
               "bit low'); in simulation the assumed sigma is the simulated one, so the "
               "chi-square sits at 3P - N.",
    "std_a2": "The paper used sigma = 0.2 mm for this fit (twice ours, so twice the std), and "
              "its 60 measured poses, which it does not give, were probably less spread than "
              "our workspace sample.",
    "std_d4": "The paper used sigma = 0.2 mm for this fit (twice ours, so twice the std), and "
              "its 60 measured poses, which it does not give, were probably less spread than "
              "our workspace sample.",
    "table2": "The condition number and NAI depend on the touched region and tilts, which the "
              "paper does not give (its text also calls d4's condition number the larger while "
              "its table shows it smaller).",
    "table2x": "The cross-check measures how far the plane model's internal parameters are "
               "from the open-loop ones, which varies by a factor of 3 between our runs; the "
               "paper's values are one real data set, with backlash.",
    "grid": "Not reproduced; a possible reason, not tested here: our probe tilts are random "
            "for grid and random touches alike and carry much of the information, so a grid of "
            "positions gains little (the paper does not say how its probe was oriented).",
}


def _q(key: str, label: str, paper: float | None, runs, fmt: str = ".4f",
       reason_key: str | None = None) -> Quantity:
    return Quantity(key=key, label=label, paper=paper, runs=np.asarray(runs, dtype=float),
                    fmt=fmt, reason=REASONS.get(reason_key or key, ""))


def _table1(nominal: Model) -> tuple[Table1Row, ...]:
    defined = set(nominal.defined_names())
    rows = []
    for j, paper in enumerate(PAPER_TABLE1):
        names = [f"{k}{j}" for k in KINDS]
        rows.append(Table1Row(row=j, paper=paper,
                              planecal=tuple(to_display(nm, nominal.value(nm)) for nm in names),
                              defined=tuple(nm in defined for nm in names)))
    return tuple(rows)


def _one_run(setup: ExperimentSetup, seed: int) -> dict:
    """Everything of one run, from ``default_rng(seed)`` (module docstring for the order)."""
    rng = np.random.default_rng(seed)
    exp = run_experiment(setup, rng)
    sim = exp.simulation
    everything = np.arange(sim.count)
    all120, _ = calibrate_simulation(setup, sim, everything, everything[:0], rng)
    study = scale_length_study(setup, rng)
    line = line_example(LineSetup(), rng)
    cal, test = exp.calibration_index, exp.test_index
    comparison = compare_methods(setup.true, setup.nominal, sim.theta_read[cal],
                                 tip_true=sim.tip_true[cal], fixed=setup.fixed,
                                 plane_sigma=setup.plane_sigma,
                                 test_theta=sim.theta_read[test], triples="grid")
    ilm = all120["ilm"]
    ilm_xcheck = crosscheck(mixed_model(study.open_loop.model, ilm.model), ilm.model,
                            sim.theta_read)
    return {"exp": exp, "all120": all120, "study": study, "line": line,
            "comparison": comparison, "ilm_xcheck": ilm_xcheck.rms_mm}


def _section_quantities(out: list[dict]) -> dict[str, Quantity]:
    nls = [o["exp"].results["nls"] for o in out]
    a120 = [o["all120"] for o in out]
    P, N = nls[0].poses, len(nls[0].free)
    q = [
        _q("rms_cal", f"NLS RMS plane distance, {P} calibration touches, mm",
           PAPER["rms_calibration_mm"], [c.rms_after for c in nls]),
        _q("rms_test", "NLS RMS plane distance, 20 test touches, mm", PAPER["rms_test_mm"],
           [c.rms_test for c in nls]),
        _q("test_max", "largest single test-touch miss, mm", None,
           [np.max(np.abs(c.residuals_test)) for c in nls], ".3f"),
        _q("rms_expected", "expected: sigma sqrt((P - N) / P), mm", None,
           [0.25 * np.sqrt((P - N) / P)] * len(out)),
        _q("cond", "condition number (a2 fixed)", PAPER["condition_number"],
           [c.condition_number for c in nls], ".2f"),
        _q("nai", "noise amplification index (a2 fixed)", PAPER["noise_amplification_index"],
           [c.noise_amplification_index for c in nls], ".3e"),
        _q("nls_chi2", "NLS chi-square, all 120 touches (expected P - N = "
           f"{a120[0]['nls'].chi2_expected:.0f}; paper 97)", PAPER["nls_chi2"],
           [a["nls"].chi2 for a in a120], ".1f"),
        _q("ilm_chi2", "ILM chi-square, all 120 touches (expected P C = "
           f"{a120[0]['ilm'].chi2_expected:.0f}; paper 120)", PAPER["ilm_chi2"],
           [a["ilm"].chi2 for a in a120], ".1f"),
        _q("dir_best", "ILM best error direction: % of the prior std left",
           PAPER_DIRECTIONS_PCT[0], [100 * a["ilm"].error_directions[0].remaining
                                     for a in a120], ".2f"),
        _q("dir_worst", "ILM worst error direction: % of the prior std left",
           PAPER_DIRECTIONS_PCT[1], [100 * a["ilm"].error_directions[-1].remaining
                                     for a in a120], ".2f"),
        _q("ilm_xcheck", "ILM cross-check with the mixed parameter set, mm",
           PAPER_ILM_CROSSCHECK_MM, [o["ilm_xcheck"] for o in out]),
    ]
    ols = [o["study"].open_loop for o in out]
    q += [
        _q("ol_rms", f"open-loop RMS error, {ols[0].poses} points, mm", PAPER_OPEN_LOOP["rms_mm"],
           [c.rms_after for c in ols]),
        _q("ol_chi2", f"open-loop chi-square (expected 3P - N = {ols[0].chi2_expected:.0f}; "
           "paper 153)", PAPER_OPEN_LOOP["chi2"], [c.chi2 for c in ols], ".1f"),
        _q("std_a2", "open-loop std of a2, mm", PAPER_OPEN_LOOP["std_a2_mm"],
           [o["study"].candidate_std["a2"] for o in out]),
        _q("std_d4", "open-loop std of d4, mm", PAPER_OPEN_LOOP["std_d4_mm"],
           [o["study"].candidate_std["d4"] for o in out]),
    ]
    for fixed, paper in PAPER_TABLE2.items():
        tag = "+".join(fixed)
        ch = [next(c for c in o["study"].choices if c.fixed == fixed) for o in out]
        q += [
            _q(f"t2.{tag}.cond", f"{tag} fixed: condition number", paper[0],
               [c.calibration.condition_number for c in ch], ".2f", "table2"),
            _q(f"t2.{tag}.nai", f"{tag} fixed: noise amplification index", paper[1],
               [c.calibration.noise_amplification_index for c in ch], ".3e", "table2"),
            _q(f"t2.{tag}.xcal", f"{tag} fixed: cross-check RMS, calibration, mm", paper[2],
               [c.crosscheck_calibration.rms_mm for c in ch], ".3f", "table2x"),
            _q(f"t2.{tag}.xtest", f"{tag} fixed: cross-check RMS, test, mm", paper[3],
               [c.crosscheck_test.rms_mm for c in ch], ".3f", "table2x"),
            _q(f"t2.{tag}.truth", f"{tag} fixed: plane model vs true robot, inter-distance "
               "RMS, mm", None,
               [c.crosscheck_true.rms_mm for c in ch], ".3f"),
        ]
    lines = [o["line"] for o in out]
    q += [
        _q("f1.baseline_angle", "line equation: calibrated line vs real line, deg", None,
           [np.degrees(r.baseline_line_error[0]) for r in lines], ".3f"),
        _q("f1.paper_angle", "paper's method: calibrated line vs real line, deg", None,
           [np.degrees(r.paper_line_error[0]) for r in lines], ".4f"),
        _q("f1.baseline_offset", "line equation: offset of the calibrated line, mm", None,
           [r.baseline_line_error[1] for r in lines], "+.3f"),
        _q("f1.paper_offset", "paper's method: offset of the calibrated line, mm", None,
           [r.paper_line_error[1] for r in lines], "+.3f"),
        _q("f1.baseline_own", "line equation: RMS deviation from its own line, mm", None,
           [r.extra["rms"]["baseline_from_own"] for r in lines], ".4f"),
        _q("f1.baseline_real", "line equation: RMS deviation from the real line, mm", None,
           [r.extra["rms"]["baseline_from_real"] for r in lines], ".3f"),
        _q("f1.paper_own", "paper's method: RMS deviation from its own line, mm", None,
           [r.extra["rms"]["paper_from_own"] for r in lines], ".4f"),
        _q("f1.paper_real", "paper's method: RMS deviation from the real line, mm", None,
           [r.extra["rms"]["paper_from_real"] for r in lines], ".4f"),
        _q("f1.baseline_angle_encoder", "line equation vs real line in the joint-1-zero "
           "frame, deg", None, [np.degrees(r.extra["line_error_encoder_frame"]["baseline"][0])
                                for r in lines], ".4f"),
    ]
    return {x.key: x for x in q}


def _baselines(out: list[dict]) -> tuple[dict[str, dict[str, Quantity]], Quantity]:
    res: dict[str, dict[str, Quantity]] = {}
    for meth in BASELINE_METHODS:
        rows = [o["comparison"].row(meth) for o in out]
        res[meth] = {key: _q(f"bl.{meth}.{key}", label, None,
                             [scale * getattr(r, key) for r in rows], fmt)
                     for key, label, scale, fmt in BASELINE_METRICS}
    # plane equation vs paper's method: internal estimates in units of the NLS std
    ratio = []
    for o in out:
        cmp, nls = o["comparison"], o["exp"].results["nls"]
        pe, pp = cmp.row("plane_equation").parameter_errors, cmp.row("paper").parameter_errors
        ratio.append(max(abs(pe[nm] - pp[nm]) / nls.std[nm] for nm in cmp.internal))
    return res, _q("bl.equation_vs_paper", "max |plane-equation - paper's| internal estimate "
                   "/ its NLS std", None, ratio, ".3f")


def _tables34(setup: ExperimentSetup, out: list[dict]) -> tuple[tuple, tuple]:
    nom, true = setup.nominal, setup.true
    nls = [o["exp"].results["nls"] for o in out]
    ilm = [o["exp"].results["ilm"] for o in out]
    free = nls[0].free
    t3 = tuple(ParameterRow(
        name=nm, paper=(TABLE3_ERRORS_DISPLAY.get(nm, 0.0),),
        nls=np.array([to_display(nm, c.values[nm] - nom.value(nm)) for c in nls]),
        ilm=np.array([to_display(nm, c.values[nm] - nom.value(nm)) for c in ilm]),
        nls_std=np.array([to_display(nm, c.std[nm]) for c in nls]),
        ilm_std=np.array([to_display(nm, c.std[nm]) for c in ilm])) for nm in free)
    def empirical(cals, nm: str) -> FloatArray:
        err = np.array([c.values[nm] - true.value(nm) for c in cals])
        return np.array([std_display(nm, float(np.std(err, ddof=1)) if err.size > 1
                                     else float("nan"))])

    t4 = [ParameterRow(name=nm, paper=TABLE4.get(nm, (float("nan"), float("nan"))),
                       nls=np.array([std_display(nm, c.std[nm]) for c in nls]),
                       ilm=np.array([std_display(nm, c.std[nm]) for c in ilm]),
                       nls_std=empirical(nls, nm), ilm_std=empirical(ilm, nm)) for nm in free]
    return t3, tuple(t4)


def _pose_study(nominal: Model, seed: int, quick: bool) -> PoseStudy:
    """Figure 3 from ``poses.pose_study`` at the nominal robot."""
    rng = np.random.default_rng(seed)
    if quick:
        return pose_study(nominal, TouchPlan(), rng, candidates=1000, sizes=range(50, 301, 25),
                          draws=30, grids=((8, 12), (12, 16)), grid_draws=2)
    return pose_study(nominal, TouchPlan(), rng)


def _pose_quantities(study: PoseStudy) -> dict[str, Quantity]:
    med = np.median(study.nai, axis=1)

    def at(m: int) -> float:
        return float(med[int(np.argmin(np.abs(study.sizes - m)))])

    q = [_q(f"f3.median{m}", f"median NAI of random subsets of {m}", None, [at(m)], ".3e")
         for m in (50, 100, 120, 150, 300)]
    q += [_q("f3.gain_50_150", "median NAI gain from 50 to 150 poses", None,
             [at(150) / at(50)], ".2f"),
          _q("f3.gain_150_300", "median NAI gain from 150 to 300 poses", None,
             [at(300) / at(150)], ".2f")]
    for g, shape in enumerate(study.grids):
        q.append(_q(f"f3.grid{shape[0]}x{shape[1]}", f"grid {shape[0]}x{shape[1]} / random "
                    "subsets of the same size (median NAI)", None,
                    [np.median(study.grid_nai[g]) / np.median(study.random_at_grid[g])], ".2f"))
    return {x.key: x for x in q}


def reproduce(rng: np.random.Generator, quick: bool = False, *,
              nominal: Model | None = None,
              progress: Callable[[int], object] | None = None) -> Reproduction:
    """Run the paper's simulated experiments (module docstring) and collect every number.

    ``quick``: 2 runs and a reduced pose study (a few seconds); else 10 runs and the full
    pose study (5000 candidates), well under a minute. ``nominal``: default the built-in
    PUMA 560 (seed Table 1).
    """
    nominal = load_model("puma560") if nominal is None else nominal
    setup = paper_setup(nominal)
    seeds = tuple(int(s) for s in rng.integers(0, 2**32, size=RUNS[quick]))
    pose_seed = int(rng.integers(0, 2**32))
    out = []
    for s in seeds:  # progress(1) after each run and after the pose study
        out.append(_one_run(setup, s))
        if progress:
            progress(1)
    quantities = _section_quantities(out)
    baselines, ratio = _baselines(out)
    quantities[ratio.key] = ratio
    t3, t4 = _tables34(setup, out)
    poses = _pose_study(nominal, pose_seed, quick)
    if progress:
        progress(1)
    if poses is not None:
        quantities.update(_pose_quantities(poses))
    tracker_seed = int(rng.integers(0, 2**32))
    example = pipeline_run(out[0]["exp"])
    example_points = tracker_points(out[0]["exp"], np.random.default_rng(tracker_seed))
    ilm0 = out[0]["all120"]["ilm"]
    notes = {"dir_best": _direction_text(ilm0.error_directions[0]),
             "dir_worst": _direction_text(ilm0.error_directions[-1])}
    return Reproduction(
        quick=quick, run_seeds=seeds, pose_seed=pose_seed, setup=setup,
        table1=_table1(nominal), table3=t3, table4=t4, quantities=quantities,
        baselines=baselines, line=out[0]["line"], poses=poses,
        recommended=tuple(o["study"].recommended for o in out), notes=notes,
        example=example, example_points=example_points)


def _direction_text(direction) -> str:
    return ", ".join(f"{w:+.2f} {nm}" for nm, w in zip(direction.parameters, direction.weights,
                                                       strict=True))
