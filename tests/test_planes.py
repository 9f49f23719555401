"""Several planes: extra plane parameters, known separation as the scale."""

import numpy as np
import pytest

from planecal.core.kinematics import chain
from planecal.core.planes import PlaneSpec, multi_plane_loop, normal_of
from planecal.core.problem import PlaneProblem
from planecal.data.io import load_model
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.errors import IdentifiabilityError
from planecal.identification.identify import identify


def _plane_in_frame(true, row0):
    """Normal and offset, in the true robot's frame -1, of p_z = 0 of a base row ``row0``."""
    a = chain(true.params, np.zeros((1, true.n_joints)))
    b = chain(true.with_values(row0).params, np.zeros((1, true.n_joints)))
    # frame 0 is the same physical frame in both: T(-1 <- -1') = A0 A0'^-1
    R0, o0 = a.rotations[1][0], a.origins[1][0]
    R0b, o0b = b.rotations[1][0], b.origins[1][0]
    R = R0 @ R0b.T
    t = o0 - R @ o0b
    n = R[:, 2]
    return n, float(n @ t)


@pytest.fixture(scope="module")
def three_planes():
    puma = load_model("puma560")
    true = true_robot(puma, "table3")
    rng = np.random.default_rng(20)
    plan = TouchPlan(grid=(4, 6), random=16, region_mm=(-400, 400, -300, 300),
                     plane_noise_mm=(0.1, 0.1, 0.1), joint_noise_rad=5e-5)
    variants = [{}, {"d0": true.value("d0") - 100.0},
                {"alpha0": true.value("alpha0") + np.radians(12)}]
    thetas, labels, truth = [], [], []
    for k, row0 in enumerate(variants):
        sim = simulate(true.with_values(row0) if row0 else true, plan, rng, nominal=puma)
        thetas.append(sim.theta_read)
        labels.append(np.full(len(sim.theta_read), k))
        truth.append(_plane_in_frame(true, row0) if row0 else None)
    return puma, true, np.vstack(thetas), np.concatenate(labels), truth


def _specs(truth, rng, separation=None):
    n1, e1 = truth[1]
    n2, e2 = truth[2]
    tilt = rng.normal(scale=0.02, size=3)
    return (PlaneSpec("near", normal=np.array([0, 0, 1.0]), offset=e1 + 5.0, parallel=True,
                      offset_known=separation),
            PlaneSpec("tilted", normal=(n2 + tilt) / np.linalg.norm(n2 + tilt), offset=e2 - 4))


def test_multi_plane_jacobian_matches_differences(three_planes):
    puma, true, theta, labels, truth = three_planes
    specs = _specs(truth, np.random.default_rng(0))
    sel = np.concatenate([np.flatnonzero(labels == k)[:4] for k in range(3)])
    g = multi_plane_loop(puma.params.shape, labels[sel], specs)
    phi = np.concatenate([puma.vector, [0.01, -0.02, 300.0], [0.03, 0.01, -50.0]])
    _, K, Jq = g(phi, theta[sel])
    h = 1e-6
    for k in list(range(0, 35, 3)) + list(range(35, 41)):
        e = np.zeros_like(phi)
        e[k] = h
        num = (g(phi + e, theta[sel])[0] - g(phi - e, theta[sel])[0]) / (2 * h)
        np.testing.assert_allclose(K[:, :, k], num, atol=1e-5)
    for k in range(6):
        e = np.zeros_like(theta[sel])
        e[:, k] = h
        num = (g(phi, theta[sel] + e)[0] - g(phi, theta[sel] - e)[0]) / (2 * h)
        np.testing.assert_allclose(Jq[:, :, k], num, atol=1e-5)


def test_three_planes_round_trip(three_planes):
    puma, true, theta, labels, truth = three_planes
    specs = _specs(truth, np.random.default_rng(1))
    cal = identify(PlaneProblem(model=puma, theta=theta, fixed=("a2",), plane_sigma=0.1,
                                plane_of=labels, planes=specs), method="nls")
    assert "near.u" not in cal.free and "near.e" in cal.free and "tilted.v" in cal.free
    z = {nm: abs(cal.values[nm] - (true.value(nm) if "." not in nm else np.nan)) / cal.std[nm]
         for nm in cal.free if "." not in nm}
    assert max(z.values()) < 4.0
    n_est = np.array(cal.planes["tilted"]["normal"])
    ang = np.arccos(min(1.0, abs(n_est @ truth[2][0])))
    assert ang < 4 * cal.planes["tilted"]["std_normal_rad"] + 1e-6
    assert abs(cal.values["near.e"] - truth[1][1]) < 4 * cal.std["near.e"]
    assert set(cal.rms_per_plane) == {"reference", "near", "tilted"}


def test_known_separation_gives_the_scale(three_planes):
    puma, true, theta, labels, truth = three_planes
    specs = _specs(truth, np.random.default_rng(2), separation=truth[1][1])
    # a2 free: the known separation of the parallel plane fixes the scale
    cal = identify(PlaneProblem(model=puma, theta=theta, plane_sigma=0.1, plane_of=labels,
                                planes=specs), method="nls")
    assert "a2" in cal.free and "near.e" in cal.fixed
    assert abs(cal.values["a2"] - true.value("a2")) < 4 * cal.std["a2"]
    # without it, the scale is lost again and the message says so
    specs_free = _specs(truth, np.random.default_rng(2))
    with pytest.raises(IdentifiabilityError, match="scale"):
        identify(PlaneProblem(model=puma, theta=theta, plane_sigma=0.1, plane_of=labels,
                              planes=specs_free), method="nls")


def test_normal_parametrisation():
    sp = PlaneSpec("x", normal=np.array([0.3, -0.2, 0.9]), offset=0.0)
    n, du, dv = normal_of(sp, 0.1, -0.05)
    assert abs(np.linalg.norm(n) - 1) < 1e-12
    h = 1e-7
    np.testing.assert_allclose((normal_of(sp, 0.1 + h, -0.05)[0] - normal_of(sp, 0.1 - h, -0.05)[0])
                               / (2 * h), du, atol=1e-7)
