"""Blocked fits (core.solver.BLOCKED_ROWS): above that many equations a fit with exact joints
keeps only the normal equations of each block of touches, never the (m, N) Jacobian.

The blocked path must give the whole path's answer (estimates, std, chi-square, residuals,
observability indices) to rounding, refuse the same rank-deficient problems with the same
message, and hold less than one Jacobian of memory. The threshold and the block size are
lowered here so that small problems take the blocked path.
"""

from __future__ import annotations

import importlib.util
import tracemalloc

import numpy as np
import pytest

import planecal.core.solver as solver
from planecal.core import kinematics
from planecal.core.problem import PlaneProblem, Touches
from planecal.data.describesim import ErrorStd, perturb, robot_side, simulate_description
from planecal.data.io import load_model, load_robot
from planecal.data.planespec import parse_plane_option
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.errors import IdentifiabilityError
from planecal.identification.assemble import assemble
from planecal.identification.identify import identify
from planecal.identification.pipeline import calibrate
from planecal.identification.priors import Tolerances
from planecal.identification.stages import CalibrationOptions
from planecal.identification.uncertainty import held_sensitivity


def _puma(count: int, seed: int = 3) -> np.ndarray:
    true = true_robot(load_model("puma560"), "table3")
    sim = simulate(true, TouchPlan(grid=(0, 0), random=count), np.random.default_rng(seed))
    return sim.theta_read


@pytest.fixture
def blocked_small(monkeypatch):
    """Fits above 1000 equations are blocked, in blocks of 777 rows (the last one short);
    returns the list of blocked solves taken."""
    taken: list[int] = []
    inner = solver._solve_blocked

    def counting(pb, **kw):
        sol = inner(pb, **kw)
        taken.append(pb.y_bar.size)
        return sol

    monkeypatch.setattr(solver, "BLOCKED_ROWS", 1000)
    monkeypatch.setattr(solver, "BLOCK_ROWS", 777)
    monkeypatch.setattr(solver, "_solve_blocked", counting)
    return taken


def _same_calibration(a, b, rtol=1e-8):
    assert a.free == b.free
    va, vb = np.array(list(a.values.values())), np.array(list(b.values.values()))
    sa, sb = np.array(list(a.std.values())), np.array(list(b.std.values()))
    scale = np.maximum(np.abs(va), 1.0)
    assert np.all(np.abs(va - vb) <= 1e-9 * scale), np.max(np.abs(va - vb) / scale)
    np.testing.assert_allclose(sb, sa, rtol=rtol)
    np.testing.assert_allclose(b.residuals_before, a.residuals_before, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.residuals_after, a.residuals_after, rtol=0, atol=1e-9)
    # the blocked statistics may come from the Gram matrix's Cholesky factor, exact to
    # ~eps cond^2 (solver.GRAM_COND_LIMIT); the whole fit's from the SVD, to ~eps cond
    sv = np.asarray(a.singular_values)
    exact = max(1e-10, 10 * np.finfo(float).eps * (sv[0] / sv[-1]) ** 2)
    np.testing.assert_allclose(b.singular_values, a.singular_values, rtol=exact)
    assert b.noise_amplification_index == pytest.approx(a.noise_amplification_index, rel=exact)
    if a.chi2 is not None:
        assert b.chi2 == pytest.approx(a.chi2, rel=1e-9)
    assert b.iterations == a.iterations and b.converged and a.converged


def test_blocked_nls_is_the_whole_fit(blocked_small):
    theta = _puma(1500)
    pb = PlaneProblem(model=load_model("puma560"), theta=theta, fixed=("a2",), plane_sigma=0.25)
    blocked = identify(pb, method="nls")
    assert blocked_small == [1500]
    solver.BLOCKED_ROWS = 10**9  # the whole path (monkeypatch restores the value)
    whole = identify(pb, method="nls")
    assert blocked_small == [1500]
    _same_calibration(whole, blocked)


