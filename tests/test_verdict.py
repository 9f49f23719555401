"""The report's verdict: the decision (given or derived), the fit check never shown as a pass
when it is true by construction, the predicted and measured accuracy, the date of the
calibration (not of the rendering), and RESULT.json files old and new."""

from __future__ import annotations

import copy
import datetime
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from planecal.core.problem import Touches
from planecal.data.io import load_model
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.output.htmlreport import render, write_report
from planecal.output.mdhtml import markdown_html
from planecal.output.report import run_result_dict
from planecal.output.verdict import DECISIONS, chi2_check, decision, verdict_section


@pytest.fixture(scope="module")
def result():
    puma = load_model("puma560")
    true = true_robot(puma, "table3")
    sim = simulate(true, TouchPlan(grid=(4, 5), random=20), np.random.default_rng(4),
                   nominal=puma)
    run = calibrate(puma, Touches(theta=sim.theta_read),
                    CalibrationOptions(fixed=("a2",), plane_sigma=0.25))
    return json.loads(json.dumps(run_result_dict(run, {"version": "t"})))


def _verdict(res: dict) -> str:
    return re.search(r'<section id="verdict".*?</section>', render(res, {}), re.S).group(0)


def test_created_is_iso_utc_and_the_report_shows_it_not_today(result):
    created = result["created"]
    stamp = datetime.datetime.fromisoformat(created.replace("Z", "+00:00"))
    assert stamp.tzinfo is not None and stamp.utcoffset() == datetime.timedelta(0)
    old = dict(result, created="2001-02-03T04:05:06Z")
    html = render(old, {})
    assert "2001-02-03 04:05:06 UTC" in html
    assert datetime.date.today().isoformat() not in html  # the render date is not shown
    del old["created"]
    assert "not recorded" in _verdict(old)


def test_decision_derived_from_the_keys_every_result_has(result):
    assert decision(result) == {"decision": "calibrated", "derived": True,
                                "reason": decision(result)["reason"]}
    assert "better than the nominal model" in decision(result)["reason"]
    g = result["guard"]
    nominal = dict(result, guard=dict(g, action="nominal"))
    assert decision(nominal)["decision"] == "nominal"
    assert decision(dict(result, kept_nominal=True))["decision"] == "nominal"
    unfit = dict(result, did_not_fit="chi-square 9000 far above its region")
    assert decision(unfit)["decision"] == "did_not_fit"
    assert "9000" in decision(unfit)["reason"]
    assert decision(dict(result, converged=False))["decision"] == "did_not_fit"
    # cross-validation that could not run is not "kept": nothing was checked
    cv = dict(result, guard=dict(g, nominal_rms_mm=None, calibrated_rms_mm=None,
                                 note="cross-validation not possible: too few touches"))
    d = decision(cv)
    assert d["decision"] == "calibrated" and "could not run" in d["reason"]
    html = render(cv, {})
    assert "could not run" in html and "calibrated model kept" not in html
    assert 'class="v-warn"' in _verdict(cv)
    assert "not checked" in decision({k: v for k, v in result.items() if k != "guard"})[
        "reason"]


def test_decision_key_of_the_trust_check_wins(result):
    for kind, words in DECISIONS.items():
        res = dict(result, decision={"decision": kind, "reason": "Because <b>so</b>."})
        v = _verdict(res)
        assert f'data-decision="{kind}"' in v and words in v
        assert "Because &lt;b&gt;so&lt;/b&gt;." in v
    assert 'class="v-bad"' in _verdict(dict(result, decision={"decision": "refused",
                                                               "reason": "x"}))


def test_chi_square_true_by_construction_is_not_a_pass(result):
    cls, text = chi2_check(result)  # NLS with the plane noise given: a real test
    assert cls == "ok" and "inside" in text
    est = copy.deepcopy(result)
    est["settings"]["plane_sigma_estimated"] = True
    cls, text = chi2_check(est)
    assert cls != "ok" and "by construction" in text and "tests nothing" in text
    html = render(est, {})
    assert "class='ok'>chi-square" not in html and '<span class=\'ok\'>chi' not in html
    # the trust check's word wins over the settings; its unmodelled error is shown
    trusted = dict(est, trust={"verdict": "ok", "reasons": [], "chi2_by_construction": True,
                               "noise": {"plane_sigma_mm": 0.48, "estimated": True,
                                         "probe_repeatability_mm": 0.02,
                                         "unmodelled_mm": 0.4796}, "prior_conflict": []})
    cls, text = chi2_check(trusted)
    assert cls == "neutral" and "the plane noise, 0.480 mm, was estimated" in text
    assert "Unmodelled error: 0.480 mm" in text and "0.020 mm" in text
    assert chi2_check(dict(trusted, trust=dict(trusted["trust"],
                                               chi2_by_construction=False)))[0] == "ok"


def test_verdict_shows_frame_free_prediction_trust_and_span(result):
    res = dict(result, predicted_tip_std_mm=dict(
        result["predicted_tip_std_mm"], frame_free={"mean": 0.512, "max": 0.733},
        parts={"noise": 0.1, "unmodelled": 0.4, "prior": 0.2}),
        trust={"verdict": "fragile", "reasons": ["L and U moved 3 prior sigmas"],
               "chi2_by_construction": False, "noise": {},
               "prior_conflict": [{"name": "gamma3", "entry": "joint3.theta_offset",
                                   "z": 3.3, "r": 0.8, "flagged": True},
                                  {"name": "gamma4", "entry": "joint4.theta_offset",
                                   "z": 0.2, "r": 0.1, "flagged": False}]},
        touched_span={"joints": ["S", "L"], "min_deg": [-10.0, 5.0], "max_deg": [20.0, 9.5]})
    v = _verdict(res)
    assert "mean 0.512 mm, worst 0.733 mm (frame-free" in v
    assert "unmodelled 0.400 mm" in v
    assert "fragile" in v and "L and U moved 3 prior sigmas" in v
    assert "joint3.theta_offset (+3.3 prior sigmas" in v and "joint4" not in v
    assert 'class="v-warn"' in v  # calibrated, but fragile
    assert "S -10.0..20.0 deg, L 5.0..9.5 deg" in render(res, {})


