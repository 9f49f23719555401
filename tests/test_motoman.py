"""Real data: plane touches of a Yaskawa Motoman arm (shared/data/motoman, see its README).

Calibrated on the grid and spin sets of run 1; validated on run 2 and by leaving one plane
out. A user's clone has no ../shared: then these tests skip.
"""

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planecal.cli import main
from planecal.data.io import merge_touches, read_touch_files, read_touches
from planecal.errors import InputError
from planecal.identification.accuracy import accuracy
from planecal.identification.crossval import heldout_rms, validate
from planecal.identification.pipeline import calibrate
from planecal.identification.plausibility import ImplausibleError
from planecal.identification.stages import CalibrationOptions, fit_touches
from planecal.output.report import run_result_dict
from planecal.robot.export import to_description
from planecal.robot.load import load_description

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motoman"
pytestmark = pytest.mark.skipif(not DATA.is_dir(),
                                reason=f"real Motoman data not found at {DATA} (../shared is "
                                       "only present in the development checkout)")
PLANES = ("wall", "table_high", "table_low")


def _run(k: int):
    files = [DATA / f"{p}_{kind}_run{k}.csv" for p in PLANES for kind in ("grid", "spin")]
    return merge_touches([read_touches(f, 7) for f in files])


@pytest.fixture(scope="module")
def runs():
    return {"run1": _run(1), "run2": _run(2)}


@pytest.fixture(scope="module")
def desc():
    return load_description("motoman_right")


OPTS = CalibrationOptions(method="nls", auto_fix=True, reference="wall")  # the plain fit


def test_calibration_of_run1(desc, runs):
    fit = fit_touches(desc, runs["run1"], OPTS)
    cal = fit.calibration
    assert cal.converged
    assert fit.assembled.frozen_joints == (1,)  # the torso never moves
    assert "gamma1" in fit.problem.fixed
    assert "gamma7" in fit.auto_fixed  # the ball centre is on the T axis
    assert cal.rms_after < 0.5 * cal.rms_before
    assert set(cal.rms_per_plane) == {"reference", "table_high", "table_low"}


def test_heldout_not_worse_than_nominal(desc, runs):
    splits = validate(desc, {"run1": runs["run1"], "run2": runs["run2"]}, OPTS)
    names = {s.name for s in splits}
    assert {"run1 -> run2", "run1: leave out wall", "run1: leave out table_high",
            "run1: leave out table_low"} <= names
    for s in splits:
        assert s.error is None, (s.name, s.error)
        assert s.calibrated_rms <= s.nominal_rms, s.name


def test_heldout_rms_refits_only_the_planes(desc, runs):
    fit = fit_touches(desc, runs["run1"], OPTS)
    rms, per = heldout_rms(fit.calibration.model, runs["run2"].theta, runs["run2"].plane)
    assert set(per) == set(PLANES)
    assert rms == pytest.approx(np.sqrt(np.mean([v**2 for v in per.values()])), rel=0.2)


# --- issue 13: the default calibration against the laser tracker, and refusals ------------
LEICA = DATA / "leica"


def _leica(names):
    ts = [read_touches(LEICA / n, 7) for n in names]
    return np.vstack([t.theta for t in ts]), np.vstack([t.points for t in ts])


@pytest.fixture(scope="module")
def default_run(desc, runs):
    """The default calibration (no options but the data), as `planecal calibrate` runs it."""
    return calibrate(desc, runs["run1"], CalibrationOptions(auto_fix=True))


def test_default_is_map_and_beats_nominal_on_the_tracker(desc, default_run):
    run = default_run
    assert run.calibration.method == "map"
    assert not run.kept_nominal
    cal_desc = to_description(run.assembled.conversion, run.model, "standard_dh",
                              hayati="beta")
    grid = _leica([f"{p}_grid_run{k}_leica.csv" for p in ("table_high", "wall") for k in (1, 2)])
    cube = _leica(["cube_6x6x6_leica.csv"])
    for theta, pts in (grid, cube):
        nominal = accuracy(desc, theta, pts).rms_mm
        calibrated = accuracy(cal_desc, theta, pts).rms_mm
        assert calibrated < nominal, (calibrated, nominal)
    assert accuracy(cal_desc, *cube).rms_mm < 0.20  # nominal 0.246 mm (issue 13 target)
    tip = run.predicted_tip_std
    assert tip is not None and 0 < tip["mean"] <= tip["max"]


def test_wrong_theta_offset_is_refused(desc, runs):
    offsets = desc.offsets.copy()
    offsets[2] += np.pi / 2  # a theta_offset off by 90 deg (joint L)
    wrong = replace(desc, offsets=offsets)
    with pytest.raises(ImplausibleError, match="no plausible robot|does not describe"):
        calibrate(wrong, runs["run1"])


