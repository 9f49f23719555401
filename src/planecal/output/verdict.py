"""The report's verdict and measured accuracy: what a colleague needs before anything else.

Pure functions of a RESULT.json dictionary. ``decision(result)`` is RESULT.json
``decision`` when the calibration wrote one, else derived from the keys every result has
(``did_not_fit``, ``converged``, ``kept_nominal``, the guard). ``verdict_section`` is the
first section of the report: the decision in words, its reason, the held-out RMS (nominal
against calibrated), the predicted and the measured 3-D accuracy, the fit check (never a
test that is true by construction shown as a pass), what sets the scale and when the
calibration was made. ``accuracy_section`` shows the external points (``calibrate
--points``) and the held-out touches, nominal against calibrated. Lengths mm.
"""

from __future__ import annotations

import numpy as np

from planecal.output.figures import as_array
from planecal.output.html import esc, finite, kv_table, num, png, table

DECISIONS = {
    "calibrated": "Use the calibrated model.",
    "nominal": "Keep the nominal model.",
    "refused": "Refused: do not use this calibration.",
    "did_not_fit": "Did not fit: do not use this calibration.",
}
"""RESULT.json ``decision.decision`` -> the verdict's first line."""


def _d(result: dict, key: str) -> dict:
    v = result.get(key)
    return v if isinstance(v, dict) else {}


def _mm(v: object, fmt: str = ".3f") -> str:
    return f"{num(v, fmt)} mm" if finite(v) else "&ndash;"


def decision(result: dict) -> dict:
    """``{"decision", "reason", "derived"}``: RESULT.json ``decision`` (``derived``
    False), else derived from ``did_not_fit``, ``converged``, ``kept_nominal`` and the
    guard (``derived`` True)."""
    d = result.get("decision")
    if isinstance(d, dict) and d.get("decision") in DECISIONS:
        return {"decision": d["decision"], "reason": str(d.get("reason") or ""),
                "derived": False}
    g = _d(result, "guard")
    unfit = result.get("did_not_fit")
    if unfit:
        return {"decision": "did_not_fit", "derived": True,
                "reason": f"The fit is not a result: {unfit}."}
    if result.get("converged") is False:
        return {"decision": "did_not_fit", "derived": True,
                "reason": "The fit did not converge"
                          + (f" ({result['message']})." if result.get("message") else ".")}
    if result.get("kept_nominal") or g.get("action") == "nominal":
        return {"decision": "nominal", "derived": True,
                "reason": "The calibration predicts touches it was not fitted to worse than "
                          "the nominal model" + _heldout_clause(g) + "."}
    if g:
        nom, cal = g.get("nominal_rms_mm"), g.get("calibrated_rms_mm")
        if finite(nom) and finite(cal):
            how = (" with ILM and a 2 mm / 2 mrad prior (the first fit was worse)"
                   if g.get("action") == "ilm-prior" else "")
            return {"decision": "calibrated", "derived": True,
                    "reason": "The calibration predicts touches it was not fitted to better "
                              f"than the nominal model{how}" + _heldout_clause(g) + "."}
        return {"decision": "calibrated", "derived": True,
                "reason": "Cross-validation could not run ("
                          + str(g.get("note") or "no reason recorded").rstrip(".")
                          + "), so the calibration was not checked against the nominal "
                            "model."}
    return {"decision": "calibrated", "derived": True,
            "reason": "No cross-validation was run (calibrate --no-guard, or a result "
                      "written without the pipeline), so the calibration was not checked "
                      "against the nominal model."}


def _heldout_clause(g: dict) -> str:
    nom, cal = g.get("nominal_rms_mm"), g.get("calibrated_rms_mm")
    if not (finite(nom) and finite(cal)):
        return ""
    return (f" ({g.get('folds')}-fold cross-validation, held-out RMS: calibrated "
            f"{cal:.3f} mm against nominal {nom:.3f} mm)")


def by_construction(result: dict) -> bool:
    """Is the chi-square equal to its expectation by construction (plane noise estimated
    from the same touches)? ``trust.chi2_by_construction``, else
    ``settings.plane_sigma_estimated``."""
    trust = _d(result, "trust")
    if "chi2_by_construction" in trust:
        return bool(trust["chi2_by_construction"])
    return bool(_d(result, "settings").get("plane_sigma_estimated"))


