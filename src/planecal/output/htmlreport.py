"""The calibration report: one self-contained HTML file (images embedded) plus the PNGs.

``render(result, images)`` is pure: RESULT.json dictionary + PNG bytes -> HTML text.
``write_report(result, directory)`` draws the figures and writes ``report.html`` and one
PNG per figure, each atomically. The HTML needs no network: no external scripts, fonts or
CDN; images are ``data:image/png;base64`` URIs, and the rotatable 3-D view (``viewer``) is
an inline canvas with its data embedded as JSON and a small inline script. Every text taken
from the result is escaped.

The page opens with the verdict (``verdict.verdict_section``: the decision, its reason and
the numbers behind it), then the measured accuracy, what plane touches cannot check, the
3-D view, and the details (fit, guard, tables, figures, observability, the run's inputs).
It fits a 400 px wide screen: a viewport meta tag, wide tables scroll inside their own
wrapper, figures keep their aspect ratio. Units: one per column; values in mm and deg,
corrections and standard deviations of angles in mrad.
"""

from __future__ import annotations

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
from planecal.output.figures import FIGURES, all_figures, as_array
from planecal.output.html import esc, finite, num, page, png, table
from planecal.output.verdict import accuracy_section, chi2_check, verdict_section
from planecal.output.viewer import PLANE_COLORS, view_section

CORRELATION_LIMIT = 0.9
"""Pairs with |rho| above this are listed."""

NOT_ESTIMATED_STD = 1e-6
"""A description entry whose std is below this (mm or mrad) is moved by no free parameter:
it is marked "not estimated" (held for a frozen joint, or fixed by the frame definitions)
rather than shown as perfectly known."""

_e, _f, _rows = esc, num, table  # the names the tests and older code use

view3d = view_section  # the 3-D view of RESULT.json view3d (older name)


def _mrad(deg: Any) -> Any:
    return math.radians(deg) * 1e3 if finite(deg) else deg


def _status(cell: dict) -> tuple[str, bool]:
    """(mark HTML, whether the std is meaningful) of one description entry."""
    held = cell.get("held")
    if held:
        how = {"given": "held (given)", "nominal": "held (nominal)"}.get(str(held), "held")
        return f"<span class='mark'>{how}</span>", False
    if cell.get("not_determined") or cell.get("determined") is False:
        return "<span class='mark nd'>not determined</span>", True
    std = cell.get("std")
    if isinstance(std, int | float) and finite(std) and abs(std) < NOT_ESTIMATED_STD:
        return "<span class='mark'>not estimated</span>", False
    return "", True


def _entry_tables(entries: list[tuple[str, dict]], note: str) -> str:
    """Lengths (mm) and angles (values deg, correction and std mrad) in two tables, so
    every column has one unit."""
    lengths, angles = [], []
    for label, cell in entries:
        mark, std_ok = _status(cell)
        unit = str(cell.get("unit", "mm"))
        if unit == "deg":
            angles.append([label, _f(cell.get("nominal")), _f(cell.get("calibrated")),
                           _f(_mrad(cell.get("correction"))),
                           _f(cell.get("std")) if std_ok else "&ndash;", mark])
        else:
            lengths.append([label, _f(cell.get("nominal")), _f(cell.get("calibrated")),
                            _f(cell.get("correction")), _f(cell.get("std")) if std_ok
                            else "&ndash;", mark])
    out = []
    if lengths:
        out.append("<h3>Lengths</h3>" + _rows(lengths, [
            "entry", "nominal (mm)", "calibrated (mm)", "correction (mm)", "std (mm)",
            "status"]))
    if angles:
        out.append("<h3>Angles</h3>" + _rows(angles, [
            "entry", "nominal (deg)", "calibrated (deg)", "correction (mrad)", "std (mrad)",
            "status"]))
    return "".join(out) + f"<p class='muted'>{note}</p>"


