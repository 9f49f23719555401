import numpy as np
import pytest

from planecal.core.kinematics import chain, tip_jacobian, tip_position
from planecal.core.model import Model, parse_name
from planecal.errors import IdentifiabilityError
from planecal.identification.observability import (
    auto_fix,
    column_scaled,
    identifiability,
    indices,
    parameter_std,
)


def _solve_joint(f, theta, k):
    """Set joint k (0-based) so that f(theta) = 0, for f = A cos + B sin + C in that joint
    (true for any coordinate of a point moved by one revolute joint). Drops the poses
    without a solution. Joint limits are ignored: these are rank-structure tests."""
    th = theta.copy()
    vals = []
    for v in (0.0, np.pi / 2, np.pi):
        th[:, k] = v
        vals.append(f(th))
    c = (vals[0] + vals[2]) / 2
    a, b = (vals[0] - vals[2]) / 2, vals[1] - c
    r = np.hypot(a, b)
    ok = r > np.abs(c)
    th[:, k] = np.arctan2(b, a) + np.arccos(np.clip(-c / np.where(ok, r, 1.0), -1, 1))
    return th[ok]


def plane_touches(model, theta, joint=1, m=200):
    """Touches of the plane z_-1 = 0: solve joint ``joint`` for p_z = 0."""
    th = _solve_joint(lambda t: tip_position(model.params, t)[:, 2], theta, joint)[:m]
    assert len(th) >= min(m, 100)
    np.testing.assert_allclose(tip_position(model.params, th)[:, 2], 0.0, atol=1e-9)
    return th


def plane_jacobian(model, theta, fixed=()):
    free = model.free_names(fixed)
    idx = [model.index(nm) for nm in free]
    J = tip_jacobian(model.params, theta).d_params[:, 2, idx]
    return J, free, model.vector[idx]


@pytest.fixture(scope="module")
def theta0():
    return np.random.default_rng(7).uniform(-np.pi, np.pi, (2500, 6))


# -- indices ------------------------------------------------------------------------------


def test_column_scaled_unit_columns_and_zero_column():
    J = np.array([[2.0, 3.0, 0.0], [0.0, 4.0, 0.0], [0.0, 0.0, 1e-20]])
    Js, norms = column_scaled(J)
    np.testing.assert_allclose(norms, [2.0, 5.0, 1e-20])
    np.testing.assert_allclose(Js[:, :2], [[1.0, 0.6], [0.0, 0.8], [0.0, 0.0]])
    assert np.all(Js[:, 2] == 0.0)  # round-off column counts as zero


def test_indices_hand_computed():
    # unit columns (1,0,0) and (0.6,0.8,0): Gram [[1, .6], [.6, 1]], so s^2 = 1.6 and 0.4
    J = np.array([[2.0, 3.0], [0.0, 4.0], [0.0, 0.0]])
    ind = indices(J)
    s1, s2 = np.sqrt(1.6), np.sqrt(0.4)
    np.testing.assert_allclose(ind.singular_values, [s1, s2])
    assert ind.O1 == pytest.approx(np.sqrt(s1 * s2) / np.sqrt(3))  # = sqrt(0.8 / 3)
    assert ind.O2 == pytest.approx(0.5)
    assert ind.O3 == pytest.approx(s2)
    assert ind.O4 == pytest.approx(0.4 / s1)
    assert ind.O5 == pytest.approx(1 / (1 / s1 + 1 / s2))
    assert ind.A_optimality == pytest.approx(0.32)  # 1 / (1/1.6 + 1/0.4)
    assert ind.condition_number == pytest.approx(2.0)
    assert list(ind.as_dict()) == ["O1", "O2", "O3", "O4", "O5", "A_optimality"]
    # scaled=True takes the matrix as it is: s^2 of [[2,3],[0,4]] are the roots of
    # x^2 - 29 x + 64
    raw = indices(J, scaled=True)
    np.testing.assert_allclose(raw.singular_values**2, sorted(np.roots([1, -29, 64]))[::-1])