def test_measured_accuracy_worse_than_nominal_and_outside_the_span_is_said(result):
    acc = {"points": ["t.csv"], "count": 10, "method": "fit",
           "nominal": {"rms_mm": 0.5, "max_mm": 0.9, "errors_mm": [0.5] * 10},
           "calibrated": {"rms_mm": 0.7, "max_mm": 1.1, "errors_mm": [0.7] * 10},
           "touched_span": {"points_outside": 3, "joints_outside": ["q2"], "margin_deg": 0.5}}
    v = _verdict(dict(result, accuracy=acc))
    assert "nominal 0.500 mm &rarr; calibrated 0.700 mm 3-D RMS" in v
    assert "worse than the nominal one" in v
    assert "3 of the 10 external points lie outside" in v and "q2" in v
    assert 'class="v-warn"' in v


def test_old_and_summarised_results_still_render(result, tmp_path):
    old = {k: v for k, v in result.items() if k not in ("created", "view3d", "guard",
                                                        "predicted_tip_std_mm")}
    old["view3d"] = {k: v for k, v in result["view3d"].items()
                     if k not in ("base_from_frame", "base_frame")}
    html = render(old, {})
    assert 'data-decision="calibrated"' in html and "reference plane's normal is up" in html
    # a very large run whose per-touch lists are summarised
    big = dict(result, residuals_after_mm={"count": 40000, "rms_mm": 0.3},
               residuals_before_mm=None, normalised_residuals={"count": 40000},
               view3d=None, guard={k: v for k, v in result["guard"].items()
                                   if not k.startswith("heldout")})
    page = write_report(big, tmp_path / "big")
    text = page.read_text()
    assert "per-touch lists were not written" in text
    assert "were not written to this RESULT.json: RMS only" in text
    assert (tmp_path / "big" / "singular_values.png").exists()


def test_held_and_not_estimated_entries_are_marked():
    rows = [{"joint": 1, "name": "S", "entry": "joint1", "convention": "modified_dh",
             "theta_offset": {"nominal": 0.0, "calibrated": 0.1, "correction": 0.1,
                              "std": 0.5, "unit": "deg", "std_unit": "mrad", "held": None},
             "d": {"nominal": 300.0, "calibrated": 302.7, "correction": 2.7, "std": 0.0,
                   "unit": "mm", "std_unit": "mm", "held": "given"},
             "a": {"nominal": 0.0, "calibrated": 0.0, "correction": 0.0, "std": 0.0,
                   "unit": "mm", "std_unit": "mm", "held": None},
             "alpha": {"nominal": 90.0, "calibrated": 90.01, "correction": 0.01, "std": 0.09,
                       "unit": "deg", "std_unit": "mrad", "not_determined": True}}]
    html = render({"method": "map", "parameters": {}, "free": [], "residuals_after_mm": [],
                   "description_table": rows}, {})
    section = re.search(r'<section id="description".*?</section>', html, re.S).group(0)
    assert "held (given)" in section and "not estimated" in section
    assert "not determined" in section
    # one unit per column: angles' correction in mrad beside their std in mrad
    assert "correction (mrad)" in section and "std (mrad)" in section
    assert f"{np.radians(0.1) * 1e3:.4f}" in section
    assert "0.0000</td><td class=\"\"><span class='mark'>not estimated" not in section


def test_markdown_page_subset():
    md = ("# Title\n\nSome **bold** `code` <x>.\n\n## Part one\n\n| a | b |\n|---|---|\n"
          "| 1 | 2 |\n\n- item\n- two\n\n![Figure](fig.png)\n")
    html = markdown_html(md, {"fig": b"\x89PNG"})
    assert "<h1>Title</h1>" in html and "<b>bold</b> <code>code</code> &lt;x&gt;." in html
    assert '<section id="part-one"><h2>Part one</h2>' in html
    assert "<th class=\"l\">a</th>" in html and "<li>two</li>" in html
    assert "data:image/png;base64," in html and html.endswith("</section>")


def test_report_generation_imports_no_scipy_stats(result, tmp_path):
    """matplotlib loads at the first figure only, scipy.stats never (it costs seconds)."""
    path = tmp_path / "r.json"
    path.write_text(json.dumps(result))
    code = ("import sys, json\n"
            "from planecal.output.htmlreport import write_report\n"
            "before = sorted(m for m in ('matplotlib', 'scipy.stats') if m in sys.modules)\n"
            f"write_report(json.load(open({str(path)!r})), {str(tmp_path / 'out')!r})\n"
            "print(json.dumps([before, 'scipy.stats' in sys.modules]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert json.loads(out) == [[], False]


def test_verdict_section_is_first(result):
    html = render(result, {})
    assert html.index("<section") == html.index('<section id="verdict"')
    assert "<meta name='viewport' content='width=device-width, initial-scale=1'>" in html
    assert verdict_section(result).startswith('<section id="verdict"')
