"""Issue 21: a calibration that knows when it is wrong.

The prior-data conflict statistic and the touches' weight (identification.conflict), the
misfit against the touch repeatability and its split (identification.trust), the frame-free
predicted error (identification.uncertainty), refusals judged on the fitted result
(identification.plausibility), and the wrong-separation and wide-range PUMA cases.
"""

import itertools
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.special import chdtri

from planecal.cli import main
from planecal.data.io import load_model, read_touches
from planecal.identification import conflict as cf
from planecal.identification.conflict import prior_conflict, weigh_touches
from planecal.identification.pipeline import calibrate
from planecal.identification.plausibility import ImplausibleError
from planecal.identification.stages import CalibrationOptions
from planecal.identification.trust import (
    GROSS_UNMODELLED_MM,
    PAIR_BLOCK,
    near_pairs,
    noise_check,
    outside_span,
    touched_span,
    unmodelled_split,
)
from planecal.identification.uncertainty import frame_free_rows


@pytest.fixture(scope="module")
def ur5_run(tmp_path_factory):
    """A simulated UR5 (errors of the tolerance prior's size, white noise): no conflict."""
    d = tmp_path_factory.mktemp("ur5")
    assert main(["simulate", "--robot", "ur5", "--plane", "floor: z = -100", "--plane",
                 "wall: x = 450", "--random", "40", "--seed", "5", "--out",
                 str(d / "t.csv"), "--true-out", str(d / "true.yaml"), "--quiet"]) == 0
    touches = read_touches(d / "t.csv", 6)
    from planecal.robot.load import load_description
    return calibrate(load_description("ur5"), touches, CalibrationOptions(guard=False))


def test_white_noise_simulation_has_no_conflict(ur5_run):
    run = ur5_run
    assert run.weighting is not None and run.weighting.factor == 1.0
    assert run.weighting.before is not None and not run.weighting.before.fires
    assert run.decision == "calibrated" and run.verdict == "ok"
    assert run.chi2_note is not None and "by construction" in run.chi2_note
    assert run.calibration.chi2_verdict.startswith("not a test")


def test_conflict_statistic_is_chi_square_under_the_model(ur5_run):
    """Corrections drawn from the prior predictive (covariance prior - posterior) give M with
    the mean of a chi-square with dof degrees of freedom."""
    cal = ur5_run.calibration
    names, p = cf._robot_prior(cal)
    ix = [cal.free.index(nm) for nm in names]
    post = cal.covariance[np.ix_(ix, ix)] / np.outer(p, p)
    A = np.eye(len(names)) - post
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    L = V * np.sqrt(np.clip(w, 0, None))
    rng = np.random.default_rng(0)
    stats, dofs = [], []
    for _ in range(300):
        q = L @ rng.standard_normal(len(names))
        corr = dict(cal.corrections)
        corr.update({nm: float(q[k] * p[k]) for k, nm in enumerate(names)})
        c = prior_conflict(replace(cal, corrections=corr))
        stats.append(c.statistic)
        dofs.append(c.dof)
    dof = dofs[0]
    assert dof > 0 and len(set(dofs)) == 1
    # mean of 300 chi-square(dof) draws: dof +- 3 sqrt(2 dof / 300)
    assert abs(np.mean(stats) - dof) < 3 * np.sqrt(2 * dof / 300)
    assert np.mean(np.array(stats) > chdtri(dof, cf.CONFLICT_LEVEL)) < 0.04


def test_weighting_finds_the_smallest_weight_on_the_safe_side(ur5_run):
    """A synthetic conflict with M(k) = M1 / k^3: the chosen k is within rtol above the root,
    and the returned fit is the one at that k."""
    cal = ur5_run.calibration
    base = prior_conflict(cal)
    m1 = 40.0 * base.dof

    def with_m(k):
        scale = np.sqrt(m1 / k**3 / max(base.statistic, 1e-12))
        corr = {nm: v * (scale if nm in dict.fromkeys(p.name for p in base.parameters)
                         else 1.0) for nm, v in cal.corrections.items()}
        return replace(cal, corrections=corr, settings={**cal.settings, "k": k})

    out, w = weigh_touches(with_m(1.0), with_m, rtol=0.1)
    root = 40.0 ** (1 / 3)
    assert w.resolved and w.before.fires
    assert root <= w.factor <= root * 1.1 + 1e-9
    assert out.settings["k"] == pytest.approx(w.factor)
    assert w.fits <= 6


def test_weighting_that_cannot_resolve_says_so(ur5_run):
    cal = ur5_run.calibration
    base = prior_conflict(cal)
    big = {nm: v * 1e3 if nm in {p.name for p in base.parameters} else v
           for nm, v in cal.corrections.items()}
    stuck = replace(cal, corrections=big)
    out, w = weigh_touches(stuck, lambda k: stuck)
    assert not w.resolved and w.factor == cf.TEMPER_MAX


