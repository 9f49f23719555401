"""The calibration report: one self-contained HTML file (images embedded) plus the PNGs.

``render(result, images)`` is pure: RESULT.json dictionary + PNG bytes -> HTML text.
``write_report(result, directory)`` draws the figures and writes ``report.html`` and one
PNG per figure, each atomically. The HTML needs no network: no scripts, no fonts, no CDN;
images are ``data:image/png;base64`` URIs. Units: mm and deg for values, mm and mrad for
corrections and standard deviations (seed Tables 3 and 4).
"""

from __future__ import annotations

import base64
import html
import math
import os
from pathlib import Path

import numpy as np

from planecal.core.model import is_length
from planecal.data.io import write_bytes, write_text
from planecal.output.figures import all_figures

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
"""


def _e(x: object) -> str:
    return html.escape(str(x))


def _f(v: object, fmt: str = ".4f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    try:
        return format(float(v), fmt)
    except (TypeError, ValueError):
        return _e(v)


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


def render(result: dict, images: dict[str, bytes]) -> str:
    """The report HTML of a RESULT.json dictionary; ``images``: figure stem -> PNG bytes."""
    method = str(result.get("method", "")).upper()
    robot = result.get("robot", "")
    data = result.get("data") or {}
    test = result.get("test") or {}
    P, N = result.get("poses"), len(result.get("free", []))
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>planecal report: {_e(robot)} {_e(method)}</title><style>{_CSS}</style>",
        "</head><body>",
        f"<h1>planecal calibration report: {_e(robot)}, {_e(method)}</h1>",
        f"<p class='muted'>planecal {_e(result.get('version', '?'))}</p>",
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
    summary += [["chi-square / expected", f"{_f(result.get('chi2'), '.1f')} / "
                                          f"{_f(result.get('chi2_expected'), '.0f')}"],
                ["iterations", f"{_e(result.get('iterations'))} ("
                               f"{'converged' if result.get('converged') else 'NOT converged'})"]]
    parts += ["<h2>Summary</h2>", _rows(summary, ["", "value"]),
              "<h3>Chi-square verdict</h3>", _verdict(result)]
    warnings = result.get("warnings") or []
    if warnings:
        parts.append("<h3>Warnings</h3>")
        parts += [f"<div class='warn'>{_e(w)}</div>" for w in warnings]
    parts += ["<h2>Model (seed Tables 3 and 4)</h2>", model_table(result),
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
    from planecal.output.figures import FIGURES

    return ("report.html", *(f"{name}.png" for name in FIGURES))


def write_report(result: dict, directory: str | os.PathLike) -> Path:
    """Write ``report.html`` and the figure PNGs into ``directory``; return the HTML path.

    Everything is rendered in memory first (numpy/matplotlib warnings on odd values are
    not passed on: a figure of non-finite data is simply empty). ``report.html`` embeds its
    figures, so it is the report; an old one is removed before the new PNGs are written and
    the new one is written last, so a killed run never leaves an old report.html beside new
    PNGs (each file is old-and-whole or new-and-whole).
    """
    import warnings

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
            from planecal.errors import InputError

            raise InputError(f"{path}: cannot replace the old report: {err.strerror}") from err
    for name, png in images.items():
        write_bytes(d / f"{name}.png", png)
    write_text(path, text)
    return path