def test_blocked_default_calibration_of_a_description(blocked_small):
    """The default (MAP with the tolerance prior) on a two-plane UR5 description: the plane
    label of each touch travels with its block."""
    nominal = load_robot("ur5")
    rng = np.random.default_rng(12)
    true = perturb(nominal, ErrorStd(), rng)
    planes = [parse_plane_option("table: z = 100"),
              parse_plane_option("wall: point 500,0,300 normal -1,0,0")]
    sides = tuple(robot_side(nominal, p, 45.0, rng) for p in planes)
    sim = simulate_description(true, sides, rng, random=400, plane_noise_mm=(0.25,) * 3,
                               joint_noise_rad=1e-4)
    touches = Touches(theta=sim.theta_read, plane=sim.plane)
    solver.BLOCKED_ROWS = 300  # (the fixture restores it)
    opts = CalibrationOptions(guard=False)
    blocked = calibrate(nominal, touches, opts)
    assert blocked_small and max(blocked_small) == touches.count
    solver.BLOCKED_ROWS = 10**9
    whole = calibrate(nominal, touches, opts)
    _same_calibration(whole.calibration, blocked.calibration, rtol=1e-7)
    assert blocked.decision == whole.decision


def test_blocked_refuses_what_the_whole_fit_refuses(blocked_small):
    """A single plane cannot determine the length scale: with nothing fixed the blocked
    check refuses it, naming the same directions as the whole fit."""
    pb = PlaneProblem(model=load_model("puma560"), theta=_puma(2000), plane_sigma=0.25)
    with pytest.raises(IdentifiabilityError) as blocked:
        identify(pb, method="nls")
    solver.BLOCKED_ROWS = 10**9
    with pytest.raises(IdentifiabilityError) as whole:
        identify(pb, method="nls")
    assert str(blocked.value) == str(whole.value)


def test_blocked_fit_holds_no_jacobian(blocked_small):
    """Traced memory of a blocked NLS fit of 20,000 touches: under a quarter of the whole
    fit's, which holds several (m, N) Jacobians; what is left are per-touch vectors (the
    readings, the distances before and after, their normalised values)."""
    m = 20_000
    pb = PlaneProblem(model=load_model("puma560"), theta=_puma(m, seed=5), fixed=("a2",),
                      plane_sigma=0.25)
    jacobian_bytes = m * len(pb.free) * 8
    identify(pb.subset(np.arange(300)), method="nls")  # imports (scipy.linalg) untraced

    def peak() -> int:
        tracemalloc.start()
        try:
            identify(pb, method="nls")
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    blocked = peak()
    assert blocked_small == [m]
    solver.BLOCKED_ROWS = 10**9
    whole = peak()
    assert whole > 3 * jacobian_bytes and blocked < whole / 4, (blocked, jacobian_bytes, whole)


def test_blocked_held_sensitivity_is_the_whole_fits(blocked_small):
    """The std with the held parameters' tolerances (``uncertainty.held_sensitivity``) from
    a blocked fit's own Gram matrix equal those from the Jacobian of the whole fit."""
    pb = PlaneProblem(model=load_model("puma560"), theta=_puma(3000), fixed=("a2",),
                      plane_sigma=0.25)
    kept = np.ones(pb.count, dtype=bool)
    blocked = identify(pb, method="nls")
    assert blocked.gram_all is not None
    solver.BLOCKED_ROWS = 10**9
    whole = identify(pb, method="nls")
    assert whole.gram_all is None
    a = held_sensitivity(pb, whole, kept, Tolerances())
    b = held_sensitivity(pb, blocked, kept, Tolerances())
    assert a["held"] == b["held"] == ["a2"]
    for nm, v in a["std"].items():
        assert b["std"][nm] == pytest.approx(v, rel=1e-8)


def _linear_rows(A: np.ndarray):
    """g(phi, theta) = A phi over the rows given: a linear loop function by rows."""
    def rows(a: int, b: int):
        def g(phi, theta):
            Ab = A[a:b]
            return (Ab @ phi)[:, None], Ab[:, None, :], np.zeros((b - a, 1, 1))
        return g
    return solver.RowLoop(rows(0, A.shape[0]), rows)


