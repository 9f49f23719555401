"""Issue 26 ("degenerate data with confident answers"): what the touches cannot see is never
reported as exactly known. It is kept at nominal and marked not determined (no std), or it
carries its prior std; the mirror ambiguity is stated; an absurd held value is refused.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import least_squares

from helpers import motoman_three_planes, touches_by_newton
from planecal.cli import main
from planecal.core.kinematics import chain, tip_position
from planecal.core.problem import Touches
from planecal.data.describesim import ErrorStd, perturb
from planecal.data.io import write_touches
from planecal.errors import PlanecalError
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.output.report import description_table, run_result_dict, run_summary_text
from planecal.robot.convert import to_identification
from planecal.robot.describe import description_fk, from_standard_dh
from planecal.robot.load import load_description


def _on_planes(desc, planes, rng, count=40, noise=1e-4, limits_scale=0.6):
    """Touches of ``desc`` on planes [(label, normal, point)] (Newton on joints 2, 3)."""
    n = desc.n_joints
    lim = desc.joint_limits if desc.joint_limits is not None else np.tile([-np.pi, np.pi],
                                                                          (n, 1))
    th0 = rng.uniform(limits_scale * lim[:, 0], limits_scale * lim[:, 1], (3000, n))
    theta, labels = [], []
    for label, normal, point in planes:
        conv = to_identification(desc, np.array(normal, float), np.array(point, float),
                                 towards=np.zeros(3))
        th = touches_by_newton(conv.model.params, th0, joints=(1, 2))
        th = th[np.all((th > lim[:, 0]) & (th < lim[:, 1]), axis=1)][:count]
        theta.append(th + rng.normal(0, noise, th.shape))
        labels += [label] * len(th)
    return Touches(theta=np.vstack(theta), plane=tuple(labels))


def _no_exact_std(run, floor=1e-7):
    """No free parameter is reported as known to better than ``floor`` (mm or rad)."""
    cal = run.calibration
    tiny = {nm: s for nm, s in cal.std.items() if s < floor}
    assert not tiny, tiny


# ---------------------------------------------------------------- five joints never move
@pytest.fixture(scope="module")
def frozen_five():
    """A PUMA (standard DH description) touching a wall with only joint 6 moving: its axis
    along the wall's normal, the probe 12 mm off it, so every touch lies on the wall."""
    nominal = load_description("puma560_dh")
    true = perturb(nominal, ErrorStd(), np.random.default_rng(4))
    conv = to_identification(true, np.array([1.0, 0, 0]), np.array([700.0, 0, 0]),
                             towards=np.zeros(3))
    m = conv.model

    def residual(q5):
        q = np.append(q5, 0.3)[None]
        z5 = chain(m.params, q).rotations[6][0][:, 2]  # axis 6 in frame -1
        return [z5[0], z5[1], tip_position(m.params, q)[0, 2] / 100]

    rng = np.random.default_rng(0)
    lim = nominal.joint_limits
    for _ in range(400):
        sol = least_squares(residual, rng.uniform(0.8 * lim[:5, 0], 0.8 * lim[:5, 1]))
        x = (sol.x + np.pi) % (2 * np.pi) - np.pi  # the same posture, angles in one turn
        if np.abs(sol.fun).max() < 1e-10 and np.all((x >= lim[:5, 0]) & (x <= lim[:5, 1])):
            break  # a posture the robot can take (its readings pass the joint limits)
    theta = np.column_stack([np.tile(x, (40, 1)), np.linspace(-2.5, 2.5, 40)])
    assert np.abs(tip_position(m.params, theta)[:, 2]).max() < 1e-6
    return nominal, Touches(theta=theta + rng.normal(0, 1e-6, theta.shape))


def test_five_frozen_joints_give_no_confident_answer(frozen_five):
    """Issue 26: "5 of 6 joints never move gives d0 146 mm off with a std of 1.3 mm". Every
    entry of the frozen joints is not determined (kept, no std); what the data cannot
    separate (the probe's height along axis 6 and the plane's distance) carries its prior
    std, not a std the touches cannot give."""
    nominal, touches = frozen_five
    run = calibrate(nominal, touches, CalibrationOptions(guard=False))
    assert run.assembled.frozen_joints == (1, 2, 3, 4, 5)
    rows = description_table(run)
    for row in rows[:5]:
        for c in ("theta_offset", "d", "a", "alpha"):
            assert row[c]["status"] == "not_determined" and row[c]["std"] is None, row
            assert row[c]["calibrated"] == row[c]["nominal"]
    cal = run.calibration
    prior = cal.settings["prior_std"]
    # the plane's distance and the probe's length along axis 6 are one combination: each
    # keeps (nearly) its prior std instead of 1e-11 mm
    assert cal.std["d6"] > 0.5 * prior["d6"], (cal.std, prior)
    assert cal.std["d0"] > 0.5 * prior["d6"]
    _no_exact_std(run)


