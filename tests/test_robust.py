"""Outliers: a robust first pass finds gross touch errors that plain NLS absorbs."""

import numpy as np
import pytest

from planecal.core.kinematics import tip_jacobian, tip_position
from planecal.core.problem import PlaneProblem
from planecal.data.io import load_model
from planecal.data.simulate import simulate
from planecal.errors import InputError
from planecal.identification.identify import identify
from planecal.identification.robust import detect_outliers, identify_robust, outlier_dict
from planecal.studies.experiment import paper_setup


@pytest.fixture(scope="module")
def world():
    nom = load_model("puma560")
    setup = paper_setup(nom)
    sims = [simulate(setup.true, setup.plan, np.random.default_rng(s), nominal=nom)
            for s in (0, 3)]
    return nom, setup.true, sims


def inject(true, theta, rng, fraction=0.05, mm=3.0):
    """Shift the joint readings of ``fraction`` of the touches (minimum-norm joint step) so
    that the true tip moves ``mm`` off the plane, with random signs."""
    theta = theta.copy()
    m = theta.shape[0]
    k = np.sort(rng.choice(m, int(round(fraction * m)), replace=False))
    g = tip_jacobian(true.params, theta[k]).d_theta[:, 2, :]
    sign = rng.choice([-1.0, 1.0], k.size)
    theta[k] += (mm * sign / np.sum(g * g, axis=1))[:, None] * g
    return theta, k


def max_z(cal, true, sigma):
    return max(abs(cal.values[nm] - true.value(nm)) / sigma[nm] for nm in cal.free)


@pytest.mark.parametrize("case", [0, 1])
def test_gross_errors_found_and_estimates_within_3_sigma(world, case):
    """5% of 100 touches off by 3 mm (12 sigma). The robust pass flags exactly them;
    removing them puts every estimate within 3 std of the truth, where plain NLS is off by
    more than 3 std (std: the honest one, of the fit without the outliers; plain NLS's own
    std is inflated by the outliers themselves)."""
    nom, true, sims = world
    rng = np.random.default_rng(100 + case)
    theta, bad = inject(true, sims[case].theta_read[:100], rng)
    moved = tip_position(true.params, theta[bad])[:, 2] - tip_position(
        true.params, sims[case].theta_read[:100][bad])[:, 2]
    assert np.allclose(np.abs(moved), 3.0, atol=0.05)
    problem = PlaneProblem(model=nom, theta=theta, fixed=("a2",), plane_sigma=0.25)
    cal, out = identify_robust(problem, mode="remove")
    assert set(out.index.tolist()) == set(bad.tolist())
    assert out.removed and cal.poses == 95
    assert 0.18 < out.scale < 0.35
    plain = identify(problem)
    assert max_z(cal, true, cal.std) < 3.0
    assert max_z(plain, true, cal.std) > 3.0
    # the removed fit is as good as the fit of the clean data
    clean = identify(PlaneProblem(model=nom, theta=sims[case].theta_read[:100], fixed=("a2",),
                                  plane_sigma=0.25))
    assert cal.rms_after == pytest.approx(clean.rms_after, rel=0.15)
    assert plain.rms_after > 1.5 * clean.rms_after


def test_report_mode_keeps_everything_and_lists_outliers(world):
    nom, true, sims = world
    theta, bad = inject(true, sims[0].theta_read[:100], np.random.default_rng(5))
    problem = PlaneProblem(model=nom, theta=theta, fixed=("a2",), plane_sigma=0.25)
    cal, out = identify_robust(problem, mode="report")
    assert not out.removed and cal.poses == 100
    assert set(out.index.tolist()) == set(bad.tolist())
    d = outlier_dict(out, cal, theta, lines=tuple(range(2, 102)))
    assert d["mode"] == "report" and d["count"] == 5
    assert [t["line"] for t in d["touches"]] == [int(i) + 2 for i in bad]
    assert all(abs(t["normalised"]) > d["threshold"] for t in d["touches"])
    assert len(d["residuals_all_after_mm"]) == 100


def test_clean_data_has_no_outliers(world):
    nom, _, sims = world
    problem = PlaneProblem(model=nom, theta=sims[1].theta_read[:100], fixed=("a2",))
    out = detect_outliers(problem)
    assert out.count == 0
    assert np.max(np.abs(out.normalised)) < 4.0
    # the normalised residuals of clean data are roughly standard normal
    assert 0.8 < np.std(out.normalised) < 1.2


def test_huber_loss_also_finds_them(world):
    nom, true, sims = world
    theta, bad = inject(true, sims[1].theta_read[:100], np.random.default_rng(9))
    out = detect_outliers(PlaneProblem(model=nom, theta=theta, fixed=("a2",)), loss="huber")
    assert set(bad.tolist()) <= set(out.index.tolist())


def test_bad_options(world):
    nom, _, sims = world
    problem = PlaneProblem(model=nom, theta=sims[0].theta_read[:100], fixed=("a2",))
    with pytest.raises(InputError, match="loss 'l3' is not one of"):
        detect_outliers(problem, loss="l3")
    with pytest.raises(InputError, match="threshold -1 must be > 0"):
        detect_outliers(problem, threshold=-1)
    with pytest.raises(InputError, match="option outliers=drop: choose from report, remove"):
        identify_robust(problem, mode="drop")
    with pytest.raises(InputError, match="cannot determine"):
        detect_outliers(PlaneProblem(model=nom, theta=sims[0].theta_read[:10], fixed=("a2",)))
