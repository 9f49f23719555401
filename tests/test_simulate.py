import itertools

import numpy as np
import pytest

from planecal.core.kinematics import chain, tip_jacobian
from planecal.data.ik import numerical_ik, puma_ik
from planecal.data.io import load_model
from planecal.data.simulate import (
    TABLE3_ERRORS_DISPLAY,
    TouchPlan,
    candidate_poses,
    probe_rotations,
    simulate,
    table3_errors,
    touch_targets,
    true_robot,
)
from planecal.errors import PlanecalError


@pytest.fixture(scope="module")
def nominal():
    return load_model("puma560")


@pytest.fixture(scope="module")
def table3(nominal):
    return true_robot(nominal)


@pytest.fixture(scope="module")
def sim(table3):
    return simulate(table3, TouchPlan(), np.random.default_rng(7))


def _angle_diff(a, b):
    return np.abs(np.angle(np.exp(1j * (a - b))))


def test_table3_errors_and_true_robot(nominal, table3):
    assert len(TABLE3_ERRORS_DISPLAY) == 24
    err = table3_errors()
    assert err["gamma6"] == pytest.approx(np.radians(-14.331))
    assert err["d0"] == 5.27
    # exactly the 23 free parameters of the paper (+ a2, whose error is 0) are perturbed
    assert set(TABLE3_ERRORS_DISPLAY) == set(nominal.free_names())
    diff = table3.vector - nominal.vector
    for name in nominal.defined_names():
        assert diff[nominal.index(name)] == 0.0
    assert diff[nominal.index("alpha0")] == pytest.approx(np.radians(-4.963))
    assert true_robot(nominal, "none").vector.tolist() == nominal.vector.tolist()
    assert true_robot(nominal, table3) is table3


def test_true_robot_random_and_bad_options(nominal):
    a = true_robot(nominal, "random", rng=np.random.default_rng(3))
    b = true_robot(nominal, "random", rng=np.random.default_rng(3))
    assert np.array_equal(a.vector, b.vector)
    diff = a.vector - nominal.vector
    free = [nominal.index(n) for n in nominal.names if n not in nominal.defined_names()]
    assert np.count_nonzero(diff) == len(free)
    with pytest.raises(PlanecalError, match="needs an rng"):
        true_robot(nominal, "random")
    with pytest.raises(PlanecalError, match="not one of"):
        true_robot(nominal, "tabel3")
    other = nominal.with_vector(nominal.vector)
    object.__setattr__(other, "conventions", ("dh",) * 7)
    with pytest.raises(PlanecalError, match="must match"):
        true_robot(nominal, other)


def test_puma_ik_round_trip_all_branches(nominal):
    rng = np.random.default_rng(0)
    theta = rng.uniform(-np.pi, np.pi, (400, 6))
    ch = chain(nominal.params, theta)
    found = np.zeros(len(theta), bool)
    for arm, elbow, wrist in itertools.product((1, -1), repeat=3):
        th = puma_ik(nominal, ch.tip, ch.tip_rotation, arm=arm, elbow=elbow, wrist=wrist)
        back = chain(nominal.params, th)
        np.testing.assert_allclose(back.tip, ch.tip, atol=1e-8)
        np.testing.assert_allclose(back.tip_rotation, ch.tip_rotation, atol=1e-10)
        found |= _angle_diff(th, theta).max(axis=1) < 1e-7
    assert found.all()  # every original pose is one of the 8 branches