def test_noise_check_and_gross_misfit(ur5_run):
    cal = ur5_run.calibration
    nc = noise_check(cal, given_sigma=None, estimated_sigma=0.5, probe_repeatability=0.05)
    assert nc.estimated and nc.unmodelled_mm == pytest.approx(np.sqrt(0.5**2 - 0.05**2))
    assert not nc.gross
    # most touches far off (a misfit they share) is gross; the robust misfit sees it too
    wide = replace(cal, residuals_after=cal.residuals_after * 10.0)
    gross = noise_check(wide, given_sigma=None, estimated_sigma=2.5, probe_repeatability=0.25)
    assert gross.gross and gross.unmodelled_mm > GROSS_UNMODELLED_MM
    assert gross.robust_misfit_mm > 1.0 and "likely causes" in gross.text()
    # one touch far off moves the RMS, not the robust misfit: an outlier, not gross
    one = cal.residuals_after.copy()
    one[0] = 40.0
    spike = noise_check(replace(cal, residuals_after=one), given_sigma=None,
                        estimated_sigma=None, probe_repeatability=0.05)
    assert spike.misfit_mm > 2.0 and not spike.gross
    given = noise_check(cal, given_sigma=0.6, estimated_sigma=None, probe_repeatability=0.05)
    assert not given.estimated and given.reference_mm == 0.6


def test_unmodelled_split_separates_smooth_from_rough():
    """A residual that is a smooth function of the readings plus white scatter: the split
    finds the smooth share (the robot's) near its true fraction."""
    rng = np.random.default_rng(1)
    theta = np.radians(rng.uniform(-60, 60, size=(1500, 3)))
    smooth = 0.3 * np.sin(2 * theta[:, 0]) * np.cos(theta[:, 1])
    rough = 0.3 * rng.standard_normal(1500) * np.std(smooth) / 0.3
    r = smooth + rough
    s = unmodelled_split(float(np.sqrt(np.mean(r**2))), r, theta,
                         np.zeros(1500, dtype=np.intp))
    assert s.correlation is not None and 0.3 < s.correlation < 0.7
    assert s.robot_mm**2 + s.surface_mm**2 == pytest.approx(np.mean(r**2))
    white = rng.standard_normal(1500)
    w = unmodelled_split(1.0, white, theta, np.zeros(1500, dtype=np.intp))
    assert w.correlation is not None and w.correlation < 0.1
    few = unmodelled_split(1.0, white[:3], theta[:3], np.zeros(3, dtype=np.intp))
    assert few.correlation is None and few.robot_mm == 1.0  # the conservative side


def test_frame_free_projection_removes_frame_and_marker():
    rng = np.random.default_rng(2)
    M = 50
    pts = rng.normal(size=(M, 3)) * 300
    rot = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(M)])
    omega = np.array([0.01, -0.02, 0.005])
    rigid = np.cross(omega, pts) + np.array([1.0, 2.0, -0.5])
    marker = np.einsum("mij,j->mi", rot, [3.0, -1.0, 2.0])
    other = rng.normal(size=(M, 3))
    J = np.stack([rigid, marker, other], axis=2)  # (M, 3, 3)
    A = frame_free_rows(pts, rot, J).reshape(M, 3, 3)
    assert np.abs(A[:, :, 0]).max() < 1e-9 and np.abs(A[:, :, 1]).max() < 1e-9
    assert np.linalg.norm(A[:, :, 2]) > 0.8 * np.linalg.norm(other)


def test_touched_span_and_points_outside():
    theta = np.radians([[0, 10], [20, -5], [5, 0]])
    span = touched_span(theta, ("S", "L"))
    assert span == {"joints": ["S", "L"], "min_deg": [0.0, -5.0], "max_deg": [20.0, 10.0]}
    count, joints = outside_span(np.radians([[1, 1], [25, 1], [1, -9]]), span)
    assert count == 2 and joints == ["S", "L"]


def test_result_json_has_the_trust_keys(ur5_run, tmp_path):
    from planecal.output.report import run_result_dict
    rec = run_result_dict(ur5_run)
    assert rec["decision"]["decision"] == "calibrated" and rec["decision"]["reason"]
    t = rec["trust"]
    assert t["verdict"] == "ok" and t["chi2_by_construction"] is True
    assert {"plane_sigma_mm", "estimated", "probe_repeatability_mm", "unmodelled_mm"} <= set(
        t["noise"])
    assert t["prior_conflict"] and {"name", "entry", "z", "r", "flagged"} <= set(
        t["prior_conflict"][0])
    ff = rec["predicted_tip_std_mm"]["frame_free"]
    assert 0 < ff["mean"] <= ff["max"]
    assert set(rec["predicted_tip_std_mm"]["parts"]) == {"noise", "unmodelled", "prior"}
    assert len(rec["touched_span"]["min_deg"]) == 6
    json.dumps(rec)  # serialisable


