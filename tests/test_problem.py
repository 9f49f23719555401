"""The problem types (core.problem): invariants at construction, subset(), projected_jacobian().

Property tests draw robots (random rows), poses and subsets, not only seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planecal.core.kinematics import tip_position
from planecal.core.planes import PlaneSpec
from planecal.core.problem import PlaneProblem, PointProblem, Touches, is_length
from planecal.errors import InputError

PROPERTY = settings(max_examples=25, deadline=None)


def _random_model(puma, rng):
    """A PUMA-structured robot with every non-defined parameter perturbed."""
    errs = {nm: rng.normal(scale=3.0 if is_length(nm) else 0.03) for nm in puma.free_names()}
    return puma.with_corrections(errs)


def _two_plane_problem(model, m, rng):
    theta = rng.uniform(-1.5, 1.5, (m, model.n_joints))
    spec = PlaneSpec(label="side", normal=np.array([0.0, 0.6, 0.8]), offset=100.0)
    plane_of = rng.integers(0, 2, m).astype(np.intp)
    return PlaneProblem(model=model, theta=theta, planes=(spec,), plane_of=plane_of,
                        fixed=("a2",), plane_sigma=0.25)


# --- Touches ------------------------------------------------------------------------------
def test_touches_invariants():
    th = np.zeros((4, 6))
    with pytest.raises(InputError, match="3 plane labels for 4 touches"):
        Touches(theta=th, plane=("a", "b", "c"))
    with pytest.raises(InputError, match=r"points have shape \(4, 2\)"):
        Touches(theta=th, points=np.zeros((4, 2)))
    with pytest.raises(InputError, match="2 line numbers for 4 touches"):
        Touches(theta=th, lines=(1, 2))
    with pytest.raises(InputError, match=r"\(m, n\) array"):
        Touches(theta=np.zeros(6))


@PROPERTY
@given(st.integers(1, 40), st.data())
def test_touches_subset_keeps_every_array_in_step(m, data):
    rng = np.random.default_rng(m)
    t = Touches(theta=rng.normal(size=(m, 6)), plane=tuple(f"p{i % 3}" for i in range(m)),
                pose=tuple(str(i) for i in range(m)), points=rng.normal(size=(m, 3)),
                lines=tuple(range(2, m + 2)), source="x.csv")
    mask = np.array(data.draw(st.lists(st.booleans(), min_size=m, max_size=m)), dtype=bool)
    s = t.subset(mask)
    idx = np.flatnonzero(mask)
    assert s.count == idx.size
    assert np.array_equal(s.theta, t.theta[idx]) and np.array_equal(s.points, t.points[idx])
    assert s.plane == tuple(t.plane[i] for i in idx)
    assert s.pose == tuple(t.pose[i] for i in idx)
    assert s.lines == tuple(t.lines[i] for i in idx)
    order = rng.permutation(m)
    assert t.subset(order).pose == tuple(t.pose[i] for i in order)


# --- PlaneProblem --------------------------------------------------------------------------
def test_plane_problem_invariants(puma):
    th = np.zeros((5, 6))
    spec = PlaneSpec(label="side", normal=np.array([0.0, 0.0, 1.0]), offset=10.0)
    with pytest.raises(InputError, match="the model has 6 joints"):
        PlaneProblem(model=puma, theta=np.zeros((5, 5)))
    with pytest.raises(InputError, match="finite"):
        PlaneProblem(model=puma, theta=np.full((5, 6), np.nan))
    with pytest.raises(InputError, match=r"plane_of must be \(5,\)"):
        PlaneProblem(model=puma, theta=th, planes=(spec,), plane_of=np.zeros(4, dtype=int))
    with pytest.raises(InputError, match="holds plane 2"):
        PlaneProblem(model=puma, theta=th, planes=(spec,), plane_of=np.full(5, 2))
    with pytest.raises(InputError, match="plane labels repeat"):
        PlaneProblem(model=puma, theta=th, planes=(spec, spec))
    with pytest.raises(InputError, match="not a parameter"):
        PlaneProblem(model=puma, theta=th, fixed=("a9",))
    with pytest.raises(InputError, match="finite number > 0"):
        PlaneProblem(model=puma, theta=th, plane_sigma=0.0)
    with pytest.raises(InputError, match="one per joint"):
        PlaneProblem(model=puma, theta=th, joint_sigma=np.ones(4))


@PROPERTY
@given(st.integers(0, 10_000), st.integers(8, 30), st.data())
def test_plane_subset_trims_theta_and_plane_of_together(puma, seed, m, data):
    rng = np.random.default_rng(seed)
    pb = _two_plane_problem(_random_model(puma, rng), m, rng)
    mask = np.array(data.draw(st.lists(st.booleans(), min_size=m, max_size=m)), dtype=bool)
    sub = pb.subset(mask)
    assert sub.count == int(mask.sum())
    assert np.array_equal(sub.plane_of, pb.plane_of[mask])
    # the residuals of the subset are the subset of the residuals
    g_all = pb.loop()(pb.phi_bar, pb.theta)[0][:, 0]
    g_sub = sub.loop()(sub.phi_bar, sub.theta)[0][:, 0]
    assert np.allclose(g_sub, g_all[mask])


@PROPERTY
@given(st.integers(0, 10_000))
def test_projected_jacobian_removes_the_residual_direction(puma, seed):
    """J_p is orthogonal to r, and with every length free the scale is an exact null vector
    of J_p at any point (the plane constraint is homogeneous in the lengths)."""
    rng = np.random.default_rng(seed)
    model = _random_model(puma, rng)
    theta = rng.uniform(-1.5, 1.5, (40, 6))
    pb = PlaneProblem(model=model, theta=theta)  # a2 free: the scale is not fixed
    J, r = pb.projected_jacobian()
    assert np.allclose(r, tip_position(model.params, theta)[:, 2])
    assert np.abs(r @ J).max() <= 1e-8 * np.linalg.norm(r) * np.abs(J).max()
    v = np.array([pb.phi_bar[pb.index(nm)] if is_length(nm) else 0.0 for nm in pb.free])
    assert np.linalg.norm(J @ v) <= 1e-9 * np.linalg.norm(r)


def test_solution_phi_and_labels(puma):
    pb = _two_plane_problem(puma, 10, np.random.default_rng(0))
    phi = pb.solution_phi({"d4": 500.0, "side.e": 7.0})
    assert phi[pb.index("d4")] == 500.0 and phi[pb.index("side.e")] == 7.0
    assert pb.labels == ("reference", "side")
    assert pb.length_mask(("d4", "side.u", "side.e")).tolist() == [True, False, True]


# --- PointProblem --------------------------------------------------------------------------
def test_point_problem_invariants_and_subset(puma):
    th = np.zeros((6, 6))
    with pytest.raises(InputError, match=r"expected \(6, 3\)"):
        PointProblem(model=puma, theta=th, points=np.zeros((5, 3)))
    with pytest.raises(InputError, match="instrument frame"):
        PointProblem(model=puma, theta=th, points=np.zeros((6, 3)), fixed=("d0",))
    with pytest.raises(InputError, match="both test_theta and test_points"):
        PointProblem(model=puma, theta=th, points=np.zeros((6, 3)), test_theta=th)
    pts = np.arange(18.0).reshape(6, 3)
    sub = PointProblem(model=puma, theta=th, points=pts).subset([4, 1])
    assert np.array_equal(sub.points, pts[[4, 1]]) and sub.count == 2