@pytest.mark.parametrize("case", ["wide prior", "collinear"])
def test_blocked_solver_where_cholesky_is_refused(monkeypatch, case):
    """Where the normal equations are refused (a prior far wider than the data's reach: the
    posterior by the SVD of [D; P]; nearly collinear columns: the step by the stacked
    system's QR), the blocked solver uses the triangular factor over its blocks and agrees
    with the whole solver."""
    rng = np.random.default_rng(7)
    m, N = 3000, 5
    A = rng.normal(size=(m, N))
    prior = np.full(N, np.inf)
    if case == "wide prior":
        prior = np.ones(N)
        prior[2] = 1e7  # its data column has norm ~55: D's column 5e8, the others ~1
    else:
        A[:, 4] = A[:, 3] + 1e-7 * rng.normal(size=m)
    y = A @ rng.normal(size=N) + 0.1 * rng.normal(size=m)
    pb = solver.LoopProblem(g=_linear_rows(A), phi_bar=np.zeros(N), free=np.arange(N),
                            theta_bar=np.zeros((m, 1)), y_bar=y[:, None],
                            sigma_theta=np.zeros(1), sigma_y=np.array([0.1]), prior_std=prior)
    monkeypatch.setattr(solver, "BLOCK_ROWS", 777)
    monkeypatch.setattr(solver, "BLOCKED_ROWS", 10**9)
    whole = solver.solve(pb)
    monkeypatch.setattr(solver, "BLOCKED_ROWS", 1000)
    blocked = solver.solve(pb)
    assert blocked.blocked and not whole.blocked
    tol = 1e-6 if case == "collinear" else 1e-9
    np.testing.assert_allclose(blocked.phi, whole.phi, rtol=tol, atol=tol)
    np.testing.assert_allclose(blocked.covariance, whole.covariance, rtol=tol,
                               atol=tol * np.max(np.abs(whole.covariance)))
    assert blocked.chi2 == pytest.approx(whole.chi2, rel=1e-9)
    np.testing.assert_allclose(blocked.singular_values, whole.singular_values, rtol=1e-8)


@pytest.mark.parametrize("robot", ["ur5 on two planes", "puma560 on one"])
def test_fused_plane_rows_are_the_blocks_of_the_loop(robot):
    """On the numba kernel, a plane loop's normal equations come from one fused kernel
    (``kinematics.plane_normal_equations``: the distance rows directly, the z row alone for
    frame -1's plane); they equal the sums over blocks of the loop function itself."""
    if importlib.util.find_spec("numba") is None:
        pytest.skip("numba is not installed (the fused kernel is numba's)")
    rng = np.random.default_rng(4)
    if robot.startswith("ur5"):
        nominal = load_robot("ur5")
        planes = [parse_plane_option("table: z = 100"),
                  parse_plane_option("wall: point 500,0,300 normal -1,0,0")]
        sides = tuple(robot_side(nominal, p, 45.0, rng) for p in planes)
        sim = simulate_description(perturb(nominal, ErrorStd(), rng), sides, rng, random=300,
                                   plane_noise_mm=(0.25,) * 3)
        pb = assemble(nominal, Touches(theta=sim.theta_read, plane=sim.plane)).problem
    else:
        pb = PlaneProblem(model=load_model("puma560"), theta=_puma(700), fixed=("a2",))
    phi = pb.phi_bar + 1e-3 * rng.normal(size=pb.phi_bar.size)
    free, y, L = pb.free_index(), np.zeros((pb.count, 1)), np.array([0.25])
    loop = pb.loop()
    with kinematics.use_kernel("numba"):
        fused = solver.normal_equations(loop, phi, pb.theta, free, y, L)
        assert loop.normal(phi, pb.theta, y[:, 0], 128) is not None
        blocks = solver.normal_equations(solver.RowLoop(loop.g, loop.rows), phi, pb.theta,
                                         free, y, L, block=333)
    assert fused.G_all is not None and blocks.G_all is not None
    np.testing.assert_allclose(fused.G_all, blocks.G_all, rtol=1e-12,
                               atol=1e-13 * np.abs(blocks.G_all).max())
    np.testing.assert_allclose(fused.t, blocks.t, rtol=1e-11, atol=1e-12 * np.abs(blocks.t).max())
    np.testing.assert_allclose(fused.e, blocks.e, rtol=0, atol=1e-10)
    assert fused.ee == pytest.approx(blocks.ee, rel=1e-12)
    with kinematics.use_kernel("numpy"):  # the numpy kernel has no fused path
        assert loop.normal(phi, pb.theta, y[:, 0], 128) is None