# --- the wrong separation of two parallel planes (issue 21) -------------------------------
@pytest.fixture(scope="module")
def step_touches(tmp_path_factory):
    """A UR5 touching a floor and a raised step 130 mm above it (parallel planes)."""
    d = tmp_path_factory.mktemp("step")
    assert main(["simulate", "--robot", "ur5", "--plane", "floor: z = -100", "--plane",
                 "step: z = 30", "--random", "40", "--seed", "3", "--out", str(d / "t.csv"),
                 "--quiet"]) == 0
    return d / "t.csv"


@pytest.mark.parametrize("given", [150, 136])
def test_wrong_separation_is_refused_naming_it(step_touches, tmp_path, capsys, given):
    out = tmp_path / "r.json"
    rc = main(["calibrate", "--robot", "ur5", "--data", str(step_touches), "--reference-plane",
               "floor", "--parallel", "step", "--separation", f"step={given}", "--out",
               str(out), "--export", str(tmp_path / "cal.yaml")])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert f"the separation step={given} mm contradicts the touches" in err
    assert "they put it at 130" in err
    assert not out.exists() and not (tmp_path / "cal.yaml").exists()


def test_right_separation_calibrates(step_touches, tmp_path):
    out = tmp_path / "r.json"
    assert main(["calibrate", "--robot", "ur5", "--data", str(step_touches),
                 "--reference-plane", "floor", "--parallel", "step", "--separation",
                 "step=130", "--out", str(out), "--quiet"]) == 0
    rec = json.loads(out.read_text())
    assert rec["decision"]["decision"] == "calibrated"
    assert not rec["trust"]["noise"]["gross"]


# --- the paper's PUMA over wide joint ranges (issue 21, item 5) ---------------------------
def test_table3_puma_over_wide_ranges_calibrates_with_ilm(tmp_path):
    """Seed Table 1 + Table 3 errors, touched over wide joint ranges: the nominal tips lie
    far off the plane (more than the old pre-fit limit allowed), yet ILM (0.5 mrad joint
    noise, no prior) recovers the true robot within 4 sigma, chi-square in its region."""
    t, true = tmp_path / "t.csv", tmp_path / "true.yaml"
    assert main(["simulate", "--robot", "puma560", "--errors", "table3", "--grid", "0x0",
                 "--random", "200", "--region-mm=-700,700,-600,600", "--tilt-max-deg", "70",
                 "--plane-noise-mm", "0.25", "--joint-noise-mrad", "0.5", "--seed", "1",
                 "--out", str(t), "--true-out", str(true), "--quiet"]) == 0
    touches = read_touches(t, 6)
    assert np.ptp(np.degrees(touches.theta), axis=0).max() > 300  # wide ranges
    out = tmp_path / "r.json"
    assert main(["calibrate", "--robot", "puma560", "--data", str(t), "--fix", "a2",
                 "--method", "ilm", "--prior-std", "inf", "--joint-noise-mrad", "0.5",
                 "--plane-noise-mm", "0.25", "--no-guard", "--out", str(out),
                 "--quiet"]) == 0
    rec = json.loads(out.read_text())
    truth = load_model(true)
    worst = 0.0
    for nm, v in rec["parameters"].items():
        tv = truth.value(nm)
        tv = tv if nm[0] in "ad" and not nm.startswith("alpha") else np.degrees(tv)
        worst = max(worst, abs(v - tv) / rec["std"][nm])
    assert worst < 4.0
    lo, hi = rec["chi2_region_99"]
    assert lo <= rec["chi2"] <= hi


def test_unrecoverable_data_is_still_refused_with_the_nominal_hint(tmp_path):
    """A wrong 90 deg joint offset: the fit cannot recover it, and the refusal gives the
    nominal misfit as the likely cause."""
    from planecal.robot.load import load_description
    desc = load_description("ur5")
    t = tmp_path / "t.csv"
    assert main(["simulate", "--robot", "ur5", "--plane", "floor: z = -100", "--random",
                 "40", "--seed", "4", "--out", str(t), "--quiet"]) == 0
    offsets = desc.offsets.copy()
    offsets[2] += np.pi / 2
    with pytest.raises(ImplausibleError, match="does not describe these touches"):
        calibrate(replace(desc, offsets=offsets), read_touches(t, 6),
                  CalibrationOptions(guard=False))


