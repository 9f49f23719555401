"""Open-loop point model: kinematics, Jacobians, identifiability, round trips, CLI."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planecal.cli import main
from planecal.core.pointmodel import (
    BASE_NAMES,
    point_defined_names,
    point_free_names,
    point_loop,
    rigid_fit,
)
from planecal.core.problem import PointProblem
from planecal.data.io import load_model
from planecal.data.pointsim import simulate_points, workspace_poses
from planecal.errors import IdentifiabilityError, InputError
from planecal.identification.observability import identifiability
from planecal.identification.points import identify_points, start_model
from planecal.output.report import point_result_dict


def _transform(rotvec_deg, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T[:3, 3] = t
    return T


def _spin(angle):
    T = np.eye(4)
    T[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    return T


def test_27_free_parameters_and_full_rank(puma):
    assert point_defined_names(puma) == ("d1", "beta1", "d2", "beta3", "beta4", "beta5",
                                         "alpha6", "beta6")
    free = point_free_names(puma)
    assert len(free) == 27 and set(BASE_NAMES) <= set(free)
    rng = np.random.default_rng(0)
    th = workspace_poses(puma, 60, rng)
    sim = simulate_points(puma, th, rng, noise_mm=0.0)
    start, T = start_model(PointProblem(model=puma, theta=th, points=sim.points))
    _, K, _ = point_loop(start, T)(start.vector, th)
    J = K[:, :, [start.index(nm) for nm in free]].reshape(-1, 27)
    ident = identifiability(J, free, sigma=0.1)
    assert ident.ok and ident.rank == 27
    # adding a defined parameter gives a null direction that is named
    J2 = K[:, :, [start.index(nm) for nm in free + ("d1",)]].reshape(-1, 28)
    bad = identifiability(J2, free + ("d1",))
    assert not bad.ok and any("d1" in d.parameters for d in bad.null_directions)


def test_loop_function_against_finite_differences(puma, true):
    rng = np.random.default_rng(1)
    th = workspace_poses(puma, 5, rng)
    T = _transform([20, -30, 50], [300.0, -200.0, 1500.0])
    g = point_loop(true, T)
    phi = true.vector.copy()
    phi[:5] = (0.1, 30.0, 800.0, 0.4, -0.2)
    y, K, Jq = g(phi, th)
    h = 1e-6
    for k in range(phi.size):
        e = np.zeros(phi.size)
        e[k] = h
        fd = (g(phi + e, th)[0] - g(phi - e, th)[0]) / (2 * h)
        assert np.allclose(K[:, :, k], fd, atol=1e-5), true.names[k]
    for j in range(th.shape[1]):
        e = np.zeros(th.shape[1])
        e[j] = h
        fd = (g(phi, th + e)[0] - g(phi, th - e)[0]) / (2 * h)
        assert np.allclose(Jq[:, :, j], fd, atol=1e-5)
    # FK: the instrument sees T applied to the tip in frame -1
    from planecal.core.kinematics import tip_position

    p = tip_position(phi.reshape(true.params.shape), th)
    assert np.allclose(y, p @ T[:3, :3].T + T[:3, 3])


def test_rigid_fit_is_exact():
    rng = np.random.default_rng(2)
    src = rng.normal(size=(10, 3)) * 500
    T = _transform([90, 0, 0], [1000.0, 0, 0])
    R, t = rigid_fit(src, src @ T[:3, :3].T + T[:3, 3])
    assert np.allclose(R, T[:3, :3]) and np.allclose(t, T[:3, 3])


@pytest.mark.parametrize("frame", [([0, 0, 90], [1000.0, 0, 0]), ([90, 0, 0], [0, 0, -1000.0]),
                                   ([0, 0, 0], [0, 0, 0])])
def test_noise_free_recovers_truth_from_any_instrument_frame(puma, true, frame):
    """Kabsch start: the instrument frame off by 90 deg and 1 m still converges."""
    rng = np.random.default_rng(3)
    th = workspace_poses(puma, 40, rng)
    T = _transform(*frame)
    sim = simulate_points(true, th, rng, noise_mm=0.0, instrument_from_base=T)
    cal = identify_points(PointProblem(model=puma, theta=th, points=sim.points))
    assert cal.converged and cal.rms_after < 1e-8 and cal.rms_before > 10
    for nm in cal.free:
        if nm not in BASE_NAMES:
            assert abs(cal.model.value(nm) - true.value(nm)) < 1e-7, nm
    spin = _spin(true.value("gamma1") - puma.value("gamma1"))
    assert np.allclose(cal.instrument_from_base, T @ spin, atol=1e-7)


def test_round_trip_within_4_sigma_and_noise_level(puma, true):
    rng = np.random.default_rng(4)
    th = workspace_poses(puma, 60, rng)
    sim = simulate_points(true, th, rng, noise_mm=0.1)
    cal = identify_points(PointProblem(model=puma, theta=th, points=sim.points, point_sigma=0.1))
    assert cal.converged and cal.dof == 3 * 60 - 27
    z = [abs(cal.model.value(nm) - true.value(nm)) / cal.std[nm] for nm in cal.free
         if nm not in BASE_NAMES]
    assert max(z) < 4
    level = np.sqrt(3) * 0.1 * np.sqrt((180 - 27) / 180)
    assert 0.8 * level < cal.rms_after < 1.2 * level
    lo, hi = cal.chi2_region
    assert lo < cal.chi2 < hi
    assert cal.rms_per_axis.shape == (3,)
    # ILM without prior and without joint noise reproduces NLS
    prior = {nm: np.inf for nm in cal.free if nm not in BASE_NAMES}
    ilm = identify_points(PointProblem(model=puma, theta=th, points=sim.points, point_sigma=0.1,
                                       prior_std=prior), method="ilm")
    assert ilm.dof == 180 - 27
    assert max(abs(ilm.values[nm] - cal.values[nm]) for nm in cal.free) < 1e-7
    assert ilm.chi2 == pytest.approx(cal.chi2, rel=1e-6)


def test_ilm_with_joint_noise_and_prior(puma, true):
    rng = np.random.default_rng(5)
    th = workspace_poses(puma, 60, rng)
    sim = simulate_points(true, th, rng, noise_mm=0.1, joint_noise_rad=1e-4)
    # an honest prior: mean = truth of the robot rows
    start = true.with_values({})
    cal = identify_points(PointProblem(model=start, theta=sim.theta_read, points=sim.points,
                                       point_sigma=0.1, joint_sigma=np.full(6, 1e-4)),
                          method="ilm")
    assert cal.converged and cal.dof == 180 - 6  # no prior on the 6 instrument parameters
    lo, hi = cal.chi2_region
    assert lo < cal.chi2 < hi
    assert cal.theta_corrected is not None


def test_rank_deficient_poses_are_named(puma):
    th = np.tile(np.radians([90.0, 200, 100, 10, 40, 10]), (30, 1))
    th[:, 0] = np.linspace(-1, 1, 30)  # only joint 1 moves
    pts = simulate_points(puma, th, np.random.default_rng(0), noise_mm=0.0).points
    with pytest.raises(IdentifiabilityError, match="cannot determine"):
        identify_points(PointProblem(model=puma, theta=th, points=pts))


def test_bad_inputs(puma):
    th = workspace_poses(puma, 20, np.random.default_rng(0))
    pts = np.zeros((20, 3))
    with pytest.raises(InputError, match="instrument frame"):
        identify_points(PointProblem(model=puma, theta=th, points=pts, fixed=("d0",)))
    with pytest.raises(InputError, match="option point_sigma"):
        identify_points(PointProblem(model=puma, theta=th, points=pts), method="ilm")
    with pytest.raises(InputError, match="at least"):
        identify_points(PointProblem(model=puma, theta=th[:8], points=pts[:8]))


def test_result_dict_keys(puma, true):
    rng = np.random.default_rng(6)
    th = workspace_poses(puma, 30, rng)
    sim = simulate_points(true, th, rng)
    cal = identify_points(PointProblem(model=puma, theta=th, points=sim.points, point_sigma=0.1,
                                       fixed=("a2",)))
    d = point_result_dict(cal)
    assert d["measurement"] == "points" and len(d["rms_per_axis_mm"]) == 3
    assert d["chi2_expected"] == 3 * 30 - 26 and d["fixed"] == ["a2"]
    assert "d1" in d["defined"] and "gamma0" not in d["defined"]
    json.dumps(d["instrument_from_base"])


def test_cli_simulate_calibrate_points(tmp_path):
    pts, true_yaml = tmp_path / "pts.csv", tmp_path / "true.yaml"
    assert main(["simulate", "--robot", "puma560", "--measure", "points", "--points", "40",
                 "--joint-noise-mrad", "0", "--seed", "2", "--out", str(pts),
                 "--true-out", str(true_yaml)]) == 0
    assert "x,y,z" in pts.read_text()
    out, model_out = tmp_path / "R.json", tmp_path / "cal.yaml"
    assert main(["calibrate", "--robot", "puma560", "--data", str(pts), "--point-noise-mm",
                 "0.1", "--out", str(out), "--model-out", str(model_out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["measurement"] == "points" and d["dof"] == 120 - 27
    assert 0.1 < d["rms_after_mm"] < 0.25
    cal, true = load_model(str(model_out)), load_model(str(true_yaml))
    assert abs(cal.value("a2") - true.value("a2")) < 4 * d["std"]["a2"]
    # --poses: given joint readings
    poses = tmp_path / "poses.csv"
    assert main(["simulate", "--robot", "puma560", "--measure", "points", "--poses", str(pts),
                 "--out", str(poses)]) == 0
