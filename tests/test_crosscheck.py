"""Cross-check by inter-point distances, the mixed parameter set, the scale-length study."""

import json
from itertools import combinations

import numpy as np
import pytest

from planecal.cli import main
from planecal.core.kinematics import tip_position
from planecal.core.problem import Touches
from planecal.data.io import save_model, write_touches
from planecal.data.pointsim import workspace_poses
from planecal.identification.crosscheck import (
    aligned_rms,
    crosscheck,
    internal_names,
    mixed_model,
)
from planecal.studies.experiment import paper_setup
from planecal.studies.scalestudy import scale_length_study, scale_study_text


@pytest.fixture(scope="module")
def theta(puma):
    return workspace_poses(puma, 120, np.random.default_rng(0))


def test_model_against_itself_is_zero(true, theta):
    cc = crosscheck(true, true, theta)
    assert cc.rms_mm == 0.0 and cc.max_mm == 0.0 and cc.pairs == 7140 and cc.poses == 120


def test_invariant_under_rigid_change_of_base(puma, true, theta):
    moved = true.with_corrections({"gamma0": 0.7, "d0": -300.0, "a0": 250.0, "alpha0": -1.1,
                                   "beta0": 0.4})
    assert crosscheck(true, moved, theta).max_mm < 1e-9
    a, b = crosscheck(puma, true, theta), crosscheck(puma, moved, theta)
    assert a.rms_mm > 1 and a.rms_mm == pytest.approx(b.rms_mm, abs=1e-9)
    assert a.max_mm == pytest.approx(b.max_mm, abs=1e-9)
    assert aligned_rms(tip_position(moved.params, theta), tip_position(true.params, theta)) < 1e-9


def test_statistics_match_a_plain_loop(puma, true, theta):
    th = theta[:9]
    pa, pb = tip_position(puma.params, th), tip_position(true.params, th)
    d = np.array([np.linalg.norm(pa[i] - pa[j]) - np.linalg.norm(pb[i] - pb[j])
                  for i, j in combinations(range(9), 2)])
    cc = crosscheck(puma, true, th, true=true)
    assert cc.pairs == 36
    assert cc.rms_mm == pytest.approx(np.sqrt(np.mean(d**2)))
    assert cc.max_mm == pytest.approx(np.max(np.abs(d)))
    assert cc.aligned_rms_b_mm < 1e-9 and cc.aligned_rms_a_mm > 1 and cc.rms_b_true_mm == 0


def test_internal_names_and_mixed_model(puma, true):
    names = internal_names(puma)
    assert names == ("a1", "alpha1", "gamma2", "a2", "alpha2", "beta2", "gamma3", "d3", "a3",
                     "alpha3", "gamma4", "d4", "a4", "alpha4", "gamma5", "d5", "a5", "alpha5")
    mixed = mixed_model(true, puma)
    for nm in puma.names:
        expect = true.value(nm) if nm in names else puma.value(nm)
        assert mixed.value(nm) == expect, nm
    assert np.array_equal(mixed_model(true, true).params, true.params)


def test_cli_crosscheck_json(tmp_path, puma, true, theta):
    a, b, data, out = (tmp_path / n for n in ("a.yaml", "b.yaml", "poses.csv", "cc.json"))
    save_model(a, puma)
    save_model(b, true)
    write_touches(data, Touches(theta=theta[:30]))
    assert main(["crosscheck", "--model", str(a), "--model", str(b), "--data", str(data),
                 "--json", str(out), "--quiet"]) == 0
    d = json.loads(out.read_text())
    ref = crosscheck(puma, true, theta[:30])
    assert d["rms_mm"] == pytest.approx(ref.rms_mm, rel=1e-6) and d["pairs"] == 435
    assert d["max_mm"] == pytest.approx(ref.max_mm, rel=1e-6)
    assert main(["crosscheck", "--model", str(a), "--model", str(b), "--mixed", "--data",
                 str(data), "--json", str(out), "--quiet"]) == 0
    mixed = crosscheck(mixed_model(puma, true), true, theta[:30])
    assert json.loads(out.read_text())["rms_mm"] == pytest.approx(mixed.rms_mm, rel=1e-6)
    assert 0 < mixed.rms_mm < ref.rms_mm  # base and probe errors of B are not in the mix
    assert main(["crosscheck", "--model", str(a), "--data", str(data)]) == 2


def test_scale_length_study_reduced(puma):
    st = scale_length_study(paper_setup(puma), np.random.default_rng(1))
    assert st.recommended == min(st.candidate_std, key=st.candidate_std.get)
    assert [c.fixed for c in st.choices] == [("a2",), ("d4",), ("a2", "d4")]
    ol = st.open_loop
    level = np.sqrt(3) * 0.1 * np.sqrt((180 - 27) / 180)
    assert 0.8 * level < ol.rms_after < 1.2 * level
    for ch in st.choices:
        assert ch.calibration.converged
        assert ch.values == {c: ol.model.value(c) for c in ch.fixed}
        assert 0.01 < ch.crosscheck_calibration.rms_mm < 2.0
    assert "recommended" in scale_study_text(st)