def test_five_frozen_joints_identification_model_is_refused(tmp_path, capsys):
    """The identification-model path (PUMA 560, NLS with a2 held): refused, one line."""
    from planecal.data.io import load_model
    from planecal.data.simulate import true_robot

    nom = load_model("puma560")
    m = true_robot(nom, "table3")  # the same construction on the model: only joint 6 moves

    def residual(q5):
        q = np.append(q5, 0.3)[None]
        z5 = chain(m.params, q).rotations[6][0][:, 2]
        return [z5[0], z5[1], tip_position(m.params, q)[0, 2] / 100]

    rng = np.random.default_rng(0)
    lim = np.asarray(nom.joint_limits)
    for _ in range(400):
        sol = least_squares(residual, rng.uniform(lim[:5, 0] + 0.2, lim[:5, 1] - 0.2),
                            bounds=(lim[:5, 0] + 0.1, lim[:5, 1] - 0.1))
        if np.abs(sol.fun).max() < 1e-10:
            break
    theta = np.column_stack([np.tile(sol.x, (40, 1)), np.linspace(-2.5, 2.5, 40)])
    write_touches(tmp_path / "t.csv", Touches(theta=theta))
    rc = main(["calibrate", "--robot", "puma560", "--data", str(tmp_path / "t.csv"),
               "--fix", "a2", "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r.json").exists()


# ------------------------------------------------- joint 1's axis along the only plane's normal
def test_joint1_offset_with_axis_along_the_normal_is_not_determined(capsys, tmp_path):
    """Issue 26: "the joint 1 offset, which nothing can observe, is reported as 0.0000 +-
    1.1e-05 mrad". Axis 1 vertical, one table plane: joint 1's offset is not determined, has
    no std, stays nominal, and --fix refuses it with the reason."""
    desc = load_description("ur5")
    touches = _on_planes(desc, [("table", [0, 0, 1], [0, 0, -150])],
                         np.random.default_rng(2), count=60)
    run = calibrate(desc, touches, CalibrationOptions(guard=False))
    assert run.assembled.conversion.case == "perpendicular"
    cell = description_table(run)[0]["theta_offset"]
    assert cell["status"] == "not_determined" and cell["std"] is None
    assert cell["calibrated"] == cell["nominal"] == 0.0
    assert "not determined" in run_summary_text(run)
    _no_exact_std(run)
    write_touches(tmp_path / "t.csv", touches)
    rc = main(["calibrate", "--robot", "ur5", "--data", str(tmp_path / "t.csv"), "--fix",
               "joint1.theta_offset=0.0325"])
    err = capsys.readouterr().err
    assert rc == 2 and "joint1.theta_offset is not determined by plane touches" in err


# ------------------------------------------------------------------ a frozen torso joint
def test_frozen_torso_offset_is_not_calibrated():
    """Issue 26: "a frozen torso joint's offset is calibrated +- 1.8e-08 mrad". The Motoman's
    torso joint never moves: its row is not determined (no std), and no parameter is
    reported as known to 1e-7."""
    desc = load_description("motoman_right")
    touches = motoman_three_planes(desc, np.random.default_rng(0), np.r_[0, np.ones(6)])
    run = calibrate(desc, touches, CalibrationOptions(reference="wall", guard=False))
    assert run.assembled.frozen_joints == (1,)
    row = description_table(run)[0]
    for c in ("theta_offset", "d", "a", "alpha"):
        assert row[c]["status"] == "not_determined" and row[c]["std"] is None
    assert "joint 1 never moves" in row["alpha"]["reason"]
    _no_exact_std(run)


# ---------------------------------------------------------------------- the mirror image
def _mirror(desc):
    """The mirror image (y -> -y) of a standard DH description: joint signs and offsets
    flipped, twists negated, the tool's y negated. Every plane distance is the same."""
    t = np.array(desc.table)
    t[:, 0] *= -1
    t[:, 3] *= -1
    return from_standard_dh(desc.name + " (mirrored)", t, desc.tool * [1, -1, 1],
                            signs=-desc.signs, joint_limits=-desc.joint_limits[:, ::-1])


def test_the_mirror_image_fits_as_well_and_the_result_says_so():
    """Issue 26: "a UR5 with every joint sign flipped and the alphas negated fits exactly as
    well, with no statement that planes cannot tell a robot from its mirror"."""
    desc = load_description("ur5")
    mirror = _mirror(desc)
    r = np.random.default_rng(5).uniform(-2, 2, (30, 6))
    np.testing.assert_allclose(description_fk(mirror, r), description_fk(desc, r) * [1, -1, 1],
                               atol=1e-9)
    touches = _on_planes(desc, [("floor", [0, 0, 1], [0, 0, -150]),
                                ("wall", [1, 0, 0], [450, 0, 0])], np.random.default_rng(3))
    run = calibrate(desc, touches, CalibrationOptions(guard=False))
    twin = calibrate(mirror, touches, CalibrationOptions(guard=False))
    assert twin.calibration.rms_after == pytest.approx(run.calibration.rms_after, rel=1e-3)
    record = json.loads(json.dumps(run_result_dict(run)))
    assert any("mirror image" in s for s in record["not_checked_by_planes"])
    assert "mirror image" in " ".join(run.notes)


# ------------------------------------------------------------------ an absurd held value
@pytest.mark.parametrize("fix, message", [
    ("joint1.d=1e7", "joint1.d is not determined by plane touches"),
    ("joint4.d=1e7", "joint4.d = 1e+07 mm is far from the description's 109.15 mm"),
    ("joint3.alpha=45", "is far from the description's"),
])
def test_an_absurd_held_value_is_refused(fix, message, tmp_path, capsys):
    """Issue 26: "--fix joint1.d=1e7 on an 89 mm entry is written as 9999989.3, 'held
    (given)'"."""
    desc = load_description("ur5")
    touches = _on_planes(desc, [("floor", [0, 0, 1], [0, 0, -150])],
                         np.random.default_rng(2), count=30)
    write_touches(tmp_path / "t.csv", touches)
    rc = main(["calibrate", "--robot", "ur5", "--data", str(tmp_path / "t.csv"), "--fix", fix,
               "--out", str(tmp_path / "r.json"), "--export", str(tmp_path / "x.yaml")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r.json").exists() and not (tmp_path / "x.yaml").exists()
    with pytest.raises(PlanecalError, match=message.split(" = ")[0]):
        calibrate(desc, touches, CalibrationOptions(fixed_entries={
            fix.split("=")[0]: float(fix.split("=")[1]) if "alpha" not in fix
            else np.radians(float(fix.split("=")[1]))}))