_STATUS_NOTE = ("held: not estimated, kept at the value shown (given with --fix, or the "
                "nominal value); not estimated: no free parameter moves this entry (a "
                "frozen joint, or fixed by the frame definitions), so its std says nothing "
                "about how well it is known; not determined: the touches barely see it, its "
                "value rests on the prior.")


def _description_table(rows: Any, tool: Any) -> str:
    """The user's DH table (every column of every row that carries values), then the tool
    point; lengths and angles apart."""
    if not isinstance(rows, list):
        return _generic(rows)
    entries: list[tuple[str, dict]] = []
    for row in rows:
        if not isinstance(row, dict):
            continue
        joint = row.get("name") or row.get("entry") or row.get("joint")
        for col, cell in row.items():
            if isinstance(cell, dict) and "nominal" in cell:
                entries.append((_e(f"{joint}.{col}"), cell))
    if isinstance(tool, dict):
        entries += [(_e(f"tool.{ax}"), dict(cell, unit="mm")) for ax, cell in tool.items()
                    if isinstance(cell, dict)]
    conv = next((r.get("convention") for r in rows if isinstance(r, dict)
                 and r.get("convention")), None)
    return ((f"<p class='muted'>Convention: {_e(conv)}.</p>" if conv else "")
            + _entry_tables(entries, _STATUS_NOTE))


def model_table(result: dict) -> str:
    """The identification model's parameters: nominal, calibrated, correction and std;
    lengths in mm, angles in deg with correction and std in mrad; fixed and prior-bound
    parameters marked."""
    params = result.get("parameters") or {}
    corr = result.get("corrections") or {}
    nominal = result.get("nominal") or {}
    std_mrad = result.get("std_mrad") or {}
    prior = set(result.get("prior_bound") or [])
    entries = []
    for nm in result.get("free", []):
        length = is_length(nm)
        val, c = params.get(nm), corr.get(nm)
        nom = nominal.get(nm, None if val is None or c is None else val - c)
        cell = {"nominal": nom, "calibrated": val, "correction": c,
                "std": std_mrad.get(nm), "unit": "mm" if length else "deg",
                "not_determined": nm in prior}
        entries.append((_e(nm), cell))
    for nm in result.get("fixed", []):
        v = (result.get("fixed_values") or {}).get(nm)
        entries.append((_e(nm), {"nominal": v, "calibrated": v, "correction": 0.0,
                                 "unit": "mm" if is_length(nm) else "deg", "held": "fixed"}))
    return _entry_tables(entries, "not determined: rests on the prior rather than the "
                                  "touches (prior_bound); held: fixed (--fix, auto-fix, or a "
                                  "frozen joint).")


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


def _limits(result: dict) -> str:
    """Predicted 3-D tip std, the scale statement, what rests on the prior, the span."""
    tip = result.get("predicted_tip_std_mm")
    if not isinstance(tip, dict) or not tip:
        return '<p class="muted">Not computed for this result.</p>'
    items = [f"Predicted 3-D tip std over the touched workspace: mean {_f(tip.get('mean'))} mm, "
             f"worst {_f(tip.get('max'))} mm ({_e(tip.get('configurations'))} random "
             "configurations; robot parameters only, not the base frame)."]
    ff = tip.get("frame_free")
    if isinstance(ff, dict):
        items.append(f"Frame-free part (what an external instrument sees after fitting its own "
                     f"frame and marker): mean {_f(ff.get('mean'))} mm, worst "
                     f"{_f(ff.get('max'))} mm.")
    items.append("Scale: " + _e(result.get("scale", "")) + ".")
    items += ["Not checked by plane touches: " + _e(x) + "." for x in
              result.get("not_checked_by_planes") or []]
    bound = result.get("prior_bound") or []
    if bound:
        items.append(f"Resting on the prior, not on the data ({len(bound)}): "
                     + _e(", ".join(map(str, bound))) + ".")
    span = result.get("touched_span")
    if isinstance(span, dict) and isinstance(span.get("joints"), list):
        lo, hi = span.get("min_deg") or [], span.get("max_deg") or []
        items.append("The calibration is claimed inside the joint span the touches covered: "
                     + ", ".join(f"{_e(j)} {_f(a, '.1f')}..{_f(b, '.1f')} deg"
                                 for j, a, b in zip(span["joints"], lo, hi, strict=False))
                     + ".")
    items.append("Check 3-D accuracy against external points: calibrate --points, or "
                 "planecal accuracy.")
    return "<ul>" + "".join(f"<li>{x}</li>" for x in items) + "</ul>"


