"""The three pages a colleague is handed, read in headless Chromium at 1280 px and 400 px.

The Motoman report with the visible Leica points (``calibrate --points``), the demo's
report and the paper's page: the verdict section comes first and names the decision, no
console errors, no sideways scrolling on a 400 px phone, and the 3-D canvas has drawn
pixels at the device pixel ratio. Plus what the pages rest on: RESULT.json ``created`` and
``accuracy`` (the same numbers as ``planecal accuracy``), the base frame of the 3-D view.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from browser import CHROMIUM, KEY_ROTATES, PAGE_CHECKS, Browser
from planecal.cli import main
from planecal.output.verdict import DECISIONS

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motoman"
LEICA = DATA / "leica"
RUN1 = [DATA / f"{p}_{k}_run1.csv" for p in ("wall", "table_high", "table_low")
        for k in ("grid", "spin")]
VISIBLE = [LEICA / f"{p}_grid_run{r}_leica.csv" for p in ("table_high", "wall") for r in (1, 2)]
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason="needs ../shared/data/motoman "
                                "(the real Motoman touches and Leica points)")
needs_chromium = pytest.mark.skipif(not CHROMIUM.exists(), reason="needs /usr/bin/chromium "
                                    "(apt-get install chromium; .ci/run does)")


@pytest.fixture(scope="module")
def motoman(tmp_path_factory):
    if not DATA.is_dir():
        pytest.skip("needs ../shared/data/motoman")
    d = tmp_path_factory.mktemp("motoman")
    argv = ["calibrate", "--robot", "motoman_right", "--reference-plane", "wall", "--auto-fix",
            "--data", ",".join(map(str, RUN1)), "--points", ",".join(map(str, VISIBLE)),
            "--out", str(d / "RESULT.json"), "--report", str(d / "rep"),
            "--export", str(d / "cal.yaml"), "--quiet"]
    assert main(argv) == 0
    return d


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    d = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(d), "--quiet"]) == 0
    return d


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    d = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--quick", "--out", str(d), "--seed", "3", "--quiet"]) == 0
    return d


@needs_data
def test_motoman_result_has_created_and_the_measured_accuracy(motoman, capsys):
    doc = json.loads((motoman / "RESULT.json").read_text())
    created = doc["created"]
    assert len(created) == 20 and created[10] == "T" and created.endswith("Z")
    html = (motoman / "rep" / "report.html").read_text()
    assert created.replace("T", " ").replace("Z", " UTC") in html
    acc = doc["accuracy"]
    assert acc["count"] == 98 and not acc["used_by_calibration"]
    assert len(acc["nominal"]["errors_mm"]) == 98
    # the same numbers as planecal accuracy on the exported model
    out = motoman / "acc.json"
    assert main(["accuracy", "--robot", "motoman_right", "--model", str(motoman / "cal.yaml"),
                 "--points", ",".join(map(str, VISIBLE)), "--out", str(out), "--quiet"]) == 0
    models = json.loads(out.read_text())["models"]
    nominal = next(v for k, v in models.items() if k.startswith("nominal"))
    calibrated = models[str(motoman / "cal.yaml")]
    assert acc["nominal"]["rms_mm"] == pytest.approx(nominal["rms_mm"], abs=1e-6)
    assert acc["calibrated"]["rms_mm"] == pytest.approx(calibrated["rms_mm"], abs=1e-5)
    errors = np.linalg.norm(np.array(calibrated["residuals_mm"]), axis=1)
    np.testing.assert_allclose(acc["calibrated"]["errors_mm"], errors, atol=1e-4)
    # the README's headline real result, now in the report
    assert acc["calibrated"]["rms_mm"] < acc["nominal"]["rms_mm"]
    assert f"{acc['nominal']['rms_mm']:.3f} mm &rarr; calibrated " \
           f"{acc['calibrated']['rms_mm']:.3f} mm" in html
    # the visible grids are the touched poses: inside the touched span
    assert acc["touched_span"]["points_outside"] == 0
    # per-touch held-out residuals of the guard: their RMS is the guard's
    g = doc["guard"]
    for key, rms in (("heldout_nominal_mm", "nominal_rms_mm"),
                     ("heldout_calibrated_mm", "calibrated_rms_mm")):
        assert len(g[key]) == doc["poses"]
        assert np.sqrt(np.mean(np.square(g[key]))) == pytest.approx(g[rms], rel=1e-5)


@needs_data
def test_motoman_view_is_drawn_with_gravity_up(motoman):
    """The tables lie flat and the wall stands upright in the base frame of the view."""
    v = json.loads((motoman / "RESULT.json").read_text())["view3d"]
    T = np.array(v["base_from_frame"])
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
    up = {p["label"]: abs((T[:3, :3] @ np.array(p["normal"]))[2]) for p in v["planes"]}
    assert up["table_high"] > 0.99 and up["table_low"] > 0.99 and up["wall"] < 0.05, up
    # the tables lie below the shoulder, and table_high above table_low
    z = {p["label"]: np.mean((np.array(p["corners"]) @ T[:3, :3].T + T[:3, 3])[:, 2])
         for p in v["planes"]}
    assert z["table_high"] > z["table_low"] + 100


def test_demo_report_has_every_section_filled(demo):
    html = (demo / "report.html").read_text()
    doc = json.loads((demo / "RESULT.json").read_text())
    for key in ("created", "accuracy", "guard", "view3d", "predicted_tip_std_mm"):
        assert doc.get(key), key
    for placeholder in ("not available", "Not computed", "No guard or validation",
                        "No external points", "not recorded"):
        assert placeholder not in html, placeholder
    acc = doc["accuracy"]
    assert acc["calibrated"]["rms_mm"] < 0.1 * acc["nominal"]["rms_mm"]  # Table 3 errors
    for png in ("accuracy", "plane_distance", "residual_histogram", "normal_probability",
                "singular_values"):
        assert (demo / f"{png}.png").read_bytes()[:4] == b"\x89PNG", png
    # the RESULT.json fit is the one the demo prints (pipeline and identify agree)
    summary = (demo / "summary.txt").read_text()
    assert f"{doc['rms_after_mm']:.4f}" in summary and f"{doc['rms_test_mm']:.4f}" in summary


def test_paper_page_exists_beside_the_markdown(paper):
    html = (paper / "index.html").read_text()
    md = (paper / "index.md").read_text()
    assert "<meta name='viewport'" in html
    for heading in ("Headline", "Table 1", "Table 4", "Figure 3"):
        assert f"## {heading}" in md and heading in html
    assert html.count("data:image/png;base64,") >= 3  # figures 1, 3 and the accuracy
    assert "src=\"figure" not in html  # self-contained


def _pages(motoman_dir: Path | None, demo_dir: Path, paper_dir: Path) -> list[Path]:
    pages = [demo_dir / "report.html", paper_dir / "index.html"]
    if motoman_dir is not None:
        pages.insert(0, motoman_dir / "rep" / "report.html")
    return pages


@needs_chromium
@pytest.mark.parametrize("which", ["motoman", "demo", "paper"])
def test_page_in_chromium_at_1280_and_400_px(which, request):
    if which == "motoman" and not DATA.is_dir():
        pytest.skip("needs ../shared/data/motoman")
    folder = request.getfixturevalue(which)
    page = folder / ("index.html" if which == "paper" else
                     "rep/report.html" if which == "motoman" else "report.html")
    with Browser() as b:
        for width, mobile, dpr in ((1280, False, 1.0), (400, True, 2.0)):
            b.viewport(width, 900, mobile=mobile, scale=dpr)
            b.load(page)
            r = b.eval(PAGE_CHECKS)
            where = f"{which} at {width} px"
            assert r["first_section"] == "verdict", where
            assert r["verdict_top"] < 450, where  # on the first screen
            assert r["decision"] in DECISIONS, where
            assert DECISIONS[r["decision"]].rstrip(".") in r["verdict_text"], where
            assert r["inner_width"] == width, where
            assert r["scroll_width"] <= width, (where, r["scroll_width"])
            assert r["canvas_rendered"] == "1", where
            assert r["canvas_pixels"][0] == round(r["canvas_css_width"] * dpr), where
            assert r["drawn_fraction"] > 0.02, (where, r["drawn_fraction"])
            assert r["panels"] and all(p == "1" for p in r["panels"]), where
            assert r["images"] >= 2 and r["stretched"] == [], (where, r["stretched"])
            assert b.errors() == [], (where, b.errors())
            if width == 1280:  # keyboard rotation and the canvas's text alternative
                k = b.eval(KEY_ROTATES)
                assert k["focused"] and k["changed"] and k["reset"], (where, k)
                assert k["role"] == "img" and "3-D view" in k["label"] and k["fallback"] > 50
