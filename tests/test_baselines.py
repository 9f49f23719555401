"""Baselines of the paper's section 2 (plane equation, plane normals) and the Figure 1 example.

Thresholds (the argument). Noise sigma: 0.1 mm (2-D), 0.25 mm (PUMA). A method "fits its
own line/plane" when the RMS distance of its calibrated tips from it is below Y = 2 sigma
(a correct fit gives sigma * sqrt((m - N) / m) < sigma). The wandering X is set from the
cause, the joint-1 offset error a base-on-axis-1 method cannot identify (1 deg in 2-D,
3.44 deg for Table 3): X = half of it. The paper's method moves its normal by
|alpha0 error| ~ 0.02 deg (std 0.2 mrad), so X is over 40 times what it shows. "Within its
noise" for the paper's method: plane offset and tilt errors below 4 reported stds.
"""

import numpy as np
import pytest

from planecal.core.kinematics import tip_position
from planecal.data.simulate import TouchPlan, simulate
from planecal.errors import InputError
from planecal.studies import baselines as B
from planecal.studies.line2d import LineSetup, line_example, plot_line_example, two_link_ik

SIGMA_3D = 0.25
GAMMA1_ERR = np.radians(3.439)


@pytest.fixture(scope="module")
def sim(true, puma):
    return simulate(true, TouchPlan(), np.random.default_rng(1), nominal=puma)


@pytest.fixture(scope="module")
def comparison(true, puma, sim):
    return B.compare_methods(true, puma, sim.theta_read[:100], tip_true=sim.tip_true[:100],
                             test_theta=sim.theta_read[100:], triples="grid")


@pytest.fixture(scope="module")
def line():
    return line_example(LineSetup(), np.random.default_rng(0))


# --- helpers and contracts ------------------------------------------------------------------
def test_free_sets(puma):
    free = B.axis1_free(puma, ("a2",))
    assert len(free) == 20
    assert not {"gamma1", "d1", "d0", "alpha0"} & set(free)
    # the plane coefficients replace d0, alpha0, gamma1
    assert len(puma.free_names(("a2",))) == len(free) + 3


def _fd_check(g, phi, theta, free, eps=1e-6):
    _, K, _ = g(phi, theta)
    for i in free:
        d = np.zeros_like(phi)
        d[i] = eps
        num = (g(phi + d, theta)[0] - g(phi - d, theta)[0]) / (2 * eps)
        assert np.allclose(num, K[:, :, i], rtol=1e-5, atol=1e-6 * np.abs(num).max() + 1e-9)


def test_loop_jacobians_match_finite_differences(true, sim):
    base = B.axis1_model(true)
    free = [base.index(nm) for nm in B.axis1_free(base, ("a2",))]
    g = B._plane_equation_loop(base.params.shape)
    phi = np.r_[base.vector, 1e-3, -2e-3, 5e-4]
    _fd_check(g, phi, sim.theta_read[:10], free + [35, 36, 37])
    gn = B._normals_loop(base.params.shape, 6)
    tri = B.grid_triples(8, 12)[:5]
    th6 = sim.theta_read[np.concatenate([tri[:4], tri[1:5]], axis=1)].reshape(4, 36)
    _fd_check(lambda p, t: tuple(x * 1e-9 for x in gn(p, t)), base.vector, th6, free)
    # joint Jacobian of the normals residual
    r, _, Jq = gn(base.vector, th6)
    d = np.zeros_like(th6)
    d[:, 7] = 1e-7
    num = (gn(base.vector, th6 + d)[0] - gn(base.vector, th6 - d)[0]) / 2e-7
    assert np.allclose(num, Jq[:, :, 7], rtol=1e-4, atol=1e-6 * np.abs(num).max())


def test_plane_equation_exact_data_recovers_plane_in_encoder_frame(true, puma):
    plan = TouchPlan(plane_noise_mm=(0.0, 0.0, 0.0), joint_noise_rad=0.0, grid=(4, 6), random=0)
    s = simulate(true, plan, np.random.default_rng(3), nominal=puma)
    fit = B.fit_plane_equation(B.PlaneEquationProblem(model=puma, theta=s.theta_read,
                                                      fixed=("a2",)))
    assert fit.converged and fit.rms_distance < 1e-6
    ang, off = B.to_encoder_frame(fit.plane, 0.0).pose_error(
        B.to_encoder_frame(B.model_plane(true), true.value("gamma1")))
    assert ang < 1e-8 and abs(off) < 1e-6
    errs = [abs(fit.values[nm] - true.value(nm)) for nm in fit.free]
    assert max(errs) < 1e-6