def _outliers(result: dict) -> str:
    out = result.get("outliers")
    if not isinstance(out, dict) or not out:
        return ('<p class="muted">No outlier pass was run (calibrate with --outliers report '
                "or --outliers remove).</p>")
    head = (f"<p>Robust first pass ({_e(out.get('loss'))} loss), robust residual std "
            f"{_f(out.get('scale_mm'))} mm, threshold |z| &gt; {_f(out.get('threshold'), 'g')}."
            f" <b>{_e(out.get('count', 0))} outlier(s)</b>"
            + (", <b>removed</b> from the final fit." if out.get("removed") else
               ", kept in the final fit (--outliers report).") + "</p>")
    touches = out.get("touches") or []
    if not isinstance(touches, list) or not touches:
        return head
    rows = [[_e(t["index"] + 1), _e(t.get("line") if t.get("line") is not None else "-"),
             _f(t.get("residual_mm")), _f(t.get("normalised"), ".2f"), _f(t.get("after_mm"))]
            for t in touches]
    return head + _rows(rows, ["touch", "file line", "robust residual (mm)", "z",
                               "after calibration (mm)"])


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
        if isinstance(k, int) and 0 <= k < len(labels):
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
            f"<span style='color:{PLANE_COLORS[i % len(PLANE_COLORS)]}'>&#9632;</span> "
            + _e(lab), _e(counts.get(lab, "")), _f(rms.get(lab)),
            "reference (z = 0)" if not p else
            ("(" + ", ".join(_f(x, ".5f") for x in normal) + ")" if normal else "&ndash;"),
            _f(p.get("offset_mm"), ".3f") if p else "0",
            _f(p.get("std_offset_mm"), ".3f") if p else ""])
    return _rows(rows, ["plane", "touches", "RMS after (mm)", "normal (frame -1)",
                        "offset (mm)", "std offset (mm)"])


_PLANE_COLORS = PLANE_COLORS


_GUARD_ACTIONS = {
    "kept": "the calibrated model predicts held-out touches at least as well as the nominal "
            "one: calibrated model kept",
    "ilm-prior": "the first fit predicted held-out touches worse than the nominal model; ILM "
                 "with a 2 mm / 2 mrad prior does better and is used",
    "nominal": "the calibration predicts held-out touches worse than the nominal model: "
               "nominal model kept",
}


def _guard(result: dict) -> str:
    g = result.get("guard")
    parts = []
    if isinstance(g, dict):
        action = str(g.get("action", ""))
        ran = finite(g.get("nominal_rms_mm")) and finite(g.get("calibrated_rms_mm"))
        if not ran:
            parts.append("<p class='neutral'>Cross-validation guard: could not run, so nothing "
                         "was checked against the nominal model.</p>")
        else:
            cls = "neutral" if action == "nominal" else "ok"
            parts.append(f"<p class='{cls}'>Cross-validation guard ({_e(g.get('folds'))} "
                         f"folds): {_e(_GUARD_ACTIONS.get(action, action))}. Held-out RMS: "
                         f"nominal {_f(g.get('nominal_rms_mm'))} mm, calibrated "
                         f"{_f(g.get('calibrated_rms_mm'))} mm.</p>")
        if g.get("note"):
            parts.append(f"<p>{_e(g.get('note'))}</p>")
    if result.get("validation") is not None:
        parts.append("<h3>Validation</h3>" + _generic(result["validation"]))
    if not parts:
        return '<p class="muted">No guard or validation was run for this result.</p>'
    return "".join(parts)


