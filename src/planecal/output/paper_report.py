"""The report of ``paper.reproduce``: a pure function of the Reproduction to Markdown and files.

``render(repro)`` is the Markdown of ``index.md`` (figures referenced as figure1.png and
figure3.png), ``render_html(repro, images)`` the same as a self-contained HTML page
(``index.html``) that opens like a calibration report: the verdict on run 0's calibration
(through planecal calibrate's pipeline) with the reproduction's headline count, its 3-D
view and its measured accuracy against a simulated laser tracker, then every section of
the Markdown. ``summary(repro)`` is the JSON-ready numbers of ``reproduction.json`` and
``write_report(repro, out_dir)`` writes all of them with the PNGs. The computation is in
``planecal.studies.paper`` (a lower layer, which never imports this module).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from planecal import __version__
from planecal.data.io import read_output, write_json, write_text
from planecal.output.figures import accuracy as accuracy_figure
from planecal.output.html import esc, page
from planecal.output.mdhtml import markdown_html
from planecal.output.posefigures import plot_study
from planecal.output.report import created_now, run_result_dict
from planecal.output.verdict import accuracy_section, verdict_section
from planecal.output.viewer import view_section
from planecal.studies.line2d import plot_line_example
from planecal.studies.paper import (
    BASELINE_METHODS,
    BASELINE_METRICS,
    PAPER_TABLE2,
    REASONS,
    SPREAD_FACTOR,
    FloatArray,
    Quantity,
    Reproduction,
)

HEADLINE = ("rms_cal", "rms_test", "cond", "nai", "nls_chi2", "ilm_chi2", "dir_best",
            "dir_worst", "ol_rms", "t2.a2.xcal", "t2.a2.xtest", "ilm_xcheck")
SECTION52 = ("rms_cal", "rms_test", "test_max", "rms_expected", "cond", "nai", "nls_chi2",
             "ilm_chi2")
SECTION51 = ("ol_rms", "ol_chi2", "std_a2", "std_d4")
FIGURE1 = ("f1.baseline_angle", "f1.baseline_offset", "f1.baseline_own", "f1.baseline_real",
           "f1.paper_angle", "f1.paper_offset", "f1.paper_own", "f1.paper_real",
           "f1.baseline_angle_encoder")
QUICK_NOTE = (" (quick mode: with 2 runs the spreads are rough, so 'differs' flags mean "
              "little; run without --quick for the report)")
COLUMNS = ["quantity", "paper", "planecal mean ± spread", "range over runs", "differs"]


def _num(v: float | None, fmt: str) -> str:
    return "–" if v is None or not np.isfinite(v) else f"{v:{fmt}}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def _qrow(q: Quantity, label: str | None = None) -> list[str]:
    flag = "–" if q.paper is None else ("**yes**" if q.differs else "no")
    return [label or q.label, _num(q.paper, q.fmt), q.text(),
            f"{q.runs.min():{q.fmt}} .. {q.runs.max():{q.fmt}}", flag]


def _qtable(repro: Reproduction, keys, labels: dict[str, str] | None = None) -> str:
    qs = [repro.quantities[k] for k in keys if k in repro.quantities]
    return _table(COLUMNS, [_qrow(q, (labels or {}).get(q.key)) for q in qs])


def _why(repro: Reproduction, keys, prefix: str = "") -> str:
    """One sentence per reason for the quantities of ``keys`` that differ from the paper."""
    by_reason: dict[str, list[Quantity]] = {}
    for k in keys:
        q = repro.quantities.get(k)
        if q is not None and q.differs:
            by_reason.setdefault(q.reason or "No explanation found.", []).append(q)
    if not by_reason:
        return (f"Every {prefix}value above is within {SPREAD_FACTOR:g} run-to-run standard "
                "deviations of the paper's.")
    items = [f"- {'; '.join(f'{prefix}{q.label} (paper {_num(q.paper, q.fmt)})' for q in qs)}: "
             f"{reason}" for reason, qs in by_reason.items()]
    return "Where planecal differs from the paper by more than the spread:\n\n" + "\n".join(items)


def _mean_spread(v: FloatArray, fmt: str) -> str:
    s = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    return f"{np.mean(v):{fmt}} ± {s:{fmt}}"


def _differs(paper: float, v: FloatArray, floor: float = 0.0) -> bool:
    """Is ``paper`` more than SPREAD_FACTOR spreads (at least ``floor``) from mean(v)?"""
    s = max(float(np.std(v, ddof=1)) if v.size > 1 else 0.0, floor)
    return bool(np.isfinite(paper) and abs(paper - np.mean(v)) > SPREAD_FACTOR * s)


def _section_table1(repro: Reproduction) -> str:
    rows = []
    for r in repro.table1:
        cells = [str(r.row)]
        for p, v, d in zip(r.paper, r.planecal, r.defined, strict=True):
            cells.append(f"{p} / {'0 (defined)' if d else f'{v:g}'}")
        cells.append("yes" if r.matches else "**no**")
        rows.append(cells)
    ok = all(r.matches for r in repro.table1)
    return ("## Table 1: nominal parameters of the PUMA 560\n\n"
            "Each cell: the paper's value / planecal's built-in `puma560` (mm, deg). The paper "
            "prints defined zeros as `0`.\n\n"
            + _table(["j", "gamma", "d", "a", "alpha", "beta", "same"], rows) + "\n\n"
            + ("Every value and every defined zero agrees." if ok
               else "**Some rows disagree** (marked above)."))


def _section_table3(repro: Reproduction) -> str:
    rows, flagged = [], []
    for r in repro.table3:
        unit = "mm" if r.name.startswith(("d", "a")) and not r.name.startswith("alpha") else "deg"
        fmt = ".3f"
        nls_d = _differs(r.paper[0], r.nls, float(np.mean(r.nls_std)))
        ilm_d = _differs(r.paper[0], r.ilm, float(np.mean(r.ilm_std)))
        if nls_d or ilm_d:
            flagged.append(r.name)
        rows.append([r.name, unit, f"{r.paper[0]:{fmt}}", _mean_spread(r.nls, fmt),
                     f"{np.mean(r.nls_std):{fmt}}", _mean_spread(r.ilm, fmt),
                     "**yes**" if nls_d or ilm_d else "no"])
    note = ("Every paper value is within that margin of planecal's mean." if not flagged else
            f"Outside the spread: {', '.join(flagged)}. The simulated true robot is Table 1 + "
            "Table 3, so these are estimation errors beyond the run-to-run spread.")
    return ("## Table 3: identified errors\n\n"
            "The simulated true robot is Table 1 + Table 3, so planecal should find Table 3 back "
            "to within its uncertainty. Identified error = estimate - nominal, 100 calibration "
            "touches, a2 fixed (the paper fixed a2 at its Optotrak value; here at the true "
            "value, which Table 3 lists as a zero error). 'differs': the paper's value is more "
            f"than {SPREAD_FACTOR:g} x max(run-to-run spread, reported std) from the mean.\n\n"
            + _table(["param", "unit", "paper", "NLS mean ± spread", "NLS reported std",
                      "ILM mean ± spread", "differs"], rows) + "\n\n" + note)


def _section_table4(repro: Reproduction) -> str:
    rows, above_prior, n_flag = [], [], 0
    for r in repro.table4:
        pn, pi = r.paper
        fn, fi = _differs(pn, r.nls), _differs(pi, r.ilm)
        n_flag += fn or fi
        if pi > 2.0:
            above_prior.append(r.name)
        flags = ",".join(t for t, f in (("NLS", fn), ("ILM", fi), ("ILM > prior", pi > 2.0)) if f)
        rows.append([r.name, f"{pn:.4f}", _mean_spread(r.nls, ".4f"), f"{r.nls_std[0]:.4f}",
                     f"{pi:.4f}", _mean_spread(r.ilm, ".4f"), flags or "–"])
    ours = sum(np.mean(r.ilm) <= np.mean(r.nls) for r in repro.table4)
    paper = sum(r.paper[1] <= r.paper[0] for r in repro.table4)
    angles = [r for r in repro.table4 if not r.name.startswith(("d", "a")) or
              r.name.startswith("alpha")]
    top_p = [r.name for r in sorted(angles, key=lambda r: -r.paper[0])[:4]]
    top_o = [r.name for r in sorted(angles, key=lambda r: -np.mean(r.nls))[:4]]
    ratio = np.array([r.paper[0] / np.mean(r.nls) for r in repro.table4])
    return (
        "## Table 4: standard deviations of the parameter errors\n\n"
        "mrad and mm. planecal: the std each calibration reports (NLS: s^2 (J^T J)^-1; ILM: "
        "paper eq. 7 with a 2 mm / 2 mrad prior), 100 calibration touches, mean ± spread over "
        f"the runs; 'empirical' is the std of the NLS error (estimate - true) over the "
        f"{repro.runs} runs (poses and noise both vary).\n\n"
        + _table(["param", "paper NLS", "planecal NLS", "empirical NLS", "paper ILM",
                  "planecal ILM", "differs"], rows) + "\n\n"
        f"Pattern: ILM <= NLS in {ours} of {len(repro.table4)} rows (paper {paper}); the "
        f"largest NLS angle std are {', '.join(top_o)} (paper {', '.join(top_p)}).\n\n"
        f"Where planecal differs ({n_flag} of {len(repro.table4)} rows outside the spread; "
        f"paper / planecal NLS from {ratio.min():.2f} to {ratio.max():.2f}): the per-parameter "
        "std depend on the touched region, the probe tilts and where the plane stands, none of "
        "which the paper gives, so only the pattern is comparable. "
        + (f"The paper's ILM std of {', '.join(above_prior)} exceed 2 mm / 2 mrad, which is "
           "impossible for an ILM posterior with the 2 mm / 2 mrad prior it states (eq. 7 "
           "never exceeds the prior)." if above_prior else ""))


def _section_figure1(repro: Reproduction) -> str:
    q = repro.quantities
    return (
        "## Figure 1: the two-link arm with a line constraint (paper section 2.1)\n\n"
        "![Figure 1](figure1.png)\n\n"
        f"40 touches on a line, 0.1 mm noise, line l1 fixed; the figure shows run 0, the "
        f"table all {repro.runs} runs (true gamma1 error 1 deg).\n\n"
        + _qtable(repro, FIGURE1) + "\n\n"
        "The line-equation baseline fits its own line exactly as well as the paper's method "
        f"fits its own ({q['f1.baseline_own'].mean:.4f} mm both), yet misses the real line "
        f"by {q['f1.baseline_real'].mean:.2f} mm RMS: the calibrated line 'wanders'. The "
        "wandering is the frame, not the fit: with the base on axis 1, gamma1 is not "
        "identifiable, so the baseline's line is turned by the gamma1 error relative to the "
        "true frame 0; in the frame of the joint-1 zero it agrees with the real line to "
        f"{q['f1.baseline_angle_encoder'].mean:.3f} deg.")


def _section_figure3(repro: Reproduction) -> str:
    st = repro.poses
    head = "## Figure 3: pose selection with the noise amplification index (section 4.1)\n\n"
    if st is None:
        return head + ("Figure 3 is not available in this version "
                       "(planecal.design.poses.pose_study is missing).")
    keys = [k for k in repro.quantities if k.startswith("f3.")]
    grid_keys = [k for k in keys if k.startswith("f3.grid")]
    grid_ratio = np.array([repro.quantities[k].mean for k in grid_keys])
    better = int(np.sum(grid_ratio > 1.05))
    t = st.trend
    return (
        head + "![Figure 3](figure3.png)\n\n"
        f"{st.candidates} random reachable touch poses of the nominal robot on the plane "
        f"({'reduced study, ' if repro.quick else ''}{st.nai.shape[1]} random subsets per "
        f"size {st.sizes.min()}..{st.sizes.max()}), NAI O4 = s_min^2 / s_max of the "
        f"column-scaled Jacobian (a2 fixed); trend {t.model}, a = {t.a:.3g}, b = {t.b:.3g}.\n\n"
        + _table(["quantity", "planecal"], [[repro.quantities[k].label,
                                              f"{repro.quantities[k].mean:{repro.quantities[k].fmt}}"]
                                             for k in keys]) + "\n\n"
        "The paper: the NAI rises steeply up to about 150 poses and little after (reproduced: "
        f"x{repro.quantities['f3.gain_50_150'].mean:.2f} from 50 to 150, "
        f"x{repro.quantities['f3.gain_150_300'].mean:.2f} from 150 to 300); a rectangular "
        f"grid gives a bigger NAI than random poses (here better by > 5% in {better} of "
        f"{len(grid_keys)} grid shapes). "
        + ("" if better > len(grid_keys) // 2 else REASONS["grid"]))


def _section_baselines(repro: Reproduction) -> str:
    rows = []
    for key, label, _, _ in BASELINE_METRICS:
        rows.append([label] + [repro.baselines[m][key].text() for m in BASELINE_METHODS])
    ratio = repro.quantities["bl.equation_vs_paper"]
    bl = repro.baselines
    return (
        "## Earlier approaches in 3-D (sections 2.1, 2.2)\n\n"
        "The paper's method (NLS), the plane equation [a b c] p = 1 and the plane normals of "
        "point triples (right-angle triples of grid neighbours, each against the first), base "
        "on axis 1 for both baselines, on the 100 calibration touches of each run; mean ± "
        "spread over the runs. Plane errors in the true robot's frame 0 unless said.\n\n"
        + _table(["metric", "paper's method", "plane equation", "plane normals"], rows) + "\n\n"
        "The plane equation's calibrated plane is off by "
        f"{bl['plane_equation']['normal_error'].mean:.2f} deg and the true tips lie "
        f"{bl['plane_equation']['true_tips_rms'].mean:.1f} mm RMS from it, while it fits its "
        f"own plane to {bl['plane_equation']['own_rms'].mean:.3f} mm. This wandering is the "
        "frame, not the fit: with the base on axis 1 gamma1 is not identifiable, so the plane is "
        "turned by the gamma1 error (3.44 deg) relative to the true frame 0, while the "
        "baseline's internal parameter estimates equal the paper's method's to "
        f"{ratio.mean:.3f} of their std (largest difference, mean over runs) and its cross-"
        "check against the true model is the same. The plane normals do fit worse: they use "
        "only the triples, weight them by triangle size and estimate no plane (internal "
        f"length error {bl['plane_normals']['rms_length_error'].mean:.2f} mm RMS against "
        f"{bl['paper']['rms_length_error'].mean:.2f} mm).")


def render(repro: Reproduction) -> str:
    """The Markdown report of ``repro`` (figures referenced as figure1.png, figure3.png)."""
    q = repro.quantities
    mode = "quick (reduced)" if repro.quick else "full"
    parts = [
        "# Reproduction of Ikits & Hollerbach, \"Kinematic Calibration Using a Plane "
        "Constraint\", in simulation\n",
        f"planecal {__version__}, {mode} run: {repro.runs} independent runs of the paper's "
        "simulated experiment (true robot = Table 1 + Table 3; 8 x 12 grid + 24 random touches "
        "over +-600 x +-500 mm, probe tilts up to 60 deg; sigma_plane 0.25 mm, sigma_theta "
        "0.1 mrad; 100 calibration / 20 test touches; a2 fixed), each with new poses, noise "
        f"and split{QUICK_NOTE if repro.quick else ''}. Run seeds: "
        f"{', '.join(map(str, repro.run_seeds))}; pose-study seed "
        f"{repro.pose_seed}.\n\n'spread' is the run-to-run standard deviation; a value "
        f"'differs' when the paper's lies more than {SPREAD_FACTOR:g} spreads from planecal's "
        "mean (the paper reports one real data set). The paper's data are real, with wrist "
        "backlash; ours are simulated with exactly the assumed noise.",
        "## Headline\n\n" + _qtable(repro, HEADLINE) + "\n\n" + _why(repro, HEADLINE),
        _section_table1(repro),
        "## Section 5.2: NLS and ILM on the plane\n\nRMS, condition number and NAI from the NLS "
        "on 100 touches; the chi-square lines from all 120 touches as in the paper (NLS with "
        "sigma_plane 0.25 mm and no joint noise; ILM with sigma_theta 0.1 mrad and the "
        "2 mm / 2 mrad prior, prior mean drawn around the truth as the paper's 'initial "
        "estimates ... modified to match the a priori std').\n\n"
        + _qtable(repro, SECTION52) + "\n\n" + _why(repro, SECTION52),
        "## Section 5.3: error directions\n\nFraction of the prior std left along the best and "
        "worst direction of the ILM on 120 touches, 1 / sqrt(s_i^2 + 1).\n\n"
        + _qtable(repro, ("dir_best", "dir_worst")) + "\n\n"
        f"Run 0: best direction {repro.notes.get('dir_best', '?')}; worst direction "
        f"{repro.notes.get('dir_worst', '?')}.\n\n" + _why(repro, ("dir_best", "dir_worst")),
        "## Section 5.1 and Table 2: open-loop calibration and the scale length\n\n"
        "Open loop: 60 random workspace poses, marker noise 0.1 mm per axis, NLS of 27 "
        "parameters. Then three NLS plane calibrations with a2, d4 or both fixed at their "
        "open-loop values; cross-check = inter-distance RMS of the mixed set (open-loop "
        "internal parameters, plane model's base and probe) against the plane model, at the "
        f"calibration and test touches. The open-loop std recommended a2 in "
        f"{repro.recommended.count('a2')} of {repro.runs} runs (paper: a2).\n\n"
        + _qtable(repro, SECTION51) + "\n\n"
        + _qtable(repro, [f"t2.{'+'.join(f)}.{k}" for f in PAPER_TABLE2
                          for k in ("cond", "nai", "xcal", "xtest", "truth")])
        + "\n\n" + _qtable(repro, ("ilm_xcheck",)) + "\n\n"
        + _why(repro, SECTION51 + tuple(k for k in q if k.startswith("t2.")) + ("ilm_xcheck",)),
        _section_table3(repro),
        _section_table4(repro),
        _section_figure1(repro),
        _section_figure3(repro),
        _section_baselines(repro),
        "## Per-run values\n\n" + _table(
            ["run", "seed", "NLS RMS cal", "NLS RMS test", "largest test miss", "cond",
             "NLS chi2 (120)", "ILM chi2 (120)", "open-loop RMS"],
            [[str(k), str(s)] + [f"{q[key].runs[k]:{q[key].fmt}}" for key in
                                 ("rms_cal", "rms_test", "test_max", "cond", "nls_chi2",
                                  "ilm_chi2", "ol_rms")]
             for k, s in enumerate(repro.run_seeds)]),
    ]
    return "\n\n".join(parts) + "\n"


def summary(repro: Reproduction) -> dict:
    """JSON-ready numbers: key -> label, paper, mean, spread, runs, differs."""
    return {"runs": repro.runs, "run_seeds": list(repro.run_seeds), "quick": repro.quick,
            "spread_factor": SPREAD_FACTOR,
            "quantities": {k: {"label": q.label, "paper": q.paper, "mean": q.mean,
                               "spread": q.spread, "runs": q.runs.tolist(),
                               "differs": q.differs}
                           for k, q in repro.quantities.items()}}


def example_result(repro: Reproduction, created: str | None = None) -> dict | None:
    """RESULT.json of run 0's calibration (``repro.example``) scored against the simulated
    tracker (``repro.example_points``), or None when the reproduction has none."""
    if repro.example is None:
        return None
    prov = {"version": __version__, "created": created,
            "command": f"planecal paper (run 0, seed {repro.run_seeds[0]}: NLS, a2 fixed, "
                       "plane noise 0.25 mm, through planecal calibrate's pipeline)"}
    return run_result_dict(repro.example, prov, points=repro.example_points,
                           points_paths=["simulated laser tracker on run 0's true robot"])


def render_html(repro: Reproduction, images: dict[str, bytes],
                example: dict | None = None) -> str:
    """The HTML page of ``repro``: verdict, 3-D view and measured accuracy of run 0's
    calibration (``example``: ``example_result``), then every section of ``render``.
    ``images``: figure stem -> PNG bytes (figure1, figure3, accuracy)."""
    md = render(repro)
    head, _, rest = md.partition("\n## ")
    title_line, _, intro = head.partition("\n")
    title = title_line.lstrip("# ").strip()
    keys = [k for k in HEADLINE if k in repro.quantities]
    differ = [repro.quantities[k] for k in keys if repro.quantities[k].differs]
    rows = (("Reproduction",
             f"{len(keys) - len(differ)} of {len(keys)} headline quantities within "
             f"{SPREAD_FACTOR:g} run-to-run spreads of the paper's"
             + (f"; differing: {esc(', '.join(q.label for q in differ))} (reasons below)"
                if differ else "")),
            ("Runs", f"{repro.runs}{' (quick mode)' if repro.quick else ''}; this verdict: "
                     f"run 0, seed {repro.run_seeds[0]}"))
    parts = [f"<header><h1>{esc(title)}</h1><p class='muted'>planecal {esc(__version__)} "
             "&middot; the seed paper reproduced in simulation</p></header>"]
    if example is not None:
        intro_html = ("<p class='muted'>Run 0 of the reproduction (the paper's simulated "
                      "experiment) calibrated as planecal calibrate does it, and checked "
                      "against a simulated laser tracker that the calibration never sees.</p>")
        parts += [verdict_section(example, title="Verdict", intro=intro_html, extra=rows),
                  '<section id="view"><h2>Run 0: robot, plane and touches (3-D)</h2>'
                  + view_section(example) + "</section>",
                  accuracy_section(example, images, lambda obj: f"<p>{esc(obj)}</p>")]
    else:
        parts.append('<section id="verdict" data-decision="none"><h2>Verdict</h2>'
                     "<p>No example calibration in this reproduction.</p></section>")
    parts.append("<section id='about'><h2>The reproduction</h2>"
                 + markdown_html(intro, images) + "</section>")
    parts.append(markdown_html("## " + rest, images) if rest else "")
    return page(title, parts)


def write_report(repro: Reproduction, out_dir: str | os.PathLike) -> Path:
    """Write ``index.md``, ``index.html``, ``reproduction.json``, ``figure1.png`` and (when
    the pose study ran) ``figure3.png`` into ``out_dir``; return the path of index.md."""
    out = Path(out_dir)
    plot_line_example(repro.line, out / "figure1.png")
    if repro.poses is not None:
        plot_study(repro.poses, out / "figure3.png")
    write_json(out / "reproduction.json", summary(repro))
    write_text(out / "index.md", render(repro))
    images = {name: data for name in ("figure1", "figure3")
              if (data := read_output(out / f"{name}.png")) is not None}
    example = example_result(repro, created_now())
    if example is not None:
        acc = accuracy_figure(example)
        if acc is not None:
            images["accuracy"] = acc
    write_text(out / "index.html", render_html(repro, images, example))
    return out / "index.md"