def chi2_check(result: dict) -> tuple[str, str]:
    """(css class, HTML) of the fit check: the chi-square verdict, or why it tests
    nothing; the unmodelled error when the trust check measured it."""
    chi2, expected = result.get("chi2"), result.get("chi2_expected")
    if chi2 is None:
        return "muted", ("chi-square not computed: give --plane-noise-mm (the plane/probe "
                         "noise sigma) to judge the fit.")
    if by_construction(result):
        noise = _d(_d(result, "trust"), "noise")
        sigma = noise.get("plane_sigma_mm", _d(result, "settings").get("plane_sigma_mm"))
        text = (f"chi-square {num(chi2, '.1f')} / {num(expected, '.0f')}: equal to its "
                f"expectation by construction (the plane noise, {_mm(sigma)}, was estimated "
                "from these touches), so it tests nothing.")
        if finite(noise.get("unmodelled_mm")):
            text += (f" Unmodelled error: {_mm(noise['unmodelled_mm'])} per touch beyond the "
                     f"probe repeatability of {_mm(noise.get('probe_repeatability_mm'))}.")
        return "neutral", text
    v = str(result.get("chi2_verdict") or "")
    return ("ok" if "inside" in v else "bad"), esc(v)


def _predicted(result: dict) -> str | None:
    tip = _d(result, "predicted_tip_std_mm")
    if not tip:
        return None
    ff = _d(tip, "frame_free")
    parts = _d(tip, "parts")
    split = ""
    if parts:
        split = " &middot; parts: " + ", ".join(
            f"{esc(k)} {_mm(v)}" for k, v in parts.items() if finite(v))
    if ff:
        return (f"mean {_mm(ff.get('mean'))}, worst {_mm(ff.get('max'))} (frame-free: what an "
                "external instrument sees after fitting its own frame and marker)" + split)
    return (f"tip std mean {_mm(tip.get('mean'))}, worst {_mm(tip.get('max'))} (robot "
            "parameters only, over the touched workspace; it includes errors an external "
            "instrument absorbs when it fits its own frame, so it is not what a laser "
            "tracker would measure)" + split)


def _measured(result: dict) -> tuple[str | None, list[str]]:
    """Measured accuracy line and its warnings."""
    acc = _d(result, "accuracy")
    nom, cal = _d(acc, "nominal"), _d(acc, "calibrated")
    if not (finite(nom.get("rms_mm")) and finite(cal.get("rms_mm"))):
        return None, []
    line = (f"nominal {_mm(nom['rms_mm'])} &rarr; calibrated {_mm(cal['rms_mm'])} 3-D RMS "
            f"(max {_mm(nom.get('max_mm'))} &rarr; {_mm(cal.get('max_mm'))}) at "
            f"{esc(acc.get('count', '?'))} external points, never used by the calibration")
    notes = []
    if cal["rms_mm"] > nom["rms_mm"]:
        notes.append(f"The external points measure the calibrated model worse than the "
                     f"nominal one ({_mm(cal['rms_mm'])} against {_mm(nom['rms_mm'])}).")
    out = _d(acc, "touched_span").get("points_outside")
    if isinstance(out, int) and out > 0:
        notes.append(f"{out} of the {esc(acc.get('count'))} external points lie outside the "
                     "joint range the touches covered (joints "
                     + esc(", ".join(_d(acc, "touched_span").get("joints_outside") or []))
                     + "): the calibration is not claimed there.")
    return line, notes


def _trust_rows(result: dict) -> tuple[list[tuple[str, str]], list[str]]:
    trust = _d(result, "trust")
    if not trust:
        return [], []
    verdict = str(trust.get("verdict", ""))
    reasons = [str(r) for r in trust.get("reasons") or []]
    cls = "ok" if verdict == "ok" else "bad"
    rows = [("Trust check", f"<span class='{cls}'>{esc(verdict or '?')}</span>"
             + ("".join(f"<br>{esc(r)}" for r in reasons)))]
    notes = []
    flagged = [p for p in trust.get("prior_conflict") or []
               if isinstance(p, dict) and p.get("flagged")]
    if flagged:
        notes.append("Moved beyond their prior while the touches barely see them: " + ", ".join(
            f"{esc(p.get('entry') or p.get('name'))} ({num(p.get('z'), '+.1f')} prior sigmas, "
            f"posterior/prior {num(p.get('r'), '.2f')})" for p in flagged) + ".")
    return rows, notes