def test_joint_limits_are_corke_limits_converted(nominal):
    # Corke's PUMA 560 (standard DH, Paul's signs) with Table 1's lengths; with
    # theta_TableI = q_Corke + (90, 180, 180, 0, 0, 0) deg every link frame of Table 1 is a
    # fixed rotation of Corke's (same rigid bodies), so the limits convert by these offsets.
    d = np.radians
    corke = np.array([[0, 0, 0, 0, 0], [0, 0, 0, d(90), 0], [0, 0, 431.8, 0, 0],
                      [0, 149.09, 20.32, d(-90), 0], [0, 433.07, 0, d(90), 0],
                      [0, 0, 0, d(-90), 0], [0, 0, 0, 0, 0]])
    ours = nominal.params.copy()
    ours[0] = 0.0
    ours[6, 1:3] = 0.0
    q = np.random.default_rng(9).uniform(-3, 3, (30, 6))
    offset = d(np.array([90.0, 180, 180, 0, 0, 0]))
    c, o = chain(corke, q), chain(ours, q + offset)
    # base rotation from the wrist centres (Kabsch; both base origins are at 0)
    u, _, vt = np.linalg.svd(c.origins[5].T @ o.origins[5])
    base = vt.T @ np.diag([1, 1, np.linalg.det(vt.T @ u.T)]) @ u.T
    np.testing.assert_allclose(o.origins[5], c.origins[5] @ base.T, atol=1e-9)
    for k in range(1, 8):  # frame k-1: ours = base @ Corke's @ (constant M_k)
        m_k = np.swapaxes(c.rotations[k], 1, 2) @ base.T @ o.rotations[k]
        assert np.abs(m_k - m_k[0]).max() < 1e-12
    # placement (a choice, not checked by the rigidity above): at the middle of J1 with
    # Corke's q2 = 0 the upper arm points at the plane; in the ready pose (q2 = 90,
    # q3 = -90) the arm points up, along z0 = -y of the plane frame
    forward = chain(nominal.params, d(np.array([[0.0, 0, 0, 0, 0, 0]])) + offset)
    np.testing.assert_allclose(forward.origins[3][0], [0, 0, 740 - 431.8], atol=1e-9)
    ready = chain(nominal.params, d(np.array([[0.0, 90, -90, 0, 0, 0]])) + offset)
    np.testing.assert_allclose(ready.origins[3][0], [0, -431.8, 740], atol=1e-9)
    corke_deg = np.array([[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100]])
    lim = np.degrees(nominal.joint_limits)
    np.testing.assert_allclose(lim[[0, 1, 2, 4]], (corke_deg + np.degrees(offset)[:5, None])[
        [0, 1, 2, 4]], atol=1e-9)
    assert lim[3, 0] <= -110 and lim[3, 1] >= 170 and lim[5, 1] - lim[5, 0] >= 360


def test_puma_ik_with_offsets_and_base(nominal):
    # gammas and a perturbed base row are handled exactly by the closed form
    model = nominal.with_corrections({"gamma1": 0.2, "gamma3": -0.1, "gamma6": 0.3,
                                      "d0": 4.0, "alpha0": -0.05})
    rng = np.random.default_rng(1)
    theta = rng.uniform(-2, 2, (50, 6))
    ch = chain(model.params, theta)
    th = puma_ik(model, ch.tip, ch.tip_rotation)
    back = chain(model.params, th)
    np.testing.assert_allclose(back.tip, ch.tip, atol=1e-8)


def test_puma_ik_rejects_other_structure(nominal):
    bad = nominal.with_values({"alpha3": 0.3})
    with pytest.raises(PlanecalError, match="PUMA structure"):
        puma_ik(bad, np.zeros((1, 3)), np.eye(3)[None])


def test_numerical_ik_round_trip_on_table3_robot(nominal, table3):
    rng = np.random.default_rng(2)
    theta = rng.uniform(-2.5, 2.5, (300, 6))
    theta[:, 4] = rng.choice([-1, 1], 300) * rng.uniform(0.3, 2.5, 300)  # away from q5 = 0
    ch = chain(table3.params, theta)
    th0 = puma_ik(nominal, ch.tip, ch.tip_rotation)
    assert np.nanmax(np.abs(chain(table3.params, th0).tip - ch.tip)) > 1.0  # start is off
    th, conv = numerical_ik(table3, ch.tip, ch.tip_rotation, th0)
    assert conv.mean() > 0.9
    back = chain(table3.params, th[conv])
    assert np.abs(back.tip - ch.tip[conv]).max() < 1e-9
    np.testing.assert_allclose(back.tip_rotation, ch.tip_rotation[conv], atol=1e-11)


def test_numerical_ik_position_only_minimum_norm(table3):
    rng = np.random.default_rng(3)
    theta = rng.uniform(-2, 2, (40, 6))
    target = chain(table3.params, theta).tip + rng.normal(0, 2.0, (40, 3))
    th, conv = numerical_ik(table3, target, None, theta)
    assert conv.all()
    assert np.abs(chain(table3.params, th).tip - target).max() < 1e-9
    assert np.abs(th - theta).max() < 0.2  # small move for a 2 mm shift
    nan_start = theta.copy()
    nan_start[0] = np.nan
    _, conv = numerical_ik(table3, target, None, nan_start)
    assert not conv[0] and conv[1:].all()


def test_probe_rotations_point_into_plane():
    r = probe_rotations(2000, np.radians(50), np.random.default_rng(4))
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-12)
    assert np.allclose(np.linalg.det(r), 1.0)
    tilt = np.degrees(np.arccos(-r[:, 2, 2]))
    assert tilt.max() <= 50.0 + 1e-9 and tilt.max() > 48.0 and tilt.min() < 2.0


def test_touch_targets_grid_and_random():
    plan = TouchPlan(grid=(3, 4), random=5, region_mm=(-100, 300, -50, 50))
    pts, is_grid = touch_targets(plan, np.random.default_rng(0))
    assert pts.shape == (17, 3) and is_grid.sum() == 12 and not is_grid[12:].any()
    assert np.all(pts[:, 2] == 0)
    np.testing.assert_allclose(np.unique(pts[:12, 0]), [-50, 50, 150, 250])  # cell centres
    np.testing.assert_allclose(np.unique(pts[:12, 1]), [-100 / 3, 0, 100 / 3])
    assert np.all((pts[12:, 0] >= -100) & (pts[12:, 0] <= 300))