def test_errors_beyond_the_old_prefit_limit_are_recovered():
    """Twice the seed's Table 3 errors over a wide region: the nominal tips lie 36 mm RMS off
    the plane, beyond what the pre-fit check used to refuse (2% of the links, 24.4 mm), yet
    NLS recovers the true robot within 4 sigma with its chi-square in region (issue 21.5)."""
    from planecal.core.problem import PlaneProblem, Touches
    from planecal.data.simulate import TouchPlan, simulate, table3_errors
    from planecal.identification.plausibility import nominal_misfit_hint

    nominal = load_model("puma560")
    corr = {k: 2 * v for k, v in table3_errors().items() if k not in nominal.defined_names()}
    true = nominal.with_corrections(corr)
    plan = TouchPlan(grid=(0, 0), random=150, region_mm=(-700, 700, -600, 600),
                     tilt_max_deg=70, plane_noise_mm=(0.25, 0.25, 0.25), joint_noise_rad=1e-4)
    t = Touches(theta=simulate(true, plan, np.random.default_rng(1)).theta_read)
    assert nominal_misfit_hint(PlaneProblem(model=nominal, theta=t.theta), t) is not None
    run = calibrate(nominal, t, CalibrationOptions(method="nls", fixed=("a2",),
                                                   plane_sigma=0.25, guard=False))
    cal = run.calibration
    assert run.decision == "calibrated"
    assert max(abs(cal.values[n] - true.value(n)) / cal.std[n] for n in cal.free) < 4
    lo, hi = cal.chi2_region
    assert lo <= cal.chi2 <= hi


def test_sample_index_is_plane_stratified():
    from planecal.identification.stages import sample_index
    planes = np.array([0] * 900 + [1] * 100, dtype=np.intp)
    rows = sample_index(planes, 200, np.random.default_rng(0))
    assert np.all(np.diff(rows) > 0) and rows.size == 200
    assert np.sum(planes[rows] == 1) == 20
    assert np.array_equal(sample_index(planes, 5000, np.random.default_rng(0)),
                          np.arange(1000))


def test_large_data_statistics_run_on_a_sample(ur5_run):
    """Above ``sample`` touches the noise estimate, the conflict weighting and the guard run
    on a stratified sample; the fit uses every touch. White noise: no weighting either way,
    and the same calibration within a fraction of its std."""
    touches = ur5_run.touches
    from planecal.robot.load import load_description
    desc = load_description("ur5")
    small = calibrate(desc, touches, CalibrationOptions(sample=50))
    assert small.calibration.poses == touches.count
    assert "sample of 50 of the 80 touches" in " ".join(small.notes)
    assert small.weighting is not None and small.weighting.factor == 1.0
    full = ur5_run.calibration
    c = small.calibration
    assert max(abs(c.values[n] - full.values[n]) / full.std[n] for n in full.free) < 0.5


def test_touches_repeated_with_their_errors_count_once(ur5_run):
    """80 touches, each repeated 10 times with the same error (readings jittered by 0.02 mm):
    the conflict test sees that 800 touches carry the information of about 80, and the
    weighting brings their effective number near it."""
    from planecal.core.problem import Touches
    from planecal.robot.load import load_description

    t = ur5_run.touches
    rng = np.random.default_rng(0)
    th = np.vstack([t.theta + rng.normal(0, 2e-5, t.theta.shape) for _ in range(10)])
    tiled = Touches(theta=th, plane=tuple(t.plane) * 10)
    run = calibrate(load_description("ur5"), tiled, CalibrationOptions(guard=False))
    w = run.weighting
    assert w is not None and w.before is not None and w.before.fires
    assert 40 <= tiled.count / w.factor**2 <= 200


def test_near_pairs_are_every_pair_within_the_radius_once():
    """The split's neighbour pairs: the same set as a k-d tree's and as every pair checked
    one by one, each pair once (i < j), sorted; duplicates, ties along the sweep coordinate,
    and one or no rows included."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(300, 6)) * 15.0
    x[10] = x[20]  # a duplicate row
    x[30:40, 0] = x[30, 0]  # ties in the sweep coordinate
    want = [(i, j) for i, j in itertools.combinations(range(len(x)), 2)
            if math.dist(x[i], x[j]) <= 20.0]
    got = near_pairs(x, 20.0)
    assert got.dtype == np.intp and got.shape == (len(want), 2)
    assert [tuple(p) for p in got] == want and (10, 20) in want
    big = rng.normal(size=(5 * PAIR_BLOCK + 7, 6)) * 40.0
    tree = cKDTree(big).query_pairs(20.0, output_type="ndarray")
    assert {tuple(p) for p in near_pairs(big, 20.0)} == {tuple(p) for p in tree}
    assert near_pairs(x[:1], 20.0).shape == near_pairs(x[:0], 20.0).shape == (0, 2)
