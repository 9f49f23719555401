"""The calibration report: one self-contained HTML file (images embedded) plus the PNGs.

``render(result, images)`` is pure: RESULT.json dictionary + PNG bytes -> HTML text.
``write_report(result, directory)`` draws the figures and writes ``report.html`` and one
PNG per figure, each atomically. The HTML needs no network: no external scripts, fonts or
CDN; images are ``data:image/png;base64`` URIs, and the rotatable 3-D view (robot at a few
poses, planes, touches coloured by residual: RESULT.json ``view3d``) is an inline canvas
with its data embedded as JSON and a small inline script. Every text taken from the
result is escaped. Units: mm and deg for values, mm and mrad for corrections and standard
deviations.
"""

from __future__ import annotations

import base64
import datetime
import html
import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from planecal.core.limits import read_input_text
from planecal.core.problem import is_length
from planecal.data.io import write_bytes, write_text
from planecal.errors import InputError
from planecal.output.figures import FIGURES, all_figures

CORRELATION_LIMIT = 0.9
"""Pairs with |rho| above this are listed."""

_CSS = """
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1100px;
color:#222;line-height:1.35}
h1{font-size:1.5em;margin-bottom:0}h2{font-size:1.15em;border-bottom:1px solid #bbb;
margin-top:1.6em}
table{border-collapse:collapse;font-size:.88em;margin:.5em 0}
th,td{border:1px solid #ccc;padding:2px 8px;text-align:right}th{background:#eee}
td.l,th.l{text-align:left}pre{background:#f5f5f5;padding:8px;white-space:pre-wrap;
word-break:break-all;font-size:.85em}
.ok{color:#176117;font-weight:bold}.bad{color:#a01010;font-weight:bold}
.warn{background:#fff4d6;border-left:4px solid #e0a000;padding:4px 8px;margin:4px 0}
img{max-width:100%;border:1px solid #ddd;margin:4px 0}
.grid{display:flex;flex-wrap:wrap;gap:12px}.grid img{max-width:520px}
.muted{color:#666;font-size:.85em}
canvas{border:1px solid #ddd;cursor:grab;touch-action:none;max-width:100%}
"""

