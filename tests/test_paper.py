"""planecal paper: the reproduction report (quick mode; the full run is marked slow)."""

import json
import resource
from dataclasses import replace

import numpy as np
import pytest

from planecal.cli import main
from planecal.core.problem import PlaneProblem
from planecal.data.io import load_model
from planecal.identification.identify import identify
from planecal.output import paper_report as R
from planecal.output import posefigures
from planecal.studies import experiment
from planecal.studies import paper as P
from planecal.studies.experiment import paper_setup, run_experiment

SECTIONS = ("## Headline", "## Table 1", "## Section 5.2", "## Section 5.3",
            "## Section 5.1 and Table 2", "## Table 3", "## Table 4", "## Figure 1",
            "## Figure 3", "## Earlier approaches in 3-D", "## Per-run values")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--quick", "--out", str(out), "--seed", "5", "--quiet"]) == 0
    return out, (out / "index.md").read_text(), json.loads((out / "reproduction.json").read_text())


def test_quick_report_has_every_section_and_figure(report):
    out, text, _ = report
    for s in SECTIONS:
        assert s in text, s
    for png in ("figure1.png", "figure3.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({png})" in text
    assert "not available in this version" not in text
    # the paper's numbers are there, side by side with ours
    for paper_value in ("0.2515", "0.2774", "120.3", "134.7", "0.77", "69.63", "0.5303",
                        "58.35", "7.720e-04", "0.0677", "7.8142", "-14.331", "433.07"):
        assert paper_value in text, paper_value
    assert "frame, not the fit" in text  # the baseline finding, stated honestly


def test_report_numbers_are_the_computed_ones(report):
    _, text, js = report
    seeds = js["run_seeds"]
    assert seeds == [int(s) for s in np.random.default_rng(5).integers(0, 2**32, size=2)]
    setup = paper_setup(load_model("puma560"))
    rng = np.random.default_rng(seeds[0])
    exp = run_experiment(setup, rng)
    nls = exp.results["nls"]
    q = js["quantities"]
    assert q["rms_cal"]["runs"][0] == pytest.approx(nls.rms_after, rel=1e-9)
    assert q["rms_test"]["runs"][0] == pytest.approx(nls.rms_test, rel=1e-9)
    assert q["cond"]["runs"][0] == pytest.approx(nls.condition_number, rel=1e-9)
    # the per-run row of run 0 shows these values
    row = next(ln for ln in text.splitlines() if ln.startswith(f"| 0 | {seeds[0]} |"))
    assert f"| {nls.rms_after:.4f} | {nls.rms_test:.4f} |" in row
    # section 5.2: NLS on all 120 touches, chi-square against P - N = 97
    all120 = identify(PlaneProblem(model=setup.nominal, theta=exp.simulation.theta_read,
                                   fixed=("a2",), plane_sigma=0.25))
    assert all120.chi2_expected == 97
    assert q["nls_chi2"]["runs"][0] == pytest.approx(all120.chi2, rel=1e-6)
    assert f"{all120.chi2:.1f}" in row
    mean = np.mean(q["rms_cal"]["runs"])
    assert f"{mean:.4f} ± {np.std(q['rms_cal']['runs'], ddof=1):.4f}" in text


@pytest.fixture(scope="module")
def repro():
    return P.reproduce(np.random.default_rng(11), quick=True)


def test_reproduce_is_seeded(repro):
    again = P.reproduce(np.random.default_rng(11), quick=True)
    assert R.render(again) == R.render(repro)
    other = P.reproduce(np.random.default_rng(12), quick=True)
    assert other.run_seeds != repro.run_seeds


def test_reproduction_contents(repro):
    q = repro.quantities
    assert repro.runs == P.RUNS[True] == 2
    assert all(r.matches for r in repro.table1)
    assert len(repro.table3) == len(repro.table4) == 23
    # the simulation finds Table 3 back: gamma6 (-14.331 deg) within 1 deg in every run
    g6 = next(r for r in repro.table3 if r.name == "gamma6")
    assert np.all(np.abs(g6.nls - (-14.331)) < 1.0)
    # chi-square near its expectation, ILM expected P*C = 120
    assert 60 < q["nls_chi2"].mean < 140 and 80 < q["ilm_chi2"].mean < 170
    # baselines: the plane equation wanders by the gamma1 error (3.44 deg) but its internal
    # estimates are those of the paper's method
    bl = repro.baselines
    assert abs(bl["plane_equation"]["normal_error"].mean - 3.439) < 0.3
    assert bl["paper"]["normal_error"].mean < 0.3
    assert q["bl.equation_vs_paper"].mean < 0.2
    # Figure 1: the line baseline misses the real line by far more than the noise
    assert q["f1.baseline_real"].mean > 10 * q["f1.baseline_own"].mean


def test_quantity_differs():
    q = P.Quantity("x", "x", 1.0, np.array([0.0, 0.1, -0.1]))
    assert q.differs and q.spread == pytest.approx(0.1)
    assert not replace(q, paper=0.15).differs
    assert not replace(q, paper=None).differs
    assert "0.0000 ± 0.1000" == q.text()


def test_table1_detects_a_mismatch():
    nom = load_model("puma560")
    rows = P._table1(nom.with_values({"d0": 741.0}))
    assert not rows[0].matches and all(r.matches for r in rows[1:])


def test_figure3_absent_says_so(repro, tmp_path):
    bare = replace(repro, poses=None,
                   quantities={k: v for k, v in repro.quantities.items()
                               if not k.startswith("f3.")})
    R.write_report(bare, tmp_path)
    text = (tmp_path / "index.md").read_text()
    assert "not available in this version" in text
    assert not (tmp_path / "figure3.png").exists()


@pytest.mark.slow
def test_full_run_under_two_minutes(tmp_path):
    """The README's "< 2 min": 120 s of CPU time (one process; a loaded machine stretches
    the wall time, not this)."""
    def cpu() -> float:
        return sum(getattr(resource.getrusage(who), f) for who in (
            resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN) for f in ("ru_utime", "ru_stime"))

    t0 = cpu()
    assert main(["paper", "--out", str(tmp_path), "--quiet"]) == 0
    assert cpu() - t0 < 120
    text = (tmp_path / "index.md").read_text()
    assert "10 independent runs" in text


def test_the_report_lives_in_output_only_and_no_cli_imports():
    # the study computes, the report renders: no re-export of the report from the study
    for name in ("render", "summary", "write_report", "HEADLINE"):
        assert not hasattr(P, name), name
    for mod in (P, R, posefigures, experiment):  # library never imports CLI
        assert "planecal.cli" not in open(mod.__file__, encoding="utf-8").read(), mod.__name__
