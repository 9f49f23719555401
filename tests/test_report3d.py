"""The report worth handing over: 3-D view, planes, guard, accuracy, user terms, escaping."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import cpubound
from planecal.core.kinematics import chain
from planecal.core.problem import Touches
from planecal.data.io import load_model
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions
from planecal.output.figures import _plane_of
from planecal.output.htmlreport import render, write_report
from planecal.output.report import run_result_dict

CHROMIUM = Path("/usr/bin/chromium")
EVIL = 'shelf <b>&"x'


@pytest.fixture(scope="module")
def two_plane_result():
    puma = load_model("puma560")
    true = true_robot(puma, "table3")
    rng = np.random.default_rng(3)
    plan = TouchPlan(grid=(0, 0), random=20, region_mm=(-400, 400, -300, 300),
                     plane_noise_mm=(0.05, 0.05, 0.05), joint_noise_rad=0.0)
    shelf = true.with_values({"d0": true.value("d0") - 150.0})
    theta = np.vstack([simulate(r, plan, rng, nominal=puma).theta_read for r in (true, shelf)])
    touches = Touches(theta=theta, plane=("table",) * 20 + (EVIL,) * 20)
    run = calibrate(puma, touches, CalibrationOptions(fixed=("a2",), plane_sigma=0.05,
                                                     parallel=(EVIL,)))
    res = run_result_dict(run, {"version": "t", "command": "planecal <script>x</script>"})
    return run, res


def test_view3d_data_is_the_calibrated_chain(two_plane_result):
    run, res = two_plane_result
    v = res["view3d"]
    assert v["plane_labels"] == ["table", EVIL] and v["plane_of"] == [0] * 20 + [1] * 20
    assert len(v["chains"]) == 4 and len(v["tips"]) == 40
    fk = chain(run.calibration.model.params, run.problem.theta)
    i = v["chain_touches"][2]
    np.testing.assert_allclose(v["chains"][2], fk.origins[:, i, :], atol=0.01)
    np.testing.assert_allclose(v["chains"][2][-1], v["tips"][i], atol=0.01)  # ends at the tip
    np.testing.assert_allclose(v["residuals_mm"], res["residuals_after_mm"], atol=1e-5)
    shelf = v["planes"][1]
    corners = np.array(shelf["corners"])
    assert np.allclose(corners @ np.array(shelf["normal"]), shelf["offset_mm"], atol=0.05)
    tips = np.array(v["tips"])[20:]
    assert corners[:, 0].min() < tips[:, 0].min() and corners[:, 0].max() > tips[:, 0].max()


def test_view3d_above_the_drawn_touches_keeps_every_plane(two_plane_result, monkeypatch):
    """Above ``VIEW_TOUCHES_MAX`` touches the view draws an even sample of them and sizes
    each plane to its drawn touches; a plane none of whose touches is drawn is sized to its
    own touches, not dropped."""
    from planecal.output import view3d

    run, _ = two_plane_result
    monkeypatch.setattr(view3d, "VIEW_TOUCHES_MAX", 2)  # touches 0 and 39: one per plane
    v = view3d.view_data(run)
    assert v is not None and v["touch_index"] == [0, 39] and len(v["planes"]) == 2
    monkeypatch.setattr(view3d, "VIEW_TOUCHES_MAX", 1)  # touch 0 alone: the table's
    v = view3d.view_data(run)
    assert v is not None and v["touch_index"] == [0] and len(v["planes"]) == 2
    tip = chain(run.calibration.model.params, run.problem.theta[20:21]).origins[-1, 0]
    corners = np.array(v["planes"][1]["corners"])  # around its sampled touch (touch 20)
    assert corners[:, 0].min() < tip[0] < corners[:, 0].max()
    assert corners[:, 1].min() < tip[1] < corners[:, 1].max()


def test_report_content_and_escaping(two_plane_result):
    _, res = two_plane_result
    html = render(res, {}, date="2030-01-02")
    assert "<h1>PUMA 560 calibration report</h1>" in html and "2030-01-02" in html
    assert "seed Tables" not in html
    assert "<script>x</script>" not in html and "&lt;script&gt;x" in html
    assert "<b>&" not in html and "shelf &lt;b&gt;&amp;&quot;x" in html
    data = re.search(r'<script type="application/json" id="view3d-data">(.*?)</script>', html,
                     re.S).group(1)
    assert "<" not in data and "shelf \\u003cb\\u003e\\u0026" in data
    assert "Cross-validation guard (5 folds)" in html and "predicted 3-D tip std" in html
    assert '<canvas id="view3d"' in html
    rms = res["rms_per_plane_mm"]
    assert f"{rms[EVIL]:.4f}" in html  # per-plane RMS in the planes table
    # optional sections: absent -> skipped, present -> rendered
    assert "Accuracy against external points" not in html and "your description" not in html
    more = dict(res, accuracy={"points": 12, "rms_mm": 0.31},
                description_table={"columns": ["joint", "d (mm)"], "rows": [["J<1>", 740.1]]})
    html = render(more, {})
    assert "Accuracy against external points" in html and "<td class=\"\">0.31</td>" in html
    assert "your description&#x27;s terms" in html or "your description's terms" in html
    assert "J&lt;1&gt;" in html
    # nothing leaves the file: no external src/href, no URL at all
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html, re.I)
    assert "http://" not in html and "https://" not in html


def test_plane_colours_follow_the_touches(two_plane_result):
    _, res = two_plane_result
    idx, labels = _plane_of(res, 40, None)
    assert labels == ["table", EVIL] and idx.tolist() == [0] * 20 + [1] * 20
    kept = np.ones(42, bool)
    kept[[3, 30]] = False  # two removed outliers: their plane is unknown
    idx, _ = _plane_of(res, 42, kept)
    assert idx[3] == idx[30] == -1 and idx[kept].tolist() == [0] * 20 + [1] * 20


def _chromium(*args: str, tmp: Path) -> cpubound.Completed:
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", '--host-resolver-rules=MAP * ~NOTFOUND',
           f"--user-data-dir={tmp}", *args]
    return cpubound.run(cmd, text=True, cpu_limit=120)  # a hang bound in CPU, not wall, time


@pytest.mark.skipif(not CHROMIUM.exists(),
                    reason="needs /usr/bin/chromium (apt-get install chromium; .ci/run does)")
def test_3d_view_draws_in_headless_chromium(two_plane_result, tmp_path):
    _, res = two_plane_result
    page = write_report(res, tmp_path / "rep")
    dom = _chromium("--virtual-time-budget=5000", "--dump-dom", page.as_uri(),
                    tmp=tmp_path / "p1").stdout
    canvas = re.search(r"<canvas[^>]*>", dom)
    assert canvas and 'data-rendered="1"' in canvas.group(0)
    assert 'data-items="46"' in canvas.group(0)  # 40 touches, 4 poses, 2 planes
    shot = tmp_path / "shot.png"
    _chromium(f"--screenshot={shot}", "--window-size=1200,2600", page.as_uri(),
              tmp=tmp_path / "p2")
    import matplotlib.image

    img = matplotlib.image.imread(str(shot))[..., :3]
    # the canvas (background #fbfbfb) holds dark chain lines and coloured touches
    bg = np.all(np.abs(img - 0xFB / 255) < 0.01, axis=-1)
    rows = np.flatnonzero(bg.mean(axis=1) > 0.5)
    assert rows.size > 300  # a tall canvas is on the page
    area = img[rows.min():rows.max() + 1]
    dark = np.all(area < 0.3, axis=-1).mean()
    red = ((area[..., 0] > 0.8) & (area[..., 1] < 0.6) & (area[..., 2] < 0.6)).mean()
    assert dark > 0.002 and red > 0.0002, (dark, red)


def test_ci_installs_chromium():
    text = (Path(__file__).parents[1] / ".ci" / "run").read_text()
    assert "apt-get install -y chromium" in text
    assert shutil.which("bash")