def _created(result: dict) -> str:
    c = result.get("created")
    if c:
        return esc(str(c).replace("T", " ").replace("Z", " UTC"))
    if result.get("date"):
        return esc(result["date"]) + " <span class='muted'>(date only)</span>"
    return ("<span class='muted'>not recorded (this RESULT.json was written before "
            "planecal recorded its creation time)</span>")


def verdict_section(result: dict, *, title: str = "Verdict", intro: str = "",
                    extra: tuple[tuple[str, str], ...] = ()) -> str:
    """``<section id="verdict">``: the decision first, then the numbers behind it
    (``intro``: HTML before the decision; ``extra``: more key / value rows, HTML)."""
    d = decision(result)
    kind = d["decision"]
    g = _d(result, "guard")
    rows: list[tuple[str, str]] = []
    notes: list[str] = []
    if finite(g.get("nominal_rms_mm")) and finite(g.get("calibrated_rms_mm")):
        rows.append(("Held-out touches, RMS",
                     f"nominal {_mm(g['nominal_rms_mm'])} &rarr; calibrated "
                     f"{_mm(g['calibrated_rms_mm'])} ({esc(g.get('folds'))}-fold "
                     "cross-validation: distance from the plane of touches the fit did not "
                     "see)"))
    elif g:
        rows.append(("Held-out touches", "cross-validation could not run: "
                     + esc(g.get("note", ""))))
    else:
        rows.append(("Held-out touches", "no cross-validation was run"))
    if finite(result.get("rms_test_mm")):
        rows.append(("Independent test touches, RMS",
                     (f"nominal {_mm(result.get('rms_test_before_mm'))} &rarr; "
                      if finite(result.get("rms_test_before_mm")) else "")
                     + f"calibrated {_mm(result['rms_test_mm'])}"))
    pred = _predicted(result)
    rows.append(("Predicted 3-D accuracy", pred or "not computed for this result"))
    measured, more = _measured(result)
    notes += more
    rows.append(("Measured 3-D accuracy", measured or (
        "none: no external points were given (calibrate --points TRACKER.csv scores both "
        "models against a laser tracker or other 3-D instrument)")))
    cls, text = chi2_check(result)
    rows.append(("Fit check", f"<span class='{cls}'>{text}</span>"))
    trows, tnotes = _trust_rows(result)
    rows += trows
    notes += tnotes
    rows.append(("What sets the scale", esc(result.get("scale") or "not recorded")))
    rows.append(("Calibrated on", _created(result)))
    rows += list(extra)
    style = {"calibrated": "v-ok", "nominal": "v-warn"}.get(kind, "v-bad")
    checked = bool(g) and finite(g.get("calibrated_rms_mm"))
    fragile = _d(result, "trust").get("verdict") == "fragile"
    if kind == "calibrated" and (notes or fragile or not checked):
        style = "v-warn"
    return (f'<section id="verdict" class="{style}" data-decision="{esc(kind)}">'
            f"<h2>{title}</h2>{intro}"
            f'<p class="decision">{esc(DECISIONS[kind])}</p>'
            f"<p>{esc(d['reason'])}</p>"
            + "".join(f"<div class='warn'>{n}</div>" for n in notes)
            + kv_table(rows) + "</section>")


def _rms_max(name: str, v: np.ndarray) -> list[str]:
    """[name, RMS, max |v|] of per-touch distances (mm, 3 decimals)."""
    v = v[np.isfinite(v)]
    return [name, num(float(np.sqrt(np.mean(v**2))) if v.size else None, ".3f"),
            num(float(np.max(np.abs(v))) if v.size else None, ".3f")]