def test_two_planes_without_plane_column_are_refused(desc, runs):
    t = runs["run1"]
    keep = np.array([p in ("wall", "table_high") for p in t.plane])
    merged = replace(t.subset(keep), plane=None)
    with pytest.raises(ImplausibleError, match="several planes in one file without a 'plane'"):
        calibrate(desc, merged)


def test_wrong_separation_sign_is_refused(desc, runs):
    opts = CalibrationOptions(reference="table_high", parallel=("table_low",),
                              separations={"table_low": 138.0})
    with pytest.raises(InputError, match="the sign is wrong: give table_low=-138"):
        calibrate(desc, runs["run1"], opts)


def test_plain_nls_default_motoman_robot_is_refused(desc, runs):
    """The 4.6 mm robot of issue 13 (NLS + auto-fix): lengths move by centimetres."""
    with pytest.raises(ImplausibleError, match="a2 moved"):
        calibrate(desc, runs["run1"], CalibrationOptions(method="nls", auto_fix=True,
                                                         guard=False))


def test_cli_and_python_call_give_the_same_numbers(desc, runs, tmp_path):
    """`planecal calibrate` and `planecal.calibrate(...)` + `run_result_dict` agree."""
    files = [str(DATA / f"{p}_{kind}_run1.csv") for p in PLANES for kind in ("grid", "spin")]
    out = tmp_path / "r.json"
    assert main(["calibrate", "--robot", "motoman_right", "--data", ",".join(files),
                 "--auto-fix", "--out", str(out), "--quiet"]) == 0
    cli = json.loads(out.read_text())
    touches, _ = read_touch_files(files, 7)
    api = run_result_dict(calibrate(desc, touches, CalibrationOptions(auto_fix=True)))
    for key in ("parameters", "std", "rms_after_mm", "chi2", "predicted_tip_std_mm",
                "rms_per_plane_mm", "guard"):
        assert json.loads(json.dumps(api[key])) == cli[key], key


def test_outliers_remove_on_several_planes(desc, runs):
    """The multi-plane --outliers remove case (issue 12): subset() trims every array."""
    run = calibrate(desc, runs["run1"], CalibrationOptions(outliers="remove",
                                                           outlier_threshold=3.0))
    assert run.outliers is not None
    assert run.kept.sum() == runs["run1"].count - run.outliers.count
    assert run.calibration.poses == int(run.kept.sum())


def test_cli_refusals_exit_2_and_export_nothing(tmp_path, capsys):
    """Issue 13: a wrong offset, two planes without a plane column and a wrong separation
    sign each exit 2 with one line naming the cause, and write no export."""
    text = (Path(__file__).resolve().parents[1] / "src" / "planecal" / "robot" / "builtin"
            / "motoman_right.yaml").read_text()
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text(text.replace("{theta_offset: -90, d: 0, a: 614, alpha: 180}",
                                  "{theta_offset: 0, d: 0, a: 614, alpha: 180}"))
    files = [str(DATA / f"{p}_{kind}_run1.csv") for p in PLANES for kind in ("grid", "spin")]
    merged = tmp_path / "merged.csv"  # wall and table_high touches, no plane column
    rows = [ln for f in files[:4] for ln in Path(f).read_text().splitlines()[1:]]
    merged.write_text("pose,q1,q2,q3,q4,q5,q6,q7\n" + "\n".join(
        ",".join(r.split(",")[:1] + r.split(",")[2:]) for r in rows) + "\n")
    cases = {
        "wrong offset": (["--robot", str(wrong), "--data", ",".join(files)],
                         "no plausible robot|does not describe"),
        "no plane column": (["--robot", "motoman_right", "--data", str(merged)],
                            "without a 'plane' column"),
        "separation sign": (["--robot", "motoman_right", "--data", ",".join(files),
                             "--reference-plane", "table_high", "--parallel", "table_low",
                             "--separation", "table_low=138"], "the sign is wrong"),
    }
    for name, (argv, pattern) in cases.items():
        out = tmp_path / f"{name}.yaml"
        rc = main(["calibrate", *argv, "--export", str(out), "--quiet"])
        err = capsys.readouterr().err.strip()
        assert rc == 2, (name, err)
        assert len(err.splitlines()) == 1 and re.search(pattern, err), (name, err)
        assert not out.exists(), name


# --- issue 21: the default on thinner data, judged against the laser tracker --------------
def _leica_sets():
    vis = _leica([f"{p}_grid_run{k}_leica.csv" for p in ("table_high", "wall")
                  for k in (1, 2)])
    return vis, _leica(["cube_6x6x6_leica.csv"])