def test_indices_rank_deficient_and_too_few_rows():
    ind = indices(np.array([[1.0, 2.0], [2.0, 4.0]]))  # parallel columns
    assert ind.O3 == pytest.approx(0.0, abs=1e-12) and ind.O4 == pytest.approx(0.0, abs=1e-12)
    short = indices(np.array([[1.0, 2.0, 3.0]]))  # m = 1 < N = 3: zero-padded
    assert short.singular_values.shape == (3,)
    assert short.O1 == 0.0 and short.O5 == 0.0 and short.A_optimality == 0.0
    assert short.condition_number == np.inf


def test_parameter_std_matches_inverse():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(40, 4)) * [1.0, 10.0, 100.0, 0.1]
    expect = 0.3 * np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    np.testing.assert_allclose(parameter_std(J, 0.3), expect, rtol=1e-9)
    J[:, 2] = 0.0
    std = parameter_std(J, 0.3)
    assert std[2] == np.inf and np.all(np.isfinite(std[[0, 1, 3]]))


# -- identifiability on the PUMA ----------------------------------------------------------


def test_scale_is_a_null_direction_only_on_the_plane(puma, theta0):
    # p is homogeneous of degree 1 in the lengths: J @ lengths = p_z, zero only on the plane
    J, free, vals = plane_jacobian(puma, theta0[:200])
    assert identifiability(J, free, values=vals).ok
    J, free, vals = plane_jacobian(puma, plane_touches(puma, theta0))
    ident = identifiability(J, free, values=vals, sigma=0.1)
    assert len(free) == 24 and ident.rank == 23 and not ident.ok
    (d,) = ident.null_directions
    assert d.kind == "scale"
    assert {"d0", "a2", "d4"} <= set(d.parameters)
    assert "option fixed=a2" in d.advice and "scale" in ident.message()


def test_a2_fixed_is_full_rank(puma, theta0):
    J, free, vals = plane_jacobian(puma, plane_touches(puma, theta0), ("a2",))
    ident = identifiability(J, free, values=vals, sigma=0.1)
    assert len(free) == 23 and ident.rank == 23 and ident.ok
    assert len(ident.weak_directions) == 3
    assert ident.weak_directions[0].singular_value == pytest.approx(ident.singular_values[-1])
    assert "identifiable" in ident.message()


def test_gamma6_when_probe_always_normal_to_plane(puma, theta0):
    # Nominal PUMA: z5 in frame 3 is (cos t4 sin t5, sin t4 sin t5, cos t5), and with z5 = -n
    # the tip is at height o4_z - d6. Solve joint 2 for o4_z = d6, then t4, t5 for z5 = -n.
    P = puma.params
    th = _solve_joint(lambda t: chain(P, t).origins[5][:, 2] - P[6, 1], theta0, 1)[:200]
    target = np.einsum("mji,j->mi", chain(P, th).rotations[4], [0.0, 0.0, -1.0])
    th[:, 4] = np.arccos(np.clip(target[:, 2], -1, 1))
    th[:, 3] = np.arctan2(target[:, 1], target[:, 0])
    ch = chain(P, th)
    np.testing.assert_allclose(ch.rotations[6][:, :, 2], np.tile([0, 0, -1.0], (len(th), 1)),
                               atol=1e-12)
    np.testing.assert_allclose(ch.tip[:, 2], 0.0, atol=1e-9)
    J, free, vals = plane_jacobian(puma, th, ("a2",))
    ident = identifiability(J, free, values=vals, sigma=0.1)
    singles = {d.parameters[0] for d in ident.null_directions if d.kind == "single"}
    # gamma6 and a6 move the tip in the plane; so do d5 and a5 (z4 and x5 are both normal to
    # z5); the probe length d6 is then indistinguishable from the plane distance d0.
    assert singles == {"gamma6", "a6", "d5", "a5"}
    (comb,) = [d for d in ident.null_directions if d.kind == "combination"]
    assert set(comb.parameters) == {"d0", "d6"}
    assert ident.rank == 18 and "gamma6" in ident.message()


def test_gamma6_without_probe_offset(puma, theta0):
    model = puma.with_values({"a6": 0.0})  # tip on axis 6: joint 6 cannot move it
    J, free, vals = plane_jacobian(model, plane_touches(model, theta0), ("a2",))
    ident = identifiability(J, free, values=vals)
    assert any(d.kind == "single" and d.parameters == ("gamma6",) for d in ident.null_directions)
    assert "option fixed=gamma6" in ident.message()


