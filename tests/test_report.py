"""The HTML report: self-contained, complete, rebuilt from RESULT.json alone."""

import base64
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import cpubound
from planecal.cli import main
from planecal.core.kinematics import tip_jacobian
from planecal.core.problem import Touches
from planecal.data.io import load_model, write_touches
from planecal.data.simulate import simulate
from planecal.output.htmlreport import high_correlations, render
from planecal.studies.experiment import paper_setup

CHROMIUM = Path("/usr/bin/chromium")
PNGS = ("plane_distance", "residual_histogram", "normal_probability", "singular_values")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """calibrate --report on simulated touches with two gross outliers, --outliers remove."""
    d = tmp_path_factory.mktemp("report")
    nom = load_model("puma560")
    setup = paper_setup(nom)
    sim = simulate(setup.true, setup.plan, np.random.default_rng(11), nominal=nom)
    theta = sim.theta_read.copy()
    k = [7, 60]  # 4 mm off the plane (minimum-norm joint step): lines 9 and 62
    g = tip_jacobian(setup.true.params, theta[k]).d_theta[:, 2, :]
    theta[k] += (4.0 / np.sum(g * g, axis=1))[:, None] * g
    write_touches(d / "touches.csv", Touches(theta=theta[:100]))
    write_touches(d / "test.csv", Touches(theta=theta[100:]))
    argv = ["calibrate", "--robot", "puma560", "--data", str(d / "touches.csv"), "--fix", "a2",
            "--plane-noise-mm", "0.25", "--test", str(d / "test.csv"), "--out",
            str(d / "RESULT.json"), "--report", str(d / "rep"), "--outliers", "remove",
            "--quiet"]
    assert main(argv) == 0
    return d


def test_result_json_carries_what_the_report_needs(run_dir):
    doc = json.loads((run_dir / "RESULT.json").read_text())
    for key in ("parameters", "corrections", "std", "std_mrad", "nominal", "free", "fixed",
                "residuals_before_mm", "residuals_after_mm", "residuals_test_mm",
                "residuals_test_before_mm", "normalised_residuals", "singular_values",
                "observability", "correlation", "chi2_verdict", "command", "version",
                "data", "test", "outliers", "warnings"):
        assert key in doc, key
    assert len(doc["residuals_test_mm"]) == len(doc["residuals_test_before_mm"]) == 20
    out = doc["outliers"]
    assert out["removed"] and {t["line"] for t in out["touches"]} == {9, 62}
    assert doc["poses"] == 98
    assert any("2 outlying touch(es)" in w and "removed" in w for w in doc["warnings"])
    nm = doc["free"][0]
    assert doc["nominal"][nm] == pytest.approx(doc["parameters"][nm] - doc["corrections"][nm])


def test_report_files_and_content(run_dir):
    rep = run_dir / "rep"
    assert sorted(p.name for p in rep.iterdir()) == sorted(
        ["report.html"] + [f"{n}.png" for n in PNGS])
    html = (rep / "report.html").read_text()
    for png in PNGS:
        raw = (rep / f"{png}.png").read_bytes()
        assert raw.startswith(b"\x89PNG")
        assert base64.b64encode(raw).decode() in html  # the same image, embedded
    assert not re.search(r"(src|href)=[\"'](https?:)?//", html)  # no CDN, no network
    # the only scripts are the inline 3-D view and its JSON data, no src
    assert re.findall(r"<script[^>]*>", html) == [
        '<script type="application/json" id="view3d-data">', "<script>"]
    doc = json.loads((run_dir / "RESULT.json").read_text())
    assert doc["command"] in html.replace("&#x27;", "'")
    assert f"planecal {doc['version']}" in html
    for title in ("Calibrated parameters (identification model)", "Plane distance per pose",
                  "Residuals", "Outliers", "Observability", "Correlations above 0.9",
                  "Chi-square verdict"):
        assert title in html
    assert doc["chi2_verdict"] in html
    assert doc["data"]["sha256"] in html
    # model table: gamma6 correction in mrad
    g6 = doc["corrections"]["gamma6"]
    assert f"{np.radians(g6) * 1e3:.4f}" in html
    # the outliers are listed with their file lines, marked as removed
    assert re.search(r"<b>2 outlier\(s\)</b>, <b>removed</b>", html)
    assert "<td class=\"\">9</td>" in html and "<td class=\"\">62</td>" in html


def test_high_correlations_from_matrix():
    doc = {"correlation": {"names": ["a", "b", "c"],
                           "matrix": [[1, 0.95, -0.91], [0.95, 1, 0.2], [-0.91, 0.2, 1]]}}
    assert high_correlations(doc) == [("a", "b", 0.95), ("a", "c", -0.91)]
    assert high_correlations({}) == []


def test_report_command_rebuilds_from_json(run_dir, tmp_path, capsys):
    src = tmp_path / "RESULT.json"
    shutil.copy(run_dir / "RESULT.json", src)
    assert main(["report", str(src)]) == 0
    assert (tmp_path / "report.html").exists()
    a = (tmp_path / "report.html").read_text()
    b = (run_dir / "rep" / "report.html").read_text()
    assert len(a) == pytest.approx(len(b), rel=0.02)  # same report (PNG bytes may differ)
    assert main(["report", str(src), "--out", str(tmp_path / "r2"), "--quiet"]) == 0
    assert (tmp_path / "r2" / "singular_values.png").exists()


def test_render_degrades_on_a_minimal_result():
    html = render({"method": "nls", "parameters": {}, "free": [], "residuals_after_mm": []},
                  {})
    assert "not available in this result" in html
    assert "chi-square not computed" in html


@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs /usr/bin/chromium")
def test_report_renders_in_headless_chromium(run_dir, tmp_path):
    shot = tmp_path / "shot.png"
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}",
           "--window-size=1200,3000", (run_dir / "rep" / "report.html").as_uri()]
    cpubound.run(cmd, cpu_limit=120)  # a hang bound in CPU, not wall, time
    assert shot.exists() and shot.stat().st_size > 50_000
    import matplotlib.image

    img = matplotlib.image.imread(str(shot))
    assert img.shape[:2] == (3000, 1200)
    # not a blank page: a good share of non-white pixels (text, tables, figures)
    nonwhite = np.mean(np.any(img[..., :3] < 0.9, axis=-1))
    assert nonwhite > 0.05