_VIEW_JS = r"""(function () {
  var c = document.getElementById("view3d");
  var src = document.getElementById("view3d-data");
  if (!c || !src || !c.getContext) { return; }
  var d = JSON.parse(src.textContent);
  var ctx = c.getContext("2d");
  var W = c.width, H = c.height;
  var COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
  var all = [];
  d.tips.forEach(function (p) { all.push(p); });
  d.chains.forEach(function (ch) { ch.forEach(function (p) { all.push(p); }); });
  d.planes.forEach(function (pl) { pl.corners.forEach(function (p) { all.push(p); }); });
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  all.forEach(function (p) {
    for (var k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], p[k]); hi[k] = Math.max(hi[k], p[k]); }
  });
  var ctr = [0, 1, 2].map(function (k) { return 0.5 * (lo[k] + hi[k]); });
  var rad = 0;
  all.forEach(function (p) {
    rad = Math.max(rad, Math.hypot(p[0] - ctr[0], p[1] - ctr[1], p[2] - ctr[2]));
  });
  rad = rad || 1;
  var yaw = -0.7, pitch = 0.35, zoom = 1.0;
  var rmax = 0;
  d.residuals_mm.forEach(function (r) { rmax = Math.max(rmax, Math.abs(r)); });
  rmax = rmax || 1;
  function proj(p) {
    var x = p[0] - ctr[0], y = p[1] - ctr[1], z = p[2] - ctr[2];
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    var x1 = cy * x - sy * y, y1 = sy * x + cy * y;
    var y2 = cp * y1 - sp * z, z2 = sp * y1 + cp * z;
    var s = zoom * 0.45 * Math.min(W, H) / rad;
    return [W / 2 + s * x1, H / 2 - s * z2, y2];
  }
  function resColor(r) {  // blue (below the plane) - white - red (above)
    var t = Math.max(-1, Math.min(1, r / rmax)), a = Math.abs(t);
    var w = Math.round(255 * (1 - a));
    return t < 0 ? "rgb(" + w + "," + w + ",255)" : "rgb(255," + w + "," + w + ")";
  }
  function draw() {
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = "#fbfbfb"; ctx.fillRect(0, 0, W, H);
    d.planes.forEach(function (pl) {
      var col = COLORS[pl.index % COLORS.length];
      ctx.beginPath();
      pl.corners.forEach(function (p, i) {
        var q = proj(p); if (i === 0) { ctx.moveTo(q[0], q[1]); } else { ctx.lineTo(q[0], q[1]); }
      });
      ctx.closePath();
      ctx.globalAlpha = 0.18; ctx.fillStyle = col; ctx.fill();
      ctx.globalAlpha = 0.9; ctx.strokeStyle = col; ctx.lineWidth = 1.5; ctx.stroke();
      ctx.globalAlpha = 1; ctx.fillStyle = col; ctx.font = "13px sans-serif";
      var q0 = proj(pl.corners[0]); ctx.fillText(pl.label, q0[0] + 4, q0[1] - 4);
    });
    d.chains.forEach(function (ch) {
      ctx.strokeStyle = "#333"; ctx.lineWidth = 3; ctx.beginPath();
      ch.forEach(function (p, i) {
        var q = proj(p); if (i === 0) { ctx.moveTo(q[0], q[1]); } else { ctx.lineTo(q[0], q[1]); }
      });
      ctx.stroke();
      ch.forEach(function (p, i) {
        var q = proj(p); ctx.beginPath(); ctx.arc(q[0], q[1], i === ch.length - 1 ? 4 : 3, 0, 7);
        ctx.fillStyle = i === ch.length - 1 ? "#000" : "#888"; ctx.fill();
      });
    });
    var order = d.tips.map(function (p, i) { return [proj(p), i]; });
    order.sort(function (a, b) { return b[0][2] - a[0][2]; });
    order.forEach(function (e) {
      var q = e[0], r = d.residuals_mm[e[1]];
      ctx.beginPath(); ctx.arc(q[0], q[1], 4.5, 0, 7);
      ctx.fillStyle = resColor(r); ctx.fill();
      ctx.strokeStyle = COLORS[(d.plane_of[e[1]] || 0) % COLORS.length]; ctx.lineWidth = 1.2;
      ctx.stroke();
    });
    var gx = W - 200, gy = H - 30;
    for (var i = 0; i <= 100; i++) {
      ctx.fillStyle = resColor((i / 50 - 1) * rmax); ctx.fillRect(gx + i * 1.6, gy, 2, 12);
    }
    ctx.fillStyle = "#222"; ctx.font = "12px sans-serif";
    ctx.fillText("-" + rmax.toFixed(3), gx - 10, gy - 4);
    ctx.fillText("+" + rmax.toFixed(3) + " mm", gx + 130, gy - 4);
    ctx.fillText("plane distance after calibration", gx - 10, gy + 26);
    ctx.fillText("drag to rotate, wheel to zoom", 10, 18);
    c.setAttribute("data-rendered", "1");
    c.setAttribute("data-items", String(d.tips.length + d.chains.length + d.planes.length));
  }
  var drag = null;
  c.addEventListener("pointerdown", function (ev) {
    drag = [ev.clientX, ev.clientY]; if (c.setPointerCapture) { c.setPointerCapture(ev.pointerId); }
  });
  c.addEventListener("pointermove", function (ev) {
    if (!drag) { return; }
    yaw += 0.01 * (ev.clientX - drag[0]);
    pitch = Math.max(-1.55, Math.min(1.55, pitch + 0.01 * (ev.clientY - drag[1])));
    drag = [ev.clientX, ev.clientY]; draw();
  });
  c.addEventListener("pointerup", function () { drag = null; });
  c.addEventListener("wheel", function (ev) {
    ev.preventDefault(); zoom *= ev.deltaY < 0 ? 1.1 : 1 / 1.1; draw();
  }, {passive: false});
  draw();
})();
"""
"""The 3-D viewer: orthographic projection, drag to rotate, wheel to zoom; it sets
``data-rendered="1"`` on the canvas once drawn."""