def test_fused_normal_equations_over_many_kernel_blocks():
    """``plane_normal_equations`` over several chunks of several kernel blocks (5000 touches,
    chunks of 4096, blocks of ``POSE_BLOCK``, the last ones short) equals the sum over the
    rows of ``plane_distance_rows``, and ``RowLoop.distances`` (the tips alone) equals the
    rows' distances."""
    if importlib.util.find_spec("numba") is None:
        pytest.skip("numba is not installed (the fused kernel is numba's)")
    rng = np.random.default_rng(6)
    model = load_model("puma560")
    theta = np.vstack([_puma(700, seed=5) + rng.normal(0, 1e-3, (700, 6)) for _ in range(8)])
    theta = theta[:5000]
    params = model.params + 1e-3 * rng.normal(size=model.params.shape)
    normals = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    offsets = np.array([0.0, 250.0])
    dnormals = rng.normal(size=(2, 2, 3))
    plane_of = (np.arange(5000) % 3 == 0).astype(np.intp)
    y = rng.normal(0, 0.1, 5000)
    with kinematics.use_kernel("numba"):
        G, t, ee, e = kinematics.plane_normal_equations(params, theta, normals, offsets,
                                                        dnormals, plane_of, y, block=4096)
        K, e_rows = kinematics.plane_distance_rows(params, theta, normals, offsets, dnormals,
                                                   plane_of, y)
        dist = kinematics.plane_distances(params, theta, normals, offsets, plane_of)
    np.testing.assert_allclose(G, K.T @ K, rtol=1e-12, atol=1e-13 * np.abs(G).max())
    np.testing.assert_allclose(t, K.T @ e_rows, rtol=1e-11, atol=1e-12 * np.abs(t).max())
    assert np.array_equal(e, e_rows)  # the same rows, one pose at a time
    assert ee == pytest.approx(float(e_rows @ e_rows), rel=1e-13)
    np.testing.assert_allclose(dist, e_rows + y, rtol=0, atol=1e-9)


@pytest.mark.parametrize("prior", ["default prior", "no prior"])
def test_blocked_ilm_with_joint_noise_is_the_whole_fit(blocked_small, prior, monkeypatch):
    """The Gauss-Helmert iteration with joint noise (ILM), blocked: per-touch whitening and
    measurement corrections as the whole fit, the same estimates, std, chi-square,
    corrected readings, observability indices and error directions."""
    taken: list[int] = []
    inner = solver._solve_blocked_joints

    def counting(pb, **kw):
        taken.append(pb.y_bar.size)
        return inner(pb, **kw)

    monkeypatch.setattr(solver, "_solve_blocked_joints", counting)
    theta = _puma(3000)
    pb = PlaneProblem(model=load_model("puma560"), theta=theta, fixed=("a2",),
                      plane_sigma=0.25, joint_sigma=np.full(6, 1e-4),
                      prior_std=None if prior == "default prior" else
                      {nm: np.inf for nm in load_model("puma560").free_names()
                       if nm != "a2"})
    blocked = identify(pb, method="ilm")
    assert blocked_small == [] and taken == [3000]  # the joint-noise path
    solver.BLOCKED_ROWS = 10**9
    whole = identify(pb, method="ilm")
    _same_calibration(whole, blocked, rtol=1e-7)
    assert blocked.theta_corrected is not None and whole.theta_corrected is not None
    np.testing.assert_allclose(blocked.theta_corrected, whole.theta_corrected, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(blocked.normalised_residuals, whole.normalised_residuals,
                               rtol=0, atol=1e-8)
    assert len(blocked.error_directions) == len(whole.error_directions)
    for a, b in zip(whole.error_directions, blocked.error_directions, strict=True):
        assert b.singular_value == pytest.approx(a.singular_value, rel=1e-8)
        assert b.parameters == a.parameters
        # the same sign too (solver.signed_rows), from the Jacobian or its factor
        np.testing.assert_allclose(b.weights, a.weights, rtol=0, atol=1e-6)


def test_memory_estimate_of_blocked_calibrations(monkeypatch):
    """The working-memory estimate knows that plane fits above BLOCKED_ROWS touches are
    blocked (measured ~0.7 KB per touch at 1e6) and point fits never are: 1e6 plane touches
    pass the default 2 GB limit, 1e6 points are refused by it."""
    from planecal.core import limits

    monkeypatch.setenv("PLANECAL_MAX_TOUCHES", "2e6")
    assert limits.BLOCKED_ROWS == solver.BLOCKED_ROWS
    assert limits.calibration_bytes(10**6) < 2 * limits.calibration_bytes(limits.BLOCKED_ROWS)
    limits.check_touch_count(10**6, "1e6 plane touches")
    with pytest.raises(limits.InputError, match="PLANECAL_MAX_MEMORY_MB"):
        limits.check_touch_count(10**6, "1e6 points", points=True)