def test_simulate_poses_reachable_and_on_target(table3, sim):
    plan = TouchPlan()
    assert sim.count == 120 and sim.is_grid.sum() == 96
    lim = table3.joint_limits
    assert np.all((sim.theta_true >= lim[:, 0]) & (sim.theta_true <= lim[:, 1]))
    ch = chain(table3.params, sim.theta_true)
    assert np.abs(ch.tip - sim.tip_true).max() < 1e-9
    assert np.abs(ch.tip[:, 2] - (sim.tip_true[:, 2] - sim.target[:, 2])).max() < 1e-9
    x0, x1, y0, y1 = plan.region_mm
    assert np.all(sim.target[:, 2] == 0)
    assert np.all((sim.target[:, 0] >= x0) & (sim.target[:, 0] <= x1))
    assert np.all((sim.target[:, 1] >= y0) & (sim.target[:, 1] <= y1))
    z_probe = ch.tip_rotation[:, :, 2]
    tilt = np.degrees(np.arccos(-z_probe[:, 2]))
    assert np.all(tilt <= plan.tilt_max_deg + 1e-6)
    q5 = sim.theta_true[:, 4] + table3.params[5, 0]
    assert np.all(np.abs(np.sin(q5)) >= np.sin(np.radians(plan.min_wrist_deg)) - 1e-12)
    np.testing.assert_allclose(ch.tip_rotation, sim.tool_rotation, atol=1e-10)


def test_simulate_is_reproducible(table3, sim):
    again = simulate(table3, TouchPlan(), np.random.default_rng(7))
    assert np.array_equal(again.theta_read, sim.theta_read)
    assert np.array_equal(again.tip_true, sim.tip_true)
    other = simulate(table3, TouchPlan(), np.random.default_rng(8))
    assert not np.allclose(other.theta_read, sim.theta_read)


def test_noise_statistics(table3):
    plan = TouchPlan(grid=(0, 0), random=0, plane_noise_mm=(0.1, 0.2, 0.25),
                     joint_noise_rad=(1e-4, 1e-4, 2e-4, 1e-4, 1e-4, 3e-4))
    c = candidate_poses(table3, 3000, plan, np.random.default_rng(5))
    dz = c.tip_true - c.target
    # sample std of m = 3000 draws is within ~4 % of sigma at 3 sd
    np.testing.assert_allclose(dz.std(axis=0), plan.plane_noise_mm, rtol=0.05)
    np.testing.assert_allclose(np.abs(dz.mean(axis=0)), 0, atol=0.02)
    dj = c.theta_read - c.theta_true
    np.testing.assert_allclose(dj.std(axis=0), plan.joint_noise_rad, rtol=0.05)
    noiseless = simulate(table3, TouchPlan(grid=(2, 2), random=2, plane_noise_mm=(0, 0, 0),
                                           joint_noise_rad=0.0), np.random.default_rng(1))
    assert np.array_equal(noiseless.theta_read, noiseless.theta_true)
    assert np.abs(chain(table3.params, noiseless.theta_read).tip[:, 2]).max() < 1e-9


def test_grid_unreachable_raises(table3):
    plan = TouchPlan(grid=(2, 2), random=0, region_mm=(-1500, 1500, -1500, 1500),
                     max_retries=17)
    with pytest.raises(PlanecalError, match="reduce region_mm"):
        simulate(table3, plan, np.random.default_rng(0))


def test_candidate_poses_5000(table3):
    c = candidate_poses(table3, 5000, TouchPlan(), np.random.default_rng(6))
    assert c.count == 5000 and not c.is_grid.any()
    lim = table3.joint_limits
    assert np.all((c.theta_true >= lim[:, 0]) & (c.theta_true <= lim[:, 1]))
    assert np.abs(chain(table3.params, c.theta_true).tip - c.tip_true).max() < 1e-9


def test_default_plan_observability_in_paper_range(table3, sim):
    # seed Table 2 (a2 fixed): condition 74.89, NAI 4.24e-4; the default plan should give
    # the same magnitudes (23 free parameters, unit-norm columns)
    idx = [table3.index(n) for n in table3.free_names(fixed=("a2",))]
    assert len(idx) == 23
    jac = tip_jacobian(table3.params, sim.theta_read).d_params[:, 2, idx]
    s = np.linalg.svd(jac / np.linalg.norm(jac, axis=0), compute_uv=False)
    assert 40 < s[0] / s[-1] < 150
    assert 1.5e-4 < s[-1] ** 2 / s[0] < 1.5e-3