def test_triple_selection():
    assert B.consecutive_triples(10).tolist() == [[0, 1, 2], [3, 4, 5], [6, 7, 8]]
    g = B.grid_triples(3, 4)
    assert g.shape == (6, 3) and g[0].tolist() == [0, 1, 4]
    assert B.grid_triples(8, 12, step=2).shape == (3 * 5, 3)
    r1 = B.select_triples("random", 50, rng=np.random.default_rng(5), count=7)
    r2 = B.select_triples("random", 50, rng=np.random.default_rng(5), count=7)
    assert np.array_equal(r1, r2) and all(len(set(t)) == 3 for t in r1.tolist())
    with pytest.raises(InputError, match="needs an rng"):
        B.select_triples("random", 50)
    with pytest.raises(InputError, match="grid_shape"):
        B.select_triples("grid", 50, grid_shape=(8, 12))
    with pytest.raises(InputError, match="not one of"):
        B.select_triples("nearest", 50)


def test_bad_options(puma, sim):
    with pytest.raises(InputError, match="coefficients"):
        B.fit_plane_equation(B.PlaneEquationProblem(puma, sim.theta_read, coefficients=("d",)))
    with pytest.raises(InputError, match="pairing"):
        B.fit_plane_normals(B.PlaneNormalsProblem(puma, sim.theta_read, B.grid_triples(8, 12),
                                                  ("a2",), pairing="all"))


def test_interdistance_ignores_the_base(true):
    th = np.random.default_rng(0).uniform(-1, 1, (12, 6))
    assert B.interdistance_rms(true.params, B.axis1_model(true).params, th) < 1e-9
    other = true.with_corrections({"d4": 1.0})
    assert B.interdistance_rms(true.params, other.params, th) > 0.05


# --- the 2-D example (Figure 1) ---------------------------------------------------------
def test_two_link_ik_is_exact():
    _, true = LineSetup().models()
    pts = np.column_stack([np.linspace(-300, 300, 7), np.zeros(7), np.full(7, 0.3)])
    assert np.allclose(tip_position(true.params, two_link_ik(true, pts)), pts, atol=1e-9)


def test_line_equation_wanders_paper_does_not(line):
    sigma = line.setup.noise_mm
    rms = line.extra["rms"]
    # the baseline fits its own line ...
    assert rms["baseline_from_own"] < 2 * sigma
    # ... which is turned by (about) the gamma1 error it cannot identify
    ang, _ = line.baseline_line_error
    assert ang > np.radians(0.5)
    assert rms["baseline_from_real"] > 10 * sigma
    # the paper's method: its line is the real one within its noise
    ang_p, off_p = line.paper_line_error
    assert ang_p < 1e-9  # x_0 is parallel to the line by definition
    assert abs(off_p) < 4 * line.paper.std["d0"]
    assert rms["paper_from_own"] < 2 * sigma
    assert rms["paper_from_real"] < np.hypot(2 * sigma, 4 * line.paper.std["d0"])
    # in the frame of the joint-1 zero the two approaches agree (same model family)
    enc = line.extra["line_error_encoder_frame"]
    assert abs(enc["baseline"][0] - enc["paper"][0]) < np.radians(0.01)


def test_plot_line_example(line, tmp_path):
    out = tmp_path / "fig1.png"
    plot_line_example(line, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- the PUMA comparison ----------------------------------------------------------------
def test_plane_equation_wanders_on_the_puma(comparison):
    pe, paper = comparison.row("plane_equation"), comparison.row("paper")
    assert pe.converged and pe.own_rms < 2 * SIGMA_3D
    assert pe.normal_error > 0.5 * GAMMA1_ERR
    assert pe.true_tips_rms > 40 * SIGMA_3D
    # the mechanism: in the joint-1-zero frame it is the paper's method again
    assert abs(pe.normal_error_encoder - paper.normal_error_encoder) < np.radians(0.01)
    assert abs(pe.offset_error_encoder - paper.offset_error_encoder) < 0.1
    assert abs(pe.crosscheck_rms - paper.crosscheck_rms) < 0.1


def test_paper_method_recovers_true_plane(comparison):
    paper = comparison.row("paper")
    std_alpha0, std_d0 = paper.plane_std
    assert paper.own_rms < 2 * SIGMA_3D
    assert paper.normal_error < 4 * std_alpha0
    assert abs(paper.offset_error) < 4 * std_d0
    assert paper.true_tips_rms < np.hypot(2 * SIGMA_3D, 4 * std_d0)


def test_plane_normals_wander_and_collinear_triples_break(comparison, true, puma, sim):
    pn = comparison.row("plane_normals")
    assert pn.converged and pn.own_rms < 2 * SIGMA_3D
    assert pn.normal_error > 0.5 * GAMMA1_ERR
    # consecutive grid poses lie on one grid row: collinear triples, arbitrary normals
    fit = B.fit_plane_normals(B.PlaneNormalsProblem(
        puma, sim.theta_read[:96], B.select_triples("consecutive", 96), ("a2",)))
    assert (not fit.converged) or fit.rms_distance > 5 * SIGMA_3D