def _e(x: object) -> str:
    return html.escape(str(x))


def _f(v: Any, fmt: str = ".4f") -> str:  # any RESULT.json value
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    try:
        text = format(float(v), fmt)
    except (TypeError, ValueError):
        return _e(v)
    return text[1:] if text.startswith("-") and float(text) == 0 else text  # no -0.0000


_DH_COLUMNS = ("theta_offset", "d", "a", "alpha", "beta")


def _description_table(rows: Any, tool: Any) -> str:
    """The user's DH table: one row per joint and entry, nominal / calibrated / correction
    (mm, deg) and std (mm, mrad); held entries marked."""
    if not isinstance(rows, list):
        return _generic(rows)
    body: list[list[str]] = []
    for row in rows:
        if not isinstance(row, dict):
            continue
        joint = _e(row.get("name") or row.get("entry") or row.get("joint"))
        for col in _DH_COLUMNS:
            cell = row.get(col)
            if not isinstance(cell, dict):
                continue
            held = cell.get("held")
            undetermined = cell.get("status") == "not_determined"
            body.append([joint, _e(col), _e(cell.get("unit")), _f(cell.get("nominal")),
                         _f(cell.get("calibrated")), _f(cell.get("correction")),
                         "not determined" if undetermined else
                         "held" if held else _f(cell.get("std")),
                         _e(cell.get("std_unit")),
                         _e(cell.get("reason") if undetermined else held or "")])
    if isinstance(tool, dict):
        for axis in ("x", "y", "z"):
            cell = tool.get(axis)
            if isinstance(cell, dict):
                undetermined = cell.get("status") == "not_determined"
                body.append([_e("tool"), _e(axis), "mm", _f(cell.get("nominal")),
                             _f(cell.get("calibrated")), _f(cell.get("correction")),
                             "not determined" if undetermined else _f(cell.get("std")), "mm",
                             _e(cell.get("reason") if undetermined else "")])
    return _rows(body, ["joint", "entry", "unit", "nominal", "calibrated", "correction",
                        "std", "std unit", "held"])


def _img(images: dict[str, bytes], name: str, alt: str) -> str:
    png = images.get(name)
    if png is None:
        return f'<p class="muted">({_e(alt)}: not available in this result)</p>'
    b64 = base64.b64encode(png).decode("ascii")
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{b64}">'


def _rows(items: list[list[str]], header: list[str]) -> str:
    head = "".join(f'<th class="{"l" if i == 0 else ""}">{h}</th>' for i, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(f'<td class="{"l" if i == 0 else ""}">{c}</td>'
                         for i, c in enumerate(r)) + "</tr>" for r in items)
    return f"<table><tr>{head}</tr>{body}</table>"


def model_table(result: dict) -> str:
    """HTML table: nominal, calibrated (mm/deg), correction and std (mm/mrad) per parameter."""
    params = result.get("parameters") or {}
    corr = result.get("corrections") or {}
    nominal = result.get("nominal") or {}
    std_mrad = result.get("std_mrad") or {}
    rows = []
    for nm in result.get("free", []):
        length = is_length(nm)
        val, c = params.get(nm), corr.get(nm)
        nom = nominal.get(nm, None if val is None or c is None else val - c)
        c_tab = c if length or c is None else math.radians(c) * 1e3
        rows.append([_e(nm), "mm" if length else "deg", _f(nom), _f(val),
                     _f(c_tab), _f(std_mrad.get(nm)), "mm" if length else "mrad"])
    for nm in result.get("fixed", []):
        v = (result.get("fixed_values") or {}).get(nm)
        rows.append([_e(nm), "mm" if is_length(nm) else "deg", _f(v), _f(v), "fixed", "fixed",
                     ""])
    return _rows(rows, ["parameter", "unit", "nominal", "calibrated", "correction", "std",
                        "unit (corr., std)"])