def _observability(result: dict) -> str:
    """The indices, each with a line on what it means and what a good value is."""
    cond, nai = result.get("condition_number"), result.get("noise_amplification_index")
    prior = str(result.get("method", "")).lower() in ("map", "ilm")
    cond_note = ("ratio of the largest to the smallest singular value of the column-scaled "
                 "identification Jacobian: how unevenly the touches see the parameter "
                 "combinations. Good: below about 100; above 1e4 some combination is barely "
                 "seen" + (", and the prior, not the touches, sets it (expected with the "
                           "tolerance prior)" if prior else ", and its std is large") + ".")
    nai_note = ("O4 = s_min^2 / s_max (Nahvi & Hollerbach), the paper's pose-selection index: "
                "larger is better when comparing touch sets of the same robot and parameters "
                "(the paper's PUMA touches, a2 fixed: 4.24e-4); near 0 means a direction the "
                "touches do not see.")
    rows = [["condition number", _f(cond, ".4g"), cond_note],
            ["noise amplification index (O4)", _f(nai, ".3e"), nai_note]]
    names = {"O1": "D-optimality, (s_1...s_L)^(1/L) / sqrt(m)", "O2": "s_min / s_max "
             "(1 / condition number)", "O3": "E-optimality, s_min", "O5": "1 / sum 1/s_i",
             "A_optimality": "1 / sum s_i^-2"}
    obs = result.get("observability") or {}
    for k, v in obs.items() if isinstance(obs, dict) else ():
        if k == "O4":  # the noise amplification index, listed above
            continue
        rows.append([_e(k), _f(v, ".4g"), _e(names.get(k, ""))])
    body = "".join(f"<tr><td class='l'>{a}</td><td>{b}</td><td class='t'>{c}</td></tr>"
                   for a, b, c in rows)
    return ("<div class='scroll'><table><tr><th class='l'>index</th><th>value</th>"
            f"<th class='l'>what it means</th></tr>{body}</table></div>")


def _lists_note(result: dict) -> str:
    """A note when the per-touch lists are not in the result (summarised large runs)."""
    if as_array(result.get("residuals_after_mm")) is not None:
        return ""
    return (f"<p class='warn'>The per-touch lists were not written to this RESULT.json "
            f"({_e(result.get('poses', '?'))} touches): the figures and the 3-D view that "
            "need them are left out; the summary numbers above are complete.</p>")


def _run(result: dict) -> str:
    data = result.get("data") or {}
    test = result.get("test") or {}
    parts = [f"<pre>{_e(result.get('command', '(command line not recorded)'))}</pre>"]
    env = result.get("environment")
    if isinstance(env, dict):
        parts.append("<p class='muted'>" + ", ".join(
            f"{_e(k)} {_e(v)}" for k, v in env.items()) + "</p>")
    inputs = []
    files = data.get("files") if isinstance(data, dict) else None
    entries = ([("touches", f) for f in files] if files else [("touches", data)])
    for label, d in (*entries, ("test touches", test)):
        if isinstance(d, dict) and d:
            inputs.append([_e(label), _e(d.get("path")), f"<code>{_e(d.get('sha256'))}</code>"])
    for d in result.get("inputs", []) or []:
        inputs.append([_e(d.get("role", "input")), _e(d.get("path")),
                       f"<code>{_e(d.get('sha256'))}</code>"])
    acc = result.get("accuracy")
    if isinstance(acc, dict):
        for f in acc.get("files") or []:
            if isinstance(f, dict):
                inputs.append(["external points", _e(f.get("path")),
                               f"<code>{_e(f.get('sha256'))}</code>"])
    if inputs:
        parts.append(_rows(inputs, ["input", "path", "SHA-256"], left=3))
    return "".join(parts)