@pytest.mark.parametrize("joint", [4, 5, 6])
def test_frozen_wrist_joint_merges_its_neighbour_rows(puma, theta0, joint):
    # A joint that never moves merges the rigid transforms on either side: its 4 row
    # parameters are lost, and only rows joint-1..joint+1 are involved.
    th = theta0.copy()
    th[:, joint - 1] = 0.7
    J, free, vals = plane_jacobian(puma, plane_touches(puma, th), ("a2",))
    ident = identifiability(J, free, values=vals, sigma=0.1)
    assert ident.rank == 23 - 4
    involved = np.abs(ident.null_space).max(axis=1) > 1e-6
    rows = {parse_name(free[k])[1] for k in np.flatnonzero(involved)}
    assert rows <= {joint - 1, joint, joint + 1}
    assert all(d.kind != "scale" for d in ident.null_directions)
    for d in ident.null_directions:
        assert {parse_name(p)[1] for p in d.parameters} <= {joint - 1, joint, joint + 1}
        assert d.parameters[0] in ident.message()


def test_whole_wrist_frozen(puma, theta0):
    th = theta0.copy()
    th[:, 3:] = [0.3, 0.7, -0.4]
    J, free, vals = plane_jacobian(puma, plane_touches(puma, th), ("a2",))
    ident = identifiability(J, free, values=vals, sigma=0.1)
    assert ident.rank <= 23 - 8
    rows = {parse_name(free[k])[1]
            for k in np.flatnonzero(np.abs(ident.null_space).max(axis=1) > 1e-6)}
    assert rows <= {3, 4, 5, 6}


def test_too_few_poses(puma, theta0):
    th = plane_touches(puma, theta0)[:15]
    J, free, vals = plane_jacobian(puma, th, ("a2",))
    ident = identifiability(J, free, values=vals, sigma=0.1)
    assert ident.rank == 15 and len(ident.null_directions) == 23 - 15
    assert ident.message().startswith("Only 15 touch rows for 23 free parameters")


def _axis1_normal_model(puma, alpha0):
    params = puma.params.copy()
    params[0, 3] = alpha0  # dh base row with alpha0 ~ 0: axis 1 along the plane normal
    return Model(name="axis1-normal", params=params, conventions=puma.conventions)


def test_gamma1_when_axis1_normal_to_plane(puma, theta0):
    model = _axis1_normal_model(puma, 0.0)
    J, free, vals = plane_jacobian(model, plane_touches(model, theta0), ("a2",))
    ident = identifiability(J, free, values=vals, sigma=0.1)
    # rotation about the normal (gamma1) and the in-plane shifts a1 and d3 (x1 and z2 are
    # parallel to the plane) cannot be seen
    assert {d.parameters for d in ident.null_directions} == {("gamma1",), ("a1",), ("d3",)}
    assert all(d.kind == "single" for d in ident.null_directions)
    assert "gamma1" in ident.message() and "option fixed=gamma1" in ident.message()


def test_noise_based_tolerance(puma, theta0):
    # axis 1 1e-6 rad off the normal: gamma1 has a tiny but non-round-off column. Its
    # predicted std with sigma = 0.1 mm is many rad, so it is undeterminable; without sigma
    # (relative tolerance only) or with a tiny sigma it counts as determined.
    model = _axis1_normal_model(puma, 1e-6)
    J, free, vals = plane_jacobian(model, plane_touches(model, theta0), ("a2",))
    loose = identifiability(J, free, values=vals)
    noisy = identifiability(J, free, values=vals, sigma=0.1)
    exact = identifiability(J, free, values=vals, sigma=1e-9)
    assert loose.rank == exact.rank == noisy.rank + 1
    (extra,) = [d for d in noisy.null_directions if d.parameters == ("gamma1",)]
    assert extra.predicted_std > 1.0  # rad
    assert ("gamma1",) not in {d.parameters for d in loose.null_directions}
    # 1e-3 rad off: every parameter is determinable at 0.1 mm
    model = _axis1_normal_model(puma, 1e-3)
    J, free, vals = plane_jacobian(model, plane_touches(model, theta0), ("a2",))
    assert identifiability(J, free, values=vals, sigma=0.1).ok


# -- auto_fix -----------------------------------------------------------------------------


