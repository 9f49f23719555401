"""Pose study and pose selection (planecal.design.poses)."""


import numpy as np
import pytest

from planecal.data.simulate import TouchPlan, true_robot
from planecal.design.benefit import benefit_lines, selection_benefit
from planecal.design.poses import (
    INDEX_NAMES,
    _swap_scores,
    greedy_d_optimal,
    pose_study,
    select,
    select_poses,
    subset_index,
    subset_singular_values,
)
from planecal.errors import PlanecalError
from planecal.identification.observability import indices


def _jacobian(rng, m=80, n=6):
    """Correlated columns with very different scales (so the column scaling matters)."""
    mix = rng.normal(size=(n, n)) + 2.0 * np.eye(n)
    return (rng.normal(size=(m, n)) @ mix) * np.logspace(-2, 2, n)


def test_subset_indices_match_observability():
    rng = np.random.default_rng(0)
    J = _jacobian(rng)
    subsets = np.array([rng.choice(80, 20, replace=False) for _ in range(7)])
    s = subset_singular_values(J, subsets)
    for k, sub in enumerate(subsets):
        ref = indices(J[sub])
        np.testing.assert_allclose(s[k], ref.singular_values, rtol=1e-9, atol=1e-12)
        for name in INDEX_NAMES:
            assert subset_index(J, sub[None], name)[0] == pytest.approx(getattr(ref, name),
                                                                        rel=1e-8)


def test_swap_screen_is_exact_for_frozen_scaling():
    """The Woodbury / determinant-lemma screen equals direct computation (frozen scaling)."""
    rng = np.random.default_rng(1)
    J = _jacobian(rng, 40, 5)
    sel = np.arange(12)
    outside = np.ones(40, bool)
    outside[sel] = False
    G = J[sel].T @ J[sel]
    w = 1 / np.sqrt(np.diag(G))
    C = G * np.outer(w, w)
    A = J * w
    gA = _swap_scores(J, sel, outside, "O4", G)
    gD = _swap_scores(J, sel, outside, "O1", G)
    Ci = np.linalg.inv(C)
    for a, j in [(20, 3), (33, 0), (15, 11)]:
        r = sel[j]
        Cn = C + np.outer(A[a], A[a]) - np.outer(A[r], A[r])
        first_a = np.diag(Ci) @ (A[a] ** 2 - A[r] ** 2)
        assert gA[a, j] + first_a == pytest.approx(np.trace(Ci) - np.trace(np.linalg.inv(Cn)),
                                                   rel=1e-8)
        first_d = np.sum(A[a] ** 2 - A[r] ** 2)
        assert gD[a, j] + first_d == pytest.approx(
            np.linalg.slogdet(Cn)[1] - np.linalg.slogdet(C)[1], rel=1e-8, abs=1e-12)
    assert np.all(np.isneginf(gA[sel]))  # members cannot be added again


@pytest.mark.parametrize("index", ["O1", "O2", "O3", "O4", "O5"])
def test_exchange_never_decreases_and_beats_random(index):
    rng = np.random.default_rng(2)
    J = _jacobian(rng, 60, 5)
    res = select(J, 10, index=index, rng=rng, start="random")
    assert res.value >= res.start_value
    assert res.swaps > 0
    assert res.value == pytest.approx(getattr(indices(J[res.indices]), index), rel=1e-9)
    assert np.unique(res.indices).size == 10
    greedy = select(J, 10, index=index)
    subsets = np.array([rng.choice(60, 10, replace=False) for _ in range(3000)])
    best_random = subset_index(J, subsets, index).max()
    assert greedy.value >= best_random
    assert greedy.value >= greedy.start_value


def test_greedy_d_optimal_beats_random_determinant():
    rng = np.random.default_rng(3)
    J = _jacobian(rng, 200, 6)
    g = greedy_d_optimal(J, 15)
    assert np.unique(g).size == 15
    rand = subset_index(J, np.array([rng.choice(200, 15, replace=False) for _ in range(500)]),
                        "O1")
    assert indices(J[g]).O1 > np.median(rand)


def test_select_rejects_bad_requests():
    J = _jacobian(np.random.default_rng(4), 30, 5)
    with pytest.raises(PlanecalError, match="count 3"):
        select(J, 3)
    with pytest.raises(PlanecalError, match="index 'O9'"):
        select(J, 10, index="O9")
    with pytest.raises(PlanecalError, match="distinct"):
        select(J, 10, start=np.zeros(10, int))
    assert select_poses(J, 10).shape == (10,)


def test_pose_study_shape_and_trend(puma):
    st = pose_study(puma, TouchPlan(), np.random.default_rng(5), candidates=800,
                    sizes=range(30, 151, 30), draws=40, grids=((5, 6), (8, 12)), grid_draws=2)
    assert st.nai.shape == (5, 40) and st.grid_nai.shape == (2, 2)
    assert st.random_at_grid.shape == (2, 40) and st.paper_nai.shape == (2,)
    assert np.all(st.nai > 0)
    med = np.median(st.nai, axis=1)
    assert med[-1] > 1.5 * med[0]  # more poses, larger NAI
    t = st.trend(np.array([30.0, 60.0, 150.0, 1e6]))
    assert np.all(np.diff(t) > 0) and st.trend.a > 0
    assert st.trend.rms_relative < 0.2
    assert st.full_nai > med[-1]  # all candidates together beat any median subset


def test_pose_study_full_size(puma):
    # the study size; its time is measured in benchmarks/run.py, not asserted here
    st = pose_study(puma, TouchPlan(), np.random.default_rng(6), grid_draws=2)
    assert st.nai.size >= 2600 and st.candidates == 5000


def test_selection_benefit_reduced(puma):
    b = selection_benefit(puma, true_robot(puma), np.random.default_rng(7), trials=20,
                          candidates=3000, workspace=500)
    assert b.nai_ratio >= 1.5
    assert np.mean(b.selected.workspace_rms) < np.mean(b.paper.workspace_rms)
    assert b.selected.converged == b.paper.converged == 20
    assert len(benefit_lines(b)) > len(b.free)


@pytest.mark.slow
def test_selection_benefit_full(puma):
    sel = select(np.random.default_rng(0).normal(size=(5000, 23)), 120)
    assert sel.value > 0
    b = selection_benefit(puma, true_robot(puma), np.random.default_rng(8), trials=100)
    assert b.nai_ratio >= 1.5
    assert np.mean(b.selected.workspace_rms) < np.mean(b.paper.workspace_rms)
    assert np.mean(b.selected.rms_error < b.paper.rms_error) > 0.7
