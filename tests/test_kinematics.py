import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planecal.core.kinematics import chain, rotation_error, tip_jacobian, tip_position
from planecal.data.io import load_model


def test_fk_hand_computed_zero_pose(puma):
    # Worked by hand from Table 1 at theta = 0 (see the module docstring):
    # o2 = (431.8, 0, 740), o3 = o2 - 20.32 x + 149.09 z, o4 = o3 + 433.07 z3,
    # tip = o5 - 12 x5 + 175.25 z5 with z3 = z5 = (0, -1, 0).
    p = tip_position(puma.params, np.zeros((1, 6)))
    np.testing.assert_allclose(p[0], [399.48, -608.32, 889.09], atol=1e-9)


def test_fk_single_joint_rotation(puma):
    # Joint 1 rotates about z0 = (0, -1, 0) through o0 = (0, 0, 740).
    th = np.zeros((1, 6))
    th[0, 0] = np.pi / 2
    p0 = tip_position(puma.params, np.zeros((1, 6)))[0] - [0, 0, 740]
    p1 = tip_position(puma.params, th)[0] - [0, 0, 740]
    # rotation by +90 deg about -y maps (x, y, z) -> (-z, y, x)
    np.testing.assert_allclose(p1, [-p0[2], p0[1], p0[0]], atol=1e-9)


def _random_params(rng, puma):
    return puma.params + rng.normal(scale=[0.05, 5, 5, 0.05, 0.05], size=puma.params.shape)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_jacobians_match_central_differences(seed):
    rng = np.random.default_rng(seed)
    puma = load_model("puma560")
    params = _random_params(rng, puma)
    theta = rng.uniform(-np.pi, np.pi, size=(5, 6))
    tj = tip_jacobian(params, theta)
    h = 1e-6
    flat = params.ravel()
    for k in range(flat.size):
        e = np.zeros_like(flat)
        e[k] = h
        num = (tip_position((flat + e).reshape(params.shape), theta)
               - tip_position((flat - e).reshape(params.shape), theta)) / (2 * h)
        np.testing.assert_allclose(tj.d_params[:, :, k], num, atol=2e-5, rtol=1e-6)
    for k in range(6):
        e = np.zeros_like(theta)
        e[:, k] = h
        num = (tip_position(params, theta + e) - tip_position(params, theta - e)) / (2 * h)
        np.testing.assert_allclose(tj.d_theta[:, :, k], num, atol=2e-5, rtol=1e-6)


def test_rotations_orthonormal_and_error_zero_at_equality(puma):
    rng = np.random.default_rng(1)
    theta = rng.uniform(-3, 3, size=(50, 6))
    ch = chain(_random_params(rng, puma), theta)
    r = ch.tip_rotation
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-12)
    assert np.abs(rotation_error(r, r)).max() < 1e-15


def test_vectorised_equals_per_pose(puma):
    rng = np.random.default_rng(2)
    theta = rng.uniform(-3, 3, size=(20, 6))
    all_at_once = tip_position(puma.params, theta)
    one_by_one = np.array([tip_position(puma.params, t[None])[0] for t in theta])
    np.testing.assert_allclose(all_at_once, one_by_one, atol=1e-12)