def _section(sid: str, title: str, *body: str) -> str:
    return f'<section id="{sid}"><h2>{title}</h2>' + "".join(body) + "</section>"


def render(result: dict, images: dict[str, bytes], date: str | None = None) -> str:
    """The report HTML of a RESULT.json dictionary; ``images``: figure stem -> PNG bytes.

    The header shows when the calibration was made (RESULT.json ``created``), never the
    time of rendering; ``date``, when given, is shown beside it as the report's date."""
    method = str(result.get("method", "")).upper()
    robot = result.get("robot", "") or "robot"
    P, N = result.get("poses"), len(result.get("free", []))
    created = result.get("created") or result.get("date")
    when = (f"calibrated {_e(str(created).replace('T', ' ').replace('Z', ' UTC'))}"
            if created else "calibration time not recorded")
    header = (f"<header><h1>{_e(robot)} calibration report</h1>"
              f"<p class='muted'>{when}{f' &middot; report {_e(date)}' if date else ''} "
              f"&middot; kinematic calibration from plane touches ({_e(method)}) &middot; "
              f"planecal {_e(result.get('version', '?'))}</p></header>")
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
    summary += [["chi-square / expected", f"{_f(result.get('chi2'), '.1f')} / "
                                          f"{_f(result.get('chi2_expected'), '.0f')}"],
                ["iterations", f"{_e(result.get('iterations'))} ("
                               f"{'converged' if result.get('converged') else 'NOT converged'})"]]
    cls, chi2_text = chi2_check(result)
    warns = result.get("warnings") or []
    parts = [header, verdict_section(result), accuracy_section(result, images, _generic),
             _section("limits", "What plane touches cannot check", _limits(result),
                      *(["<h3>Warnings</h3>"] + [f"<div class='warn'>{_e(w)}</div>"
                                                  for w in warns] if warns else [])),
             _section("view", "Robot, planes and touches (3-D)", view_section(result)),
             _section("summary", "Summary", _rows(summary, ["", "value"]),
                      "<h3>Chi-square verdict</h3>", f"<p class='{cls}'>{chi2_text}</p>"),
             _section("guard", "Guard and validation", _guard(result))]
    table_ = result.get("description_table")
    if table_ is not None:
        parts.append(_section("description", "Calibrated robot in your description's terms",
                              _description_table(table_, result.get("description_tool"))))
    parts += [
        _section("model", "Calibrated parameters (identification model)", model_table(result)),
        _section("planes", "Planes", _planes_table(result)),
        _section("distance", "Plane distance per pose", _lists_note(result),
                 png(images, "plane_distance", "plane distance before and after")),
        _section("residuals", "Residuals", "<div class='figs'>",
                 png(images, "residual_histogram", "residual histogram"),
                 png(images, "normal_probability", "normal probability plot"), "</div>"),
        _section("outliers", "Outliers", _outliers(result)),
        _section("observability", "Observability",
                 png(images, "singular_values", "singular value spectrum"),
                 _observability(result))]
    pairs = high_correlations(result)
    parts.append(_section(
        "correlations", f"Correlations above {CORRELATION_LIMIT}",
        _rows([[_e(a), _e(b), f"{r:+.3f}"] for a, b, r in pairs],
              ["parameter", "parameter", "rho"], left=2) if pairs else
        f"<p>No pair of free parameters has |rho| &gt; {CORRELATION_LIMIT}.</p>"))
    parts.append(_section("run", "Run", _run(result)))
    parts.append("<p class='muted'>Regenerate with: planecal report RESULT.json --out DIR</p>")
    return page(f"{robot} calibration report", parts)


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
    for name, data in images.items():
        write_bytes(d / f"{name}.png", data)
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