def high_correlations(result: dict, limit: float = CORRELATION_LIMIT) -> list[tuple]:
    """(a, b, rho) for every pair of free parameters with |rho| > ``limit``, largest first."""
    c = result.get("correlation") or {}
    names, mat = c.get("names"), c.get("matrix")
    if not names or mat is None:
        return []
    M = np.array([[np.nan if x is None else x for x in row] for row in mat], dtype=float)
    i, j = np.triu_indices(len(names), 1)
    keep = np.abs(M[i, j]) > limit
    pairs = [(names[a], names[b], float(M[a, b])) for a, b in zip(i[keep], j[keep],
                                                                  strict=True)]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def _verdict(result: dict) -> str:
    v = result.get("chi2_verdict")
    if v is None:
        return ('<p class="muted">chi-square not computed: give --plane-noise-mm (the '
                "plane/probe noise sigma) to judge the fit.</p>")
    cls = "ok" if "inside" in v else "bad"
    return f'<p class="{cls}">{_e(v)}</p>'


def _limits(result: dict) -> str:
    """Predicted 3-D tip std, the scale statement and what rests on the prior."""
    tip = result.get("predicted_tip_std_mm")
    if not tip:
        return '<p class="muted">Not computed for this result.</p>'
    items = [f"Predicted 3-D tip std over the touched workspace: mean {_f(tip.get('mean'))} mm, "
             f"worst {_f(tip.get('max'))} mm ({_e(tip.get('configurations'))} random "
             "configurations; robot parameters only, not the base frame).",
             "Scale: " + _e(result.get("scale", "")) + "."]
    items += ["Not checked by plane touches: " + _e(x) + "." for x in
              result.get("not_checked_by_planes") or []]
    bound = result.get("prior_bound") or []
    if bound:
        items.append(f"Resting on the prior, not on the data ({len(bound)}): "
                     + _e(", ".join(map(str, bound))) + ".")
    items.append("Check 3-D accuracy against external points with planecal accuracy.")
    return "<ul>" + "".join(f"<li>{x}</li>" for x in items) + "</ul>"


def _outliers(result: dict) -> str:
    out = result.get("outliers")
    if not out:
        return ('<p class="muted">No outlier pass was run (calibrate with --outliers report '
                "or --outliers remove).</p>")
    head = (f"<p>Robust first pass ({_e(out.get('loss'))} loss), robust residual std "
            f"{_f(out.get('scale_mm'))} mm, threshold |z| &gt; {_f(out.get('threshold'), 'g')}."
            f" <b>{_e(out.get('count', 0))} outlier(s)</b>"
            + (", <b>removed</b> from the final fit." if out.get("removed") else
               ", kept in the final fit (--outliers report).") + "</p>")
    touches = out.get("touches") or []
    if not touches:
        return head
    rows = [[_e(t["index"] + 1), _e(t.get("line") if t.get("line") is not None else "-"),
             _f(t.get("residual_mm")), _f(t.get("normalised"), ".2f"), _f(t.get("after_mm"))]
            for t in touches]
    return head + _rows(rows, ["touch", "file line", "robust residual (mm)", "z",
                               "after calibration (mm)"])


def _json_script(obj: object) -> str:
    """JSON safe inside a <script> element (no '<', '>' or '&' left to end it)."""
    text = json.dumps(obj, allow_nan=False, default=str)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def view3d(result: dict) -> str:
    """The rotatable 3-D view of RESULT.json ``view3d``, or a note when it is missing."""
    v = result.get("view3d")
    if not isinstance(v, dict) or not v.get("tips"):
        return '<p class="muted">(3-D view: not available in this result)</p>'
    try:
        data = _json_script({k: v.get(k, []) for k in ("chains", "tips", "residuals_mm",
                                                       "plane_of", "planes")})
    except ValueError:  # NaN in the data
        return '<p class="muted">(3-D view: the result has non-finite values)</p>'
    return ("<p class='muted'>The robot (calibrated model) at "
            f"{len(v.get('chains') or [])} of the touch poses, the planes and every touch, "
            "coloured by its plane distance after calibration (blue below, red above); "
            f"{_e(v.get('frame', ''))}. Drag to rotate, wheel to zoom.</p>"
            '<canvas id="view3d" width="1000" height="620" data-rendered="0"></canvas>'
            f'<script type="application/json" id="view3d-data">{data}</script>'
            f"<script>{_VIEW_JS}</script>")


