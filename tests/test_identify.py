"""NLS and ILM on plane touches: the same contract for both methods."""

import numpy as np
import pytest

from helpers import touches_by_newton
from planecal.core.problem import PlaneProblem, from_display
from planecal.errors import IdentifiabilityError, InputError
from planecal.identification.identify import chi2_region, identify

TABLE3 = {"d0": 5.27, "alpha0": -4.963, "gamma1": -3.439, "a1": 0.27, "alpha1": 0.021,
          "gamma2": 7.028, "alpha2": 0.104, "beta2": -0.275, "gamma3": -2.693, "d3": 1.19,
          "a3": -0.67, "alpha3": 0.04, "gamma4": -6.932, "d4": -2.03, "a4": 0.06,
          "alpha4": 0.0225, "gamma5": -1.749, "d5": -0.19, "a5": -0.01, "alpha5": 0.008,
          "gamma6": -14.331, "d6": -0.4, "a6": -0.7}


@pytest.fixture(scope="module")
def true(puma):
    return puma.with_corrections({k: from_display(k, v) for k, v in TABLE3.items()})


def _touches(true, m, seed):
    rng = np.random.default_rng(seed)
    k = 3 * m
    th0 = np.column_stack([rng.uniform(-2.4, -0.8, k), rng.uniform(-0.5, 0.5, k) + np.pi,
                           rng.uniform(-1, 1, k), rng.uniform(-2, 2, k),
                           rng.uniform(-1.5, 1.5, k), rng.uniform(-3, 3, k)])
    th = touches_by_newton(true.params, th0)
    assert len(th) >= m
    return th[:m]


def _noisy(true, theta, plane_sigma, joint_sigma, rng):
    """Exact touches moved off the plane by z noise (via joint 2), then joint noise."""
    from planecal.core.kinematics import tip_jacobian

    tj = tip_jacobian(true.params, theta)
    dz = rng.normal(scale=plane_sigma, size=len(theta))
    th = theta.copy()
    th[:, 1] += dz / tj.d_theta[:, 2, 1]  # first order is fine: the truth is what FK gives
    th_read = th + rng.normal(scale=joint_sigma, size=th.shape)
    return th, th_read


def test_noise_free_recovers_truth(puma, true):
    th = _touches(true, 100, 0)
    for method, extra in (("nls", {}), ("ilm", {"plane_sigma": 0.1,
                                                   "joint_sigma": np.full(6, 1e-4)})):
        prior = ({nm: np.inf for nm in puma.free_names(("a2",))} if method == "ilm" else None)
        cal = identify(PlaneProblem(model=puma, theta=th, fixed=("a2",), prior_std=prior,
                                    **extra), method=method)
        assert cal.converged
        err = max(abs(cal.values[nm] - true.value(nm)) for nm in cal.free)
        assert err < 1e-6, (method, err)
        assert cal.rms_after < 1e-8


def test_cost_zero_at_truth(puma, true):
    th = _touches(true, 60, 1)
    cal = identify(PlaneProblem(model=true, theta=th, fixed=("a2",)), method="nls")
    assert cal.rms_before < 1e-9 and cal.iterations <= 3


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_nls_errors_within_4_sigma(puma, true, seed):
    rng = np.random.default_rng(seed)
    th, th_read = _noisy(true, _touches(true, 100, seed), 0.25, 1e-4, rng)
    cal = identify(PlaneProblem(model=puma, theta=th_read, fixed=("a2",), plane_sigma=0.25),
                   method="nls")
    z = [abs(cal.values[nm] - true.value(nm)) / cal.std[nm] for nm in cal.free]
    assert max(z) < 4.0
    assert cal.rms_before > 10 * cal.rms_after


def test_ilm_reduces_to_nls(puma, true):
    rng = np.random.default_rng(5)
    _, th_read = _noisy(true, _touches(true, 100, 5), 0.25, 1e-4, rng)
    base = PlaneProblem(model=puma, theta=th_read, fixed=("a2",), plane_sigma=0.25)
    nls = identify(base, method="nls")
    prior = {nm: 1e5 * (2.0 if nm[0] in "ad" and not nm.startswith("alpha") else 2e-3)
             for nm in base.free}
    from dataclasses import replace

    ilm = identify(replace(base, joint_sigma=np.zeros(6), prior_std=prior), method="ilm")
    for nm in base.free:
        scale = max(abs(nls.values[nm]), nls.std[nm])
        assert abs(ilm.values[nm] - nls.values[nm]) <= 1e-6 * scale, nm
    # with sigma given, NLS and the reduced ILM agree on chi-square and its expectation
    assert ilm.chi2 == pytest.approx(nls.chi2, rel=1e-6)
    assert ilm.chi2_expected == nls.chi2_expected == 100 - 23