def test_auto_fix_scale_fixes_one_link_length(puma, theta0):
    J, free, vals = plane_jacobian(puma, plane_touches(puma, theta0))
    fixed, reasons = auto_fix(J, free, values=vals, sigma=0.1)
    assert len(fixed) == 1 and len(reasons) == 1
    (name,) = fixed
    kind, row = parse_name(name)
    assert kind in ("a", "d") and 0 < row < 6  # a robot link, not the plane or the probe
    # the stated rule: the candidate whose fixing gives the largest O4
    cands = [nm for nm, v in zip(free, vals, strict=True)
             if nm[0] in "ad" and not nm.startswith("alpha") and 0 < parse_name(nm)[1] < 6
             and v != 0]
    o4 = {nm: indices(np.delete(J, free.index(nm), axis=1)).O4 for nm in cands}
    assert name == max(o4, key=o4.get)
    assert name in reasons[0] and "scale" in reasons[0]
    keep = [k for k, nm in enumerate(free) if nm != name]
    assert identifiability(J[:, keep], tuple(free[k] for k in keep), values=vals[keep],
                           sigma=0.1).ok
    fixed2, _ = auto_fix(J, free, values=vals, sigma=0.1, protect=(name,))
    assert len(fixed2) == 1 and fixed2[0] != name


@pytest.mark.parametrize("case", ["ok", "frozen6", "axis1", "few"])
def test_auto_fix_leaves_full_rank(puma, theta0, case):
    model, th, fixed = puma, theta0, ("a2",)
    if case == "frozen6":
        th = theta0.copy()
        th[:, 5] = 0.7
    if case == "axis1":
        model = _axis1_normal_model(puma, 0.0)
    th = plane_touches(model, th)
    if case == "few":
        th = th[:18]
    J, free, vals = plane_jacobian(model, th, fixed)
    before = identifiability(J, free, values=vals, sigma=0.1)
    chosen, reasons = auto_fix(J, free, values=vals, sigma=0.1)
    assert len(chosen) == len(free) - before.rank == len(reasons)  # minimal
    keep = [k for k, nm in enumerate(free) if nm not in chosen]
    after = identifiability(J[:, keep], tuple(free[k] for k in keep), values=vals[keep],
                            sigma=0.1)
    assert after.ok
    if case == "axis1":
        assert set(chosen) == {"gamma1", "a1", "d3"}


def test_auto_fix_refuses_protected_direction(puma, theta0):
    model = _axis1_normal_model(puma, 0.0)
    J, free, vals = plane_jacobian(model, plane_touches(model, theta0), ("a2",))
    with pytest.raises(IdentifiabilityError, match="protected parameters"):
        auto_fix(J, free, values=vals, protect=("gamma1",))


def test_unit_column_singular_values_equal_the_svd():
    """The Gram shortcut gives the unit-column SVD's values to ~eps cond^2 where it is used
    (cond < GRAM_COND_LIMIT) and falls back to the SVD beyond (cond 1e5 here: exact to
    rounding)."""
    from planecal.identification.observability import (
        GRAM_COND_LIMIT,
        unit_column_singular_values,
    )

    rng = np.random.default_rng(4)
    for cond in (3.0, 300.0, 5e3, 1e5):
        U, _ = np.linalg.qr(rng.normal(size=(400, 12)))
        V, _ = np.linalg.qr(rng.normal(size=(12, 12)))
        D = (U * np.geomspace(1.0, 1.0 / cond, 12)) @ V.T
        D = D * rng.uniform(0.1, 1e3, 12)  # columns of any scale
        Dn = D / np.linalg.norm(D, axis=0)
        want = np.linalg.svd(Dn, compute_uv=False)
        got = unit_column_singular_values(D)
        assert got.shape == want.shape
        if want[0] / want[-1] < GRAM_COND_LIMIT:
            rtol = max(1e-12, 10 * np.finfo(float).eps * cond**2)  # 2.8e-8 at 5e3
        else:
            rtol = 1e-12
        np.testing.assert_allclose(got, want, rtol=rtol)
    D = rng.normal(size=(50, 4))
    D[:, 2] = 0.0  # a zero column: the SVD path, a zero singular value
    assert unit_column_singular_values(D)[-1] == 0.0