def _generic(obj: Any) -> str:
    """Any JSON value as HTML: a table for a dict or a list of dicts, else text."""
    if isinstance(obj, dict) and isinstance(obj.get("columns"), list) and isinstance(
            obj.get("rows"), list):
        return _rows([[_cell(c) for c in (r if isinstance(r, list) else [r])]
                      for r in obj["rows"]], [_e(c) for c in obj["columns"]])
    if isinstance(obj, list) and obj and all(isinstance(r, dict) for r in obj):
        cols: list[str] = []
        for r in obj:
            cols += [k for k in r if k not in cols]
        return _rows([[_cell(r.get(k)) for k in cols] for r in obj], [_e(k) for k in cols])
    if isinstance(obj, dict):
        return _rows([[_e(k), _cell(v)] for k, v in obj.items()], ["", "value"])
    return f"<p>{_cell(obj)}</p>"


def _cell(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return _e(v)
    if isinstance(v, int | float):
        return _f(v, ".6g")
    if isinstance(v, dict | list):
        return f"<code>{_e(json.dumps(v, default=str))[:400]}</code>"
    return _e(v)


def _planes_table(result: dict) -> str:
    """Per plane: touches, RMS after, normal and offset (non-reference planes)."""
    rms = result.get("rms_per_plane_mm") or {}
    planes = result.get("planes") or {}
    v = result.get("view3d") or {}
    labels = list(v.get("plane_labels") or []) or list(rms)
    counts: dict[str, int] = {}
    for k in v.get("plane_of") or []:
        if 0 <= k < len(labels):
            counts[labels[k]] = counts.get(labels[k], 0) + 1
    if not rms and not planes:
        return '<p class="muted">One plane: see the summary.</p>'
    rms = dict(rms)
    if labels and "reference" in rms and labels[0] not in rms:  # the reference plane's key
        rms[labels[0]] = rms.pop("reference")
    rows = []
    for i, lab in enumerate(dict.fromkeys([*labels, *rms, *planes])):
        p = planes.get(lab) or {}
        normal = p.get("normal")
        rows.append([
            f"<span style='color:{_PLANE_COLORS[i % len(_PLANE_COLORS)]}'>&#9632;</span> "
            + _e(lab), _e(counts.get(lab, "")), _f(rms.get(lab)),
            "reference (z = 0)" if not p else
            ("(" + ", ".join(_f(x, ".5f") for x in normal) + ")" if normal else "&ndash;"),
            _f(p.get("offset_mm"), ".3f") if p else "0",
            _f(p.get("std_offset_mm"), ".3f") if p else ""])
    return _rows(rows, ["plane", "touches", "RMS after (mm)", "normal (frame -1)",
                        "offset (mm)", "std offset (mm)"])


_PLANE_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                 "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
"""Plane colours of the report (matplotlib's tab10, as in the plane-distance figure)."""


def _guard(result: dict) -> str:
    g = result.get("guard")
    parts = []
    if isinstance(g, dict):
        action = str(g.get("action", ""))
        cls = "bad" if "nominal" in action.lower() else "ok"
        parts.append(f"<p class='{cls}'>Cross-validation guard ({_e(g.get('folds'))} folds): "
                     f"{_e(action)}. Held-out RMS: nominal {_f(g.get('nominal_rms_mm'))} mm, "
                     f"calibrated {_f(g.get('calibrated_rms_mm'))} mm.</p>")
        if g.get("note"):
            parts.append(f"<p>{_e(g.get('note'))}</p>")
    for key, title in (("validation", "Validation"), ("accuracy",
                                                      "Accuracy against external points")):
        if result.get(key) is not None:
            parts.append(f"<h3>{title}</h3>" + _generic(result[key]))
    if not parts:
        return '<p class="muted">No guard or validation was run for this result.</p>'
    return "".join(parts)


def render(result: dict, images: dict[str, bytes], date: str | None = None) -> str:
    """The report HTML of a RESULT.json dictionary; ``images``: figure stem -> PNG bytes.

    ``date``: shown as the report date (default: the result's ``date``, else today)."""
    method = str(result.get("method", "")).upper()
    robot = result.get("robot", "") or "robot"
    date = date or str(result.get("date") or datetime.date.today().isoformat())
    data = result.get("data") or {}
    test = result.get("test") or {}
    P, N = result.get("poses"), len(result.get("free", []))
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{_e(robot)} calibration report</title><style>{_CSS}</style>",
        "</head><body>",
        f"<h1>{_e(robot)} calibration report</h1>",
        f"<p class='muted'>{_e(date)} &middot; kinematic calibration from plane touches "
        f"({_e(method)}) &middot; planecal {_e(result.get('version', '?'))}</p>",
        "<h2>Run</h2>",
        f"<pre>{_e(result.get('command', '(command line not recorded)'))}</pre>",
    ]
    env = result.get("environment")
    if isinstance(env, dict):
        parts.append("<p class='muted'>" + ", ".join(
            f"{_e(k)} {_e(v)}" for k, v in env.items()) + "</p>")
    inputs = []
    files = data.get("files") if isinstance(data, dict) else None
    entries = ([("touches", f) for f in files] if files else [("touches", data)])
    for label, d in (*entries, ("test touches", test)):
        if d:
            inputs.append([_e(label), _e(d.get("path")), f"<code>{_e(d.get('sha256'))}</code>"])
    for d in result.get("inputs", []) or []:
        inputs.append([_e(d.get("role", "input")), _e(d.get("path")),
                       f"<code>{_e(d.get('sha256'))}</code>"])
    if inputs:
        parts.append(_rows(inputs, ["input", "path", "SHA-256"]))
    summary = [
        ["touches (calibration)", _e(P)], ["free parameters", _e(N)],
        ["RMS plane distance before (mm)", _f(result.get("rms_before_mm"))],
        ["RMS plane distance after (mm)", _f(result.get("rms_after_mm"))],
    ]
    if result.get("rms_test_mm") is not None:
        summary += [["RMS test before (mm)", _f(result.get("rms_test_before_mm"))],
                    ["RMS test after (mm)", _f(result.get("rms_test_mm"))]]
    tip = result.get("predicted_tip_std_mm")
    if isinstance(tip, dict):
        summary.append(["predicted 3-D tip std, mean / worst (mm)",
                        f"{_f(tip.get('mean'))} / {_f(tip.get('max'))}"])
    g = result.get("guard")
    if isinstance(g, dict):
        summary.append(["guard", _e(g.get("action"))])
    summary += [["chi-square / expected", f"{_f(result.get('chi2'), '.1f')} / "
                                          f"{_f(result.get('chi2_expected'), '.0f')}"],
                ["iterations", f"{_e(result.get('iterations'))} ("
                               f"{'converged' if result.get('converged') else 'NOT converged'})"]]
    parts += ["<h2>Summary</h2>", _rows(summary, ["", "value"]),
              "<h3>Chi-square verdict</h3>", _verdict(result),
              "<h3>What plane touches cannot check</h3>", _limits(result)]
    warnings = result.get("warnings") or []
    if warnings:
        parts.append("<h3>Warnings</h3>")
        parts += [f"<div class='warn'>{_e(w)}</div>" for w in warnings]
    parts += ["<h2>Guard and validation</h2>", _guard(result)]
    table = result.get("description_table")
    if table is not None:
        parts += ["<h2>Calibrated robot in your description's terms</h2>",
                  _description_table(table, result.get("description_tool"))]
    parts += ["<h2>Robot, planes and touches (3-D)</h2>", view3d(result),
              "<h2>Calibrated parameters (identification model)</h2>", model_table(result),
              "<h2>Planes</h2>", _planes_table(result),
              "<h2>Plane distance per pose</h2>",
              _img(images, "plane_distance", "plane distance before and after"),
              "<h2>Residuals</h2><div class='grid'>",
              _img(images, "residual_histogram", "residual histogram"),
              _img(images, "normal_probability", "normal probability plot"), "</div>",
              "<h2>Outliers</h2>", _outliers(result),
              "<h2>Observability</h2>",
              _img(images, "singular_values", "singular value spectrum")]
    obs = result.get("observability") or {}
    obs_rows = [["condition number", _f(result.get("condition_number"), ".2f")],
                ["noise amplification index (O4)",
                 _f(result.get("noise_amplification_index"), ".3e")]]
    obs_rows += [[_e(k), _f(v, ".4g")] for k, v in obs.items()]
    parts.append(_rows(obs_rows, ["index", "value"]))
    pairs = high_correlations(result)
    parts.append(f"<h2>Correlations above {CORRELATION_LIMIT}</h2>")
    if pairs:
        parts.append(_rows([[_e(a), _e(b), f"{r:+.3f}"] for a, b, r in pairs],
                           ["parameter", "parameter", "rho"]))
    else:
        parts.append(f"<p>No pair of free parameters has |rho| &gt; {CORRELATION_LIMIT}.</p>")
    parts.append("<p class='muted'>Regenerate with: planecal report RESULT.json --out DIR</p>"
                 "</body></html>\n")
    return "\n".join(parts)