def test_chi2_verdict_follows_the_assumed_sigma(puma, true):
    rng = np.random.default_rng(6)
    th, th_read = _noisy(true, _touches(true, 120, 6), 0.25, 1e-4, rng)
    ok = identify(PlaneProblem(model=puma, theta=th_read, fixed=("a2",), plane_sigma=0.25,
                               joint_sigma=np.full(6, 1e-4),
                               prior_std={nm: np.inf for nm in puma.free_names(("a2",))}),
                  method="ilm")
    lo, hi = chi2_region(ok.chi2_expected)
    assert lo <= ok.chi2 <= hi and "inside" in ok.chi2_verdict
    small = identify(PlaneProblem(model=puma, theta=th_read, fixed=("a2",), plane_sigma=0.25 / 3),
                     method="nls")
    assert small.chi2 > small.chi2_region[1] and "too small" in small.chi2_verdict
    large = identify(PlaneProblem(model=puma, theta=th_read, fixed=("a2",), plane_sigma=0.75),
                     method="nls")
    assert large.chi2 < large.chi2_region[0] and "too large" in large.chi2_verdict


def test_ilm_corrected_joints_move_toward_truth(puma, true):
    rng = np.random.default_rng(7)
    th, th_read = _noisy(true, _touches(true, 100, 7), 0.02, 1e-3, rng)
    cal = identify(PlaneProblem(model=puma, theta=th_read, fixed=("a2",), plane_sigma=0.02,
                                joint_sigma=np.full(6, 1e-3),
                                prior_std={nm: np.inf for nm in puma.free_names(("a2",))}),
                   method="ilm")
    before = np.mean((th_read - th) ** 2)
    after = np.mean((cal.theta_corrected - th) ** 2)
    assert after < before


def test_rank_deficiency_names_the_scale(puma, true):
    th = _touches(true, 60, 8)
    with pytest.raises(IdentifiabilityError) as info:
        identify(PlaneProblem(model=puma, theta=th), method="nls")
    msg = str(info.value)
    assert "scale" in msg and "a2" in msg


def test_too_few_touches(puma, true):
    th = _touches(true, 10, 9)
    with pytest.raises((InputError, IdentifiabilityError), match="23|touches"):
        identify(PlaneProblem(model=puma, theta=th, fixed=("a2",)), method="nls")


def test_bad_method(puma):
    with pytest.raises(InputError, match="method 'lsq'"):
        identify(PlaneProblem(model=puma, theta=np.zeros((30, 6)), fixed=("a2",)), method="lsq")


def _plan(noise_plane, noise_joint):
    from planecal.data.simulate import TouchPlan

    s = noise_plane
    return TouchPlan(plane_noise_mm=(s, s, s), joint_noise_rad=noise_joint)


def test_simulate_calibrate_noise_free(puma):
    from planecal.data.simulate import simulate, true_robot

    true = true_robot(puma, "table3")
    sim = simulate(true, _plan(0.0, 0.0), np.random.default_rng(10), nominal=puma)
    cal = identify(PlaneProblem(model=puma, theta=sim.theta_read, fixed=("a2",)), method="nls")
    assert max(abs(cal.values[nm] - true.value(nm)) for nm in cal.free) < 1e-6


@pytest.mark.parametrize("seed", [11, 12, 13, 14])
def test_simulate_calibrate_within_4_sigma(puma, seed):
    from planecal.data.simulate import simulate, true_robot

    rng = np.random.default_rng(seed)
    true = true_robot(puma, "random", std_mm=1.0, std_deg=0.2, rng=rng)
    true = true.with_values({"a2": puma.value("a2")})
    sim = simulate(true, _plan(0.25, 1e-4), rng, nominal=puma)
    for method, kw in (("nls", {}), ("ilm", {"joint_sigma": np.full(6, 1e-4),
                                             "prior_std": {nm: np.inf for nm in
                                                           puma.free_names(("a2",))}})):
        cal = identify(PlaneProblem(model=puma, theta=sim.theta_read, fixed=("a2",),
                                    plane_sigma=0.25, **kw), method=method)
        z = {nm: abs(cal.values[nm] - true.value(nm)) / cal.std[nm] for nm in cal.free}
        assert max(z.values()) < 4.0, (method, max(z, key=z.get))