def _heldout_stats(g: dict) -> tuple[list[list[str]], str]:
    """Rows (model, RMS, max) of the held-out touches, and a note on what is missing."""
    nom, cal = as_array(g.get("heldout_nominal_mm")), as_array(g.get("heldout_calibrated_mm"))
    if nom is not None and cal is not None and nom.size:
        return [_rms_max(name, v) for name, v in (("nominal", nom), ("calibrated", cal))], ""
    return ([["nominal", num(g.get("nominal_rms_mm"), ".3f"), "&ndash;"],
             ["calibrated", num(g.get("calibrated_rms_mm"), ".3f"), "&ndash;"]],
            "The per-touch held-out residuals were not written to this RESULT.json: RMS only.")


def accuracy_section(result: dict, images: dict[str, bytes], generic) -> str:
    """``<section id="accuracy">``: external points and held-out touches, nominal against
    calibrated (``generic`` renders an ``accuracy`` entry of another shape)."""
    parts = ['<section id="accuracy"><h2>Measured accuracy</h2>']
    acc = result.get("accuracy")
    nom, cal = _d(_d(result, "accuracy"), "nominal"), _d(_d(result, "accuracy"), "calibrated")
    if finite(nom.get("rms_mm")) and finite(cal.get("rms_mm")):
        assert isinstance(acc, dict)
        files = acc.get("points") or []
        parts.append(f"<h3>External points ({esc(acc.get('count', '?'))})</h3>"
                     f"<p class='muted'>{esc(acc.get('method', ''))}. Files: "
                     + esc(", ".join(map(str, files if isinstance(files, list) else [files])))
                     + ". The points are never used by the calibration.</p>")
        rows = []
        for name, m in (("nominal", nom), ("calibrated", cal)):
            ax = m.get("per_axis_rms_mm") or [None] * 3
            rows.append([name, num(m.get("rms_mm"), ".3f"), num(m.get("max_mm"), ".3f"),
                         " / ".join(num(v, ".3f") for v in ax),
                         num(m.get("interdistance_rms_mm"), ".3f"),
                         num(m.get("interdistance_max_mm"), ".3f")])
        parts.append(table(rows, ["model", "3-D RMS (mm)", "max (mm)", "x / y / z RMS (mm)",
                                  "inter-distance RMS (mm)", "inter-distance max (mm)"]))
        _, notes = _measured(result)
        parts += [f"<div class='warn'>{n}</div>" for n in notes]
        span = _d(acc, "touched_span")
        if span.get("points_outside") == 0:
            parts.append("<p class='muted'>Every point lies inside the joint range the touches "
                         f"covered (margin {num(span.get('margin_deg'), 'g')} deg).</p>")
    elif acc is not None:
        parts.append("<h3>Accuracy against external points</h3>" + generic(acc))
    else:
        parts.append("<p class='muted'>No external points: calibrate --points TRACKER.csv "
                     "(joint readings and x, y, z of a laser tracker or other 3-D instrument, "
                     "as planecal accuracy reads them) scores the nominal and the calibrated "
                     "model here.</p>")
    g = _d(result, "guard")
    if finite(g.get("nominal_rms_mm")):
        rows, note = _heldout_stats(g)
        parts.append(f"<h3>Held-out touches ({esc(g.get('folds'))}-fold cross-validation)</h3>"
                     "<p class='muted'>Each touch predicted by a calibration fitted without it "
                     "(distance from its plane, mm).</p>"
                     + table(rows, ["model", "RMS (mm)", "max (mm)"])
                     + (f"<p class='muted'>{note}</p>" if note else ""))
    test_after = as_array(result.get("residuals_test_mm"))
    if test_after is not None and test_after.size:
        before = as_array(result.get("residuals_test_before_mm"))
        rows = [_rms_max(name, v) for name, v in (("nominal", before), ("calibrated", test_after))
                if v is not None and v.size]
        parts.append(f"<h3>Independent test touches ({test_after.size})</h3>"
                     + table(rows, ["model", "RMS (mm)", "max (mm)"]))
    if "accuracy" in images:
        parts.append(png(images, "accuracy", "per-point error, nominal against calibrated"))
    parts.append("</section>")
    return "".join(parts)