def report_files() -> tuple[str, ...]:
    """Every file name ``write_report`` may write into its folder (for output checks)."""

    return ("report.html", *(f"{name}.png" for name in FIGURES))


def write_report(result: dict, directory: str | os.PathLike) -> Path:
    """Write ``report.html`` and the figure PNGs into ``directory``; return the HTML path.

    Everything is rendered in memory first (numpy/matplotlib warnings on odd values are
    not passed on: a figure of non-finite data is simply empty). ``report.html`` embeds its
    figures, so it is the report; an old one is removed before the new PNGs are written and
    the new one is written last, so a killed run never leaves an old report.html beside new
    PNGs (each file is old-and-whole or new-and-whole).
    """

    d = Path(directory)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        images = all_figures(result)
        text = render(result, images)
    path = d / "report.html"
    if images and path.exists():
        try:
            path.unlink()
        except OSError as err:
            raise InputError(f"{path}: cannot replace the old report: {err.strerror}") from err
    for name, png in images.items():
        write_bytes(d / f"{name}.png", png)
    write_text(path, text)
    return path


RESULT_REQUIRED = ("method", "parameters", "free", "residuals_after_mm")
"""Keys every RESULT.json of ``planecal calibrate --out`` has (``load_result`` checks)."""


def _int(text: str) -> int:
    if len(text.lstrip("-")) > 308:
        raise ValueError(f"the integer {text[:12]}... is too large")
    return int(text)


def load_result(path: str) -> dict:
    """Read and check a RESULT.json; errors are one ``InputError`` line."""
    text = read_input_text(path, "a RESULT.json")
    try:
        doc = json.loads(text, parse_int=_int)
    except json.JSONDecodeError as err:
        raise InputError(f"{path}:{err.lineno}: column {err.colno}: not valid JSON: "
                         f"{err.msg}") from err
    except ValueError as err:  # an integer beyond the float range
        raise InputError(f"{path}: not a RESULT.json: {err}; numbers must be within "
                         "+-1e308") from err
    except RecursionError as err:
        raise InputError(f"{path}: not a RESULT.json (nested too deeply)") from err
    if not isinstance(doc, dict):
        raise InputError(f"{path}: not a RESULT.json (expected a JSON object)")
    missing = [k for k in RESULT_REQUIRED if k not in doc]
    if missing:
        raise InputError(f"{path}: not a planecal calibrate result: key '{missing[0]}' is "
                         "missing (write one with planecal calibrate --out RESULT.json)")
    return doc