@pytest.mark.parametrize("left_out", PLANES)
def test_default_with_a_plane_left_out_is_no_worse_than_nominal(desc, runs, left_out):
    """Each plane left out (the table above: 1.155 / 1.513 mm against nominal 0.619 before the
    prior-data conflict weighting): the default is no worse than nominal on the visible
    tracker points and the cube, and its predicted frame-free error is within a factor of 2
    of the actual 3-D RMS. The tracker points are never read by the calibration."""
    t = runs["run1"]
    keep = np.flatnonzero(np.array([p != left_out for p in t.plane]))
    ref = "wall" if left_out != "wall" else None
    run = calibrate(desc, t.subset(keep), CalibrationOptions(auto_fix=True, reference=ref))
    if run.decision != "calibrated":  # a refusal is allowed, if it says why
        assert run.decision_reason
        return
    cal_desc = to_description(run.assembled.conversion, run.model, "general")
    vis, cube = _leica_sets()
    for theta, pts in (vis, cube):
        assert accuracy(cal_desc, theta, pts).rms_mm <= accuracy(desc, theta, pts).rms_mm
    actual = accuracy(cal_desc, *vis).rms_mm
    ratio = run.predicted_tip_std["frame_free"]["mean"] / actual
    assert 0.5 <= ratio <= 2.0, ratio


def test_full_data_default_is_weighted_and_at_least_as_good(desc, default_run):
    run = default_run
    w = run.weighting
    assert w is not None and w.before is not None and w.before.fires and w.resolved
    assert w.factor > 1 and w.after is not None and w.after.statistic <= w.after.dof
    cal_desc = to_description(run.assembled.conversion, run.model, "general")
    vis, cube = _leica_sets()
    assert accuracy(cal_desc, *vis).rms_mm <= 0.55
    assert accuracy(cal_desc, *cube).rms_mm <= 0.16
    assert run.chi2_note is not None  # chi-square is no test here, and is not shown as one
    assert run.calibration.chi2_verdict.startswith("not a test")
    noise = run.noise
    assert noise is not None and noise.estimated and not noise.gross
    assert noise.split is not None and noise.split.correlation is not None
    assert 0 < noise.split.robot_mm < noise.unmodelled_mm
    rec = run_result_dict(run)
    assert rec["decision"]["decision"] == "calibrated"
    assert rec["trust"]["weighting"]["effective_touches"] < run.touches.count


def test_ilm_with_documented_defaults_uses_the_tolerance_prior(desc, runs):
    """--method ilm --plane-noise-mm 0.48 on a description: the tolerance prior (not 2 mm /
    2 mrad, which gave 1.66 mm on the tracker) and the same conflict weighting."""
    run = calibrate(desc, runs["run1"], CalibrationOptions(method="ilm", plane_sigma=0.48,
                                                           auto_fix=True))
    assert run.calibration.method == "ilm" and run.decision == "calibrated"
    prior = run.calibration.settings["prior_std"]
    assert prior["a3"] == pytest.approx(0.1)  # the machined-length tolerance, mm
    cal_desc = to_description(run.assembled.conversion, run.model, "general")
    vis, cube = _leica_sets()
    for theta, pts in (vis, cube):
        assert accuracy(cal_desc, theta, pts).rms_mm <= accuracy(desc, theta, pts).rms_mm


def test_plan_after_proposes_touches_that_lower_the_predicted_error(desc, runs, tmp_path):
    """Table_low left out: plan --after proposes touches on table_low; simulated on the
    calibrated robot and added, they lower the predicted frame-free error."""
    files = [str(DATA / f"{p}_{k}_run1.csv") for p in ("wall", "table_high")
             for k in ("grid", "spin")]
    data = ",".join(files)
    before = tmp_path / "before.json"
    assert main(["calibrate", "--robot", "motoman_right", "--reference-plane", "wall",
                 "--auto-fix", "--data", data, "--out", str(before), "--export",
                 str(tmp_path / "cal.yaml"), "--quiet"]) == 0
    planes = tmp_path / "planes.yaml"
    planes.write_text("- {label: table_low, point: [-50, -1000, 595], normal: [0, 0, 1], "
                      "center: [-50, -1000, 595], region: [600, 600]}\n")
    plan = tmp_path / "next.csv"
    assert main(["plan", "--robot", "motoman_right", "--after", str(before), "--planes",
                 str(planes), "--count", "20", "--candidates", "300", "--out", str(plan),
                 "--quiet"]) == 0
    sim = tmp_path / "sim.csv"
    assert main(["simulate", "--robot", "motoman_right", "--true", str(tmp_path / "cal.yaml"),
                 "--planes", str(planes), "--poses", str(plan), "--plane-noise-mm", "0.05",
                 "--joint-noise-mrad", "0.02", "--seed", "1", "--out", str(sim),
                 "--quiet"]) == 0
    after = tmp_path / "after.json"
    assert main(["calibrate", "--robot", "motoman_right", "--reference-plane", "wall",
                 "--auto-fix", "--data", f"{data},{sim}", "--out", str(after),
                 "--quiet"]) == 0
    ff = [json.loads(f.read_text())["predicted_tip_std_mm"]["frame_free"]["mean"]
          for f in (before, after)]
    assert ff[1] < ff[0], ff
