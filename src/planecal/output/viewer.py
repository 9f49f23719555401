"""The report's 3-D view and per-plane residual panels: inline canvases, no network.

``view_section(result)`` is the HTML of RESULT.json ``view3d``: a canvas with the robot
(calibrated model) at a few touch poses, the planes and every touch coloured by its
signed distance from its plane after calibration, drawn in the robot's base frame with
gravity up (``view3d.base_from_frame``; an older result without it is drawn in frame -1,
the reference plane's normal up, and says so). Axes with mm ticks, a base marker, a scale
bar, labels placed so they do not collide; the canvas is sized in CSS pixels and drawn at
the device pixel ratio (sharp on high-DPI screens, text 12 px at any width). Drag or the
arrow keys rotate, the wheel or +/- zoom, 0 resets. Below it one small panel per plane:
the signed residuals over the plane's own u, v coordinates (mm). Every canvas has a text
alternative. The script sets ``data-rendered="1"`` on each canvas it has drawn.
"""

from __future__ import annotations

from planecal.output.html import esc, json_script

PLANE_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
"""Plane colours (matplotlib's tab10, as in the plane-distance figure)."""

VIEW_JS = r"""(function () {
  "use strict";
  var c = document.getElementById("view3d");
  var src = document.getElementById("view3d-data");
  if (!c || !src || !c.getContext) { return; }
  var d = JSON.parse(src.textContent);
  var COLORS = __COLORS__;
  var T = d.base_from_frame || null;
  function tf(p) {
    if (!T) { return p; }
    return [0, 1, 2].map(function (k) {
      return T[k][0] * p[0] + T[k][1] * p[1] + T[k][2] * p[2] + T[k][3];
    });
  }
  var tips = d.tips.map(tf);
  var origin = T ? [0, 0, 0] : null;
  // a chain starts at frame -1's origin (on the reference plane, not on the robot): drawn
  // from the base frame's origin instead when the base frame is known
  var chains = d.chains.map(function (ch) {
    return origin ? [origin].concat(ch.slice(1).map(tf)) : ch.map(tf);
  });
  var planes = d.planes.map(function (pl) {
    return {label: pl.label, index: pl.index, raw: pl.corners, corners: pl.corners.map(tf)};
  });
  var all = tips.slice();
  chains.forEach(function (ch) { all = all.concat(ch); });
  planes.forEach(function (pl) { all = all.concat(pl.corners); });
  if (origin) { all.push(origin); }
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  all.forEach(function (p) {
    for (var k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], p[k]); hi[k] = Math.max(hi[k], p[k]); }
  });
  var ctr = [0, 1, 2].map(function (k) { return 0.5 * (lo[k] + hi[k]); });
  var extent = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) || 1;
  function nice(x) {  // 1, 2 or 5 times a power of ten, >= x
    var e = Math.pow(10, Math.floor(Math.log10(x))), m = x / e;
    return (m <= 1 ? 1 : m <= 2 ? 2 : m <= 5 ? 5 : 10) * e;
  }
  var step = nice(extent / 5);
  var rmax = 0, ss = 0;
  d.residuals_mm.forEach(function (r) { rmax = Math.max(rmax, Math.abs(r)); ss += r * r; });
  // the colour saturates at 3 RMS: one large residual does not wash out the rest
  rmax = Math.min(rmax, 3 * Math.sqrt(ss / Math.max(1, d.residuals_mm.length))) || 1;
  var YAW = -0.75, PITCH = 0.32;
  var yaw = YAW, pitch = PITCH, zoom = 1.0;
  var W = 0, H = 0, ctx = null, placed = [];
  function resColor(r) {  // blue (below the plane) - white - red (above)
    var t = Math.max(-1, Math.min(1, r / rmax)), a = Math.abs(t);
    var w = Math.round(255 * (1 - a));
    return t < 0 ? "rgb(" + w + "," + w + ",255)" : "rgb(255," + w + "," + w + ")";
  }
  function setup(canvas, cssH) {
    var w = canvas.clientWidth || 600, dpr = window.devicePixelRatio || 1;
    canvas.style.height = cssH(w) + "px";
    var h = cssH(w);
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    var g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    return [g, w, h];
  }
  function rot(p) {  // -> [screen right, depth, screen up] (mm), about the scene centre
    var x = p[0] - ctr[0], y = p[1] - ctr[1], z = p[2] - ctr[2];
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    var x1 = cy * x - sy * y, y1 = sy * x + cy * y;
    return [x1, cp * y1 - sp * z, sp * y1 + cp * z];
  }
  var s = 1, ox = 0, oy = 0;
  function fit() {  // the current view's projected box fills the canvas (margins in px)
    var a = [Infinity, -Infinity, Infinity, -Infinity];
    all.forEach(function (p) {
      var q = rot(p);
      a[0] = Math.min(a[0], q[0]); a[1] = Math.max(a[1], q[0]);
      a[2] = Math.min(a[2], q[2]); a[3] = Math.max(a[3], q[2]);
    });
    var m = 28;
    s = zoom * Math.min((W - 2 * m) / Math.max(a[1] - a[0], 1e-9),
                        (H - 2 * m - 18) / Math.max(a[3] - a[2], 1e-9));
    ox = W / 2 - s * 0.5 * (a[0] + a[1]);
    oy = (H - 18) / 2 + s * 0.5 * (a[2] + a[3]);
  }
  function proj(p) { var q = rot(p); return [ox + s * q[0], oy - s * q[2], q[1]]; }
  function overlaps(r) {
    return placed.some(function (o) {
      return r[0] < o[0] + o[2] && o[0] < r[0] + r[2] && r[1] < o[1] + o[3] && o[1] < r[1] + r[3];
    });
  }
  function label(text, x, y, color, force, font) {
    ctx.font = font || "12px sans-serif";
    var w = ctx.measureText(text).width, h = 14;
    var cands = [[6, -6], [6, 16], [-w - 6, -6], [-w - 6, 16], [-w / 2, -12], [-w / 2, 24],
                 [12, -22], [12, 32], [-w - 12, -22], [-w - 12, 32], [-w / 2, -28], [-w / 2, 40]];
    var pick = null;
    for (var i = 0; i < cands.length && !pick; i++) {
      var r = [x + cands[i][0], y + cands[i][1] - h + 3, w, h];
      if (r[0] >= 2 && r[1] >= 2 && r[0] + w <= W - 2 && r[1] + h <= H - 2 && !overlaps(r)) {
        pick = r;
      }
    }
    if (!pick) {
      if (!force) { return; }
      pick = [Math.min(Math.max(2, x + 6), W - w - 2), Math.min(Math.max(h, y - 6), H - 2) - h + 3,
              w, h];
    }
    placed.push(pick);
    ctx.lineJoin = "round"; ctx.lineWidth = 3.5; ctx.strokeStyle = "rgba(255,255,255,0.9)";
    ctx.strokeText(text, pick[0], pick[1] + h - 3);
    ctx.fillStyle = color; ctx.fillText(text, pick[0], pick[1] + h - 3);
  }
  function line(a, b, color, width) {
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.beginPath();
    ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
  }
  function axes(labels) {
    if (!origin) { return; }
    var names = ["x", "y", "z"], cols = ["#c0392b", "#1e8449", "#2e5cb8"];
    for (var k = 0; k < 3; k++) {
      var len = Math.max(step, step * Math.ceil(Math.max(hi[k], 0) / step));
      var e = [0, 0, 0]; e[k] = len;
      var a = proj(origin), b = proj(e);
      line(a, b, cols[k], 1.6);
      var dx = b[0] - a[0], dy = b[1] - a[1], n = Math.hypot(dx, dy) || 1;
      var px = -dy / n * 4, py = dx / n * 4;
      for (var t = step; t <= len + 1e-9; t += step) {
        var p = [0, 0, 0]; p[k] = t; var q = proj(p);
        line([q[0] - px, q[1] - py], [q[0] + px, q[1] + py], cols[k], 1.2);
        labels.push([String(Math.round(t)), q[0], q[1], cols[k], false]);
      }
      labels.unshift([names[k] + " (mm)", b[0], b[1], cols[k], true, "bold 12px sans-serif"]);
    }
  }
  function scaleBar() {
    var mm = nice(0.18 * W / s), px = mm * s, x0 = 12, y0 = H - 12;
    line([x0, y0], [x0 + px, y0], "#222", 2);
    line([x0, y0 - 5], [x0, y0 + 1], "#222", 2);
    line([x0 + px, y0 - 5], [x0 + px, y0 + 1], "#222", 2);
    ctx.font = "12px sans-serif"; ctx.fillStyle = "#222";
    ctx.fillText(Math.round(mm) + " mm", x0 + px + 6, y0 + 1);
    placed.push([x0, y0 - 14, px + 60, 18]);
  }
  function draw() {
    var g = setup(c, function (w) { return Math.round(Math.max(300, Math.min(0.68 * w, 640))); });
    ctx = g[0]; W = g[1]; H = g[2]; placed = [];
    fit();
    ctx.fillStyle = "#fbfbfb"; ctx.fillRect(0, 0, W, H);
    var labels = [];
    planes.forEach(function (pl) {
      var col = COLORS[pl.index % COLORS.length];
      ctx.beginPath();
      var cx = 0, cy = 0;
      pl.corners.forEach(function (p, i) {
        var q = proj(p); cx += q[0] / 4; cy += q[1] / 4;
        if (i === 0) { ctx.moveTo(q[0], q[1]); } else { ctx.lineTo(q[0], q[1]); }
      });
      ctx.closePath();
      ctx.globalAlpha = 0.16; ctx.fillStyle = col; ctx.fill();
      ctx.globalAlpha = 0.9; ctx.strokeStyle = col; ctx.lineWidth = 1.5; ctx.stroke();
      ctx.globalAlpha = 1;
      labels.push([pl.label, cx, cy, col, true, "bold 13px sans-serif"]);
    });
    axes(labels);
    chains.forEach(function (ch) {
      ctx.strokeStyle = "#333"; ctx.lineWidth = 3; ctx.lineJoin = "round"; ctx.beginPath();
      ch.forEach(function (p, i) {
        var q = proj(p); if (i === 0) { ctx.moveTo(q[0], q[1]); } else { ctx.lineTo(q[0], q[1]); }
      });
      ctx.stroke();
      ch.forEach(function (p, i) {
        var q = proj(p); ctx.beginPath(); ctx.arc(q[0], q[1], i === ch.length - 1 ? 4 : 3, 0, 7);
        ctx.fillStyle = i === ch.length - 1 ? "#000" : "#888"; ctx.fill();
      });
    });
    var order = tips.map(function (p, i) { return [proj(p), i]; });
    order.sort(function (a, b) { return b[0][2] - a[0][2]; });
    order.forEach(function (e) {
      var q = e[0], r = d.residuals_mm[e[1]];
      ctx.beginPath(); ctx.arc(q[0], q[1], W < 520 ? 3 : 4, 0, 7);
      ctx.fillStyle = resColor(r); ctx.fill();
      ctx.strokeStyle = COLORS[(d.plane_of[e[1]] || 0) % COLORS.length]; ctx.lineWidth = 1.2;
      ctx.stroke();
    });
    if (origin) {
      var b = proj(origin);
      ctx.fillStyle = "#000"; ctx.beginPath();
      ctx.moveTo(b[0], b[1] - 8); ctx.lineTo(b[0] + 7, b[1] + 5); ctx.lineTo(b[0] - 7, b[1] + 5);
      ctx.closePath(); ctx.fill();
      labels.unshift(["base", b[0], b[1] + 8, "#000", true, "bold 12px sans-serif"]);
    }
    scaleBar();
    labels.forEach(function (l) { label(l[0], l[1], l[2], l[3], l[4], l[5]); });
    c.setAttribute("data-rendered", "1");
    c.setAttribute("data-items", String(d.tips.length + d.chains.length + d.planes.length));
  }
  function panels() {
    planes.forEach(function (pl) {
      var pc = document.getElementById("plane-panel-" + pl.index);
      if (!pc || !pc.getContext) { return; }
      var k0 = pl.raw[0], e1 = [0, 1, 2].map(function (k) { return pl.raw[1][k] - k0[k]; });
      var e2 = [0, 1, 2].map(function (k) { return pl.raw[3][k] - k0[k]; });
      var n1 = Math.hypot(e1[0], e1[1], e1[2]) || 1, n2 = Math.hypot(e2[0], e2[1], e2[2]) || 1;
      var cen = [0, 1, 2].map(function (k) {
        return 0.25 * (pl.raw[0][k] + pl.raw[1][k] + pl.raw[2][k] + pl.raw[3][k]);
      });
      var pts = [];
      d.tips.forEach(function (p, i) {
        if (d.plane_of[i] !== pl.index) { return; }
        var q = [p[0] - cen[0], p[1] - cen[1], p[2] - cen[2]];
        pts.push([(q[0] * e1[0] + q[1] * e1[1] + q[2] * e1[2]) / n1,
                  (q[0] * e2[0] + q[1] * e2[1] + q[2] * e2[2]) / n2, d.residuals_mm[i]]);
      });
      var ur = n1 / 2, vr = n2 / 2;
      var g = setup(pc, function (w) {
        return Math.round(Math.max(0.45 * w, Math.min(0.9 * w, 38 + (w - 50) * vr / ur)));
      });
      var p = g[0], w = g[1], h = g[2], L = 42, B = 30, R = 8, Tp = 8;
      var sc = Math.min((w - L - R) / (2 * ur), (h - B - Tp) / (2 * vr));
      var cx = L + (w - L - R) / 2, cy = Tp + (h - B - Tp) / 2;
      p.fillStyle = "#fbfbfb"; p.fillRect(0, 0, w, h);
      p.strokeStyle = "#999"; p.lineWidth = 1;
      p.strokeRect(cx - sc * ur, cy - sc * vr, 2 * sc * ur, 2 * sc * vr);
      var st = nice(Math.max(ur, vr) / 2.2);
      p.font = "11px sans-serif"; p.fillStyle = "#333";
      for (var t = -Math.floor(ur / st) * st; t <= ur + 1e-9; t += st) {
        var x = cx + sc * t;
        p.beginPath(); p.moveTo(x, cy + sc * vr); p.lineTo(x, cy + sc * vr + 4); p.stroke();
        var tx = String(Math.round(t));
        p.fillText(tx, x - p.measureText(tx).width / 2, cy + sc * vr + 15);
      }
      for (t = -Math.floor(vr / st) * st; t <= vr + 1e-9; t += st) {
        var y = cy - sc * t;
        p.beginPath(); p.moveTo(cx - sc * ur - 4, y); p.lineTo(cx - sc * ur, y); p.stroke();
        var ty = String(Math.round(t));
        p.fillText(ty, cx - sc * ur - 6 - p.measureText(ty).width, y + 4);
      }
      p.fillText("u (mm)", cx + sc * ur - 40, h - 3);
      p.save(); p.translate(11, cy + 16); p.rotate(-Math.PI / 2);
      p.fillText("v (mm)", 0, 0); p.restore();
      pts.forEach(function (q) {
        p.beginPath(); p.arc(cx + sc * q[0], cy - sc * q[1], 3.5, 0, 7);
        p.fillStyle = resColor(q[2]); p.fill();
        p.strokeStyle = "#555"; p.lineWidth = 0.6; p.stroke();
      });
      pc.setAttribute("data-rendered", "1");
    });
  }
  function redraw() { draw(); panels(); }
  var drag = null;
  c.addEventListener("pointerdown", function (ev) {
    drag = [ev.clientX, ev.clientY]; if (c.setPointerCapture) { c.setPointerCapture(ev.pointerId); }
  });
  c.addEventListener("pointermove", function (ev) {
    if (!drag) { return; }
    yaw -= 0.01 * (ev.clientX - drag[0]);
    pitch = Math.max(-1.55, Math.min(1.55, pitch + 0.01 * (ev.clientY - drag[1])));
    drag = [ev.clientX, ev.clientY]; draw();
  });
  c.addEventListener("pointerup", function () { drag = null; });
  c.addEventListener("pointercancel", function () { drag = null; });
  c.addEventListener("wheel", function (ev) {
    ev.preventDefault(); zoom *= ev.deltaY < 0 ? 1.1 : 1 / 1.1; draw();
  }, {passive: false});
  c.addEventListener("keydown", function (ev) {
    var k = ev.key, used = true;
    if (k === "ArrowLeft") { yaw += 0.12; } else if (k === "ArrowRight") { yaw -= 0.12; }
    else if (k === "ArrowUp") { pitch = Math.min(1.55, pitch + 0.1); }
    else if (k === "ArrowDown") { pitch = Math.max(-1.55, pitch - 0.1); }
    else if (k === "+" || k === "=") { zoom *= 1.15; } else if (k === "-") { zoom /= 1.15; }
    else if (k === "0") { yaw = YAW; pitch = PITCH; zoom = 1; } else { used = false; }
    if (used) { ev.preventDefault(); draw(); }
  });
  var pending = null;
  window.addEventListener("resize", function () {
    if (pending) { return; }
    pending = window.requestAnimationFrame(function () { pending = null; redraw(); });
  });
  redraw();
})();
"""
"""The viewer: orthographic projection about the scene centre, refitted to the canvas."""


def _rms_by_label(result: dict, labels: list[str]) -> dict[str, float]:
    rms = dict(result.get("rms_per_plane_mm") or {})
    if labels and "reference" in rms and labels[0] not in rms:
        rms[labels[0]] = rms.pop("reference")
    return rms


def view_section(result: dict) -> str:
    """The 3-D view and the per-plane panels of RESULT.json ``view3d``, or a note."""
    v = result.get("view3d")
    if not isinstance(v, dict) or not isinstance(v.get("tips"), list) or not v.get("tips"):
        return ('<p class="muted">(3-D view: not available in this result: plane touches '
                "calibrated by planecal calibrate have one; very large runs may leave the "
                "per-touch lists out)</p>")
    keys = ("chains", "tips", "residuals_mm", "plane_of", "planes", "base_from_frame")
    try:
        data = json_script({k: v.get(k) if k == "base_from_frame" else v.get(k, [])
                            for k in keys})
    except ValueError:  # NaN in the data
        return '<p class="muted">(3-D view: the result has non-finite values)</p>'
    planes = [p for p in v.get("planes") or [] if isinstance(p, dict)]
    labels = [str(x) for x in v.get("plane_labels") or []]
    rms = _rms_by_label(result, labels)
    counts: dict[int, int] = {}
    for k in v.get("plane_of") or []:
        counts[k] = counts.get(k, 0) + 1
    frame = (f"drawn in {esc(v.get('base_frame') or 'the robot base frame')}, its z axis up"
             if v.get("base_from_frame") else
             "drawn in frame -1: the reference plane's normal is up (this result does not "
             "record the robot's base frame)")
    chains = len(v.get("chains") or [])
    info = []  # label, index, touches, RMS after (mm) or None, per plane
    for p in planes:
        label, index = str(p.get("label", "")), int(p.get("index", 0))
        r = rms.get(label)
        info.append((esc(label), index, counts.get(index, 0),
                     float(r) if isinstance(r, int | float) else None))
    desc = (f"The robot (calibrated model) at {chains} of the touch poses, the "
            f"{len(planes)} plane(s) "
            + ", ".join(f"{lab} ({n} touches" + (f", RMS {r:.3f} mm)" if r is not None else ")")
                        for lab, _, n, r in info)
            + f" and every touch coloured by its signed distance from its plane after "
              f"calibration (blue below, red above); {frame}.")
    res = [abs(r) for r in v.get("residuals_mm") or [] if isinstance(r, int | float)]
    rmax = min(max(res, default=0.0), 3 * (sum(r * r for r in res) / max(len(res), 1)) ** 0.5)
    panels = "".join(
        f"<figure><canvas id='plane-panel-{k}' width='320' height='200' role='img' "
        f"aria-label='Signed residuals of the {lab} touches over the plane coordinates u, v "
        f"in mm' data-rendered='0'>Residuals of plane {lab}.</canvas><figcaption><span "
        f"style='color:{PLANE_COLORS[k % len(PLANE_COLORS)]}'>&#9632;</span> {lab}: {n} touches"
        + (f", RMS {r:.3f} mm" if r is not None else "")
        + "; u, v in the plane (mm)</figcaption></figure>" for lab, k, n, r in info)
    js = VIEW_JS.replace("__COLORS__", json_script(list(PLANE_COLORS)))
    return (f"<p id='view3d-desc'>{desc}</p>"
            "<p class='muted'>Drag, or focus the view and use the arrow keys, to rotate; "
            "the wheel or + / - zoom; 0 resets.</p>"
            '<canvas id="view3d" width="1000" height="620" tabindex="0" role="img" '
            'aria-describedby="view3d-desc" aria-label="3-D view of the robot, the planes '
            'and the touches" data-rendered="0">' + desc + "</canvas>"
            f"<div class='cb'><span>plane distance after calibration:</span>"
            f"<span>&minus;{rmax:.3f} mm</span><div class='colorbar'></div>"
            f"<span>+{rmax:.3f} mm (3 RMS; beyond it saturated)</span></div>"
            f"<h3>Residuals over each plane</h3><div class='panels'>{panels}</div>"
            f'<script type="application/json" id="view3d-data">{data}</script>'
            f"<script>{js}</script>")
