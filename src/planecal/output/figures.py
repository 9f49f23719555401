"""Report figures as PNG bytes, from a RESULT.json dictionary alone.

Each function takes the result dictionary (``report.result_dict``, or a RESULT.json read
back) and returns PNG bytes, or None when the result lacks the data (a RESULT.json of a
very large run may summarise its per-touch lists: no figure then). Pure: nothing is
written here (``html.write_report`` writes the files atomically). Legends sit outside the
axes, never on the data. Matplotlib loads at the first figure, through its object API
(``matplotlib.figure.Figure``, no pyplot state); the normal distribution is the standard
library's ``statistics.NormalDist`` (scipy.stats costs over a second to import), loaded
with the first figure too.
"""

from __future__ import annotations

import io

import numpy as np
import numpy.typing as npt

DPI = 100
"""Pixels per inch of the PNGs (a 7 x 4 in figure is 700 x 400 px)."""


def _figure(w: float, h: float, *, left: float = 0.8, right: float = 0.2,
            bottom: float = 0.55, top: float = 0.35, hspace: float = 0.2,
            wspace: float = 0.2):
    """A new ``w`` x ``h`` inch figure with fixed margins in inches (room for the outside
    legends; no layout engine, which would double the drawing time)."""
    # heavy: matplotlib (~0.5 s) loads only when a figure is drawn (keeps planecal fast)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        hspace=hspace, wspace=wspace)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    # zlib level 1: a fifth of the report's drawing time saved for 13% larger PNGs
    fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": 1})
    return buf.getvalue()


def _legend_outside(ax, **kw) -> None:
    """The legend above the axes, left-aligned: it never covers data."""
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), fontsize=8, frameon=False,
              borderaxespad=0.0, **kw)


def _arr(result: dict, key: str) -> npt.NDArray[np.float64] | None:
    return as_array(result.get(key))


def as_array(v: object) -> npt.NDArray[np.float64] | None:
    """A RESULT.json per-touch list as a float array (None: NaN), or None when the value
    is not a list (absent, or summarised)."""
    if not isinstance(v, list):
        return None
    try:
        return np.array([np.nan if x is None else x for x in v], dtype=float)
    except (TypeError, ValueError):
        return None


def residual_sigma(result: dict) -> float | None:
    """The std the residuals should have: the assumed plane sigma, else s from the fit (mm)."""
    s = (result.get("settings") or {}).get("plane_sigma_mm")
    if s:
        return float(s)
    r = _arr(result, "residuals_after_mm")
    dof = result.get("dof")
    if r is None or not dof:
        return None
    return float(np.sqrt(np.nansum(r**2) / dof))


def plane_distance(result: dict) -> bytes | None:
    """Plane distance per pose before and after, test poses and outliers marked."""
    before = _arr(result, "residuals_before_mm")
    after = _arr(result, "residuals_after_mm")
    if before is None or after is None:
        return None
    out = result.get("outliers") or {}
    fig = _figure(10, 6, right=2.6, top=0.35, hspace=0.3)
    axes = fig.subplots(2, 1, sharex=True)
    removed = out.get("removed") and out.get("touches")
    kept: npt.NDArray[np.bool_] | None = None
    if removed:  # the fit lists kept touches only; plot every touch with the final model
        all_after = _arr(out, "residuals_all_after_mm")
        assert all_after is not None  # written together with 'removed'
        kept = np.ones(all_after.size, bool)
        kept[[t["index"] for t in out["touches"]]] = False
        all_before = np.full(all_after.size, np.nan)
        all_before[kept] = before
        before, after = all_before, all_after
    i = np.arange(1, after.size + 1)
    plane_idx, labels = _plane_of(result, after.size, kept)
    rms = result.get("rms_per_plane_mm") or {}
    for k, lab in enumerate(labels):  # one colour per plane (C0, C1, ... as in the report)
        sel = plane_idx == k
        if not sel.any():
            continue
        many = len(labels) > 1
        r = rms.get(lab, rms.get("reference") if k == 0 else None)
        axes[0].plot(i[sel], before[sel], "o", ms=3, color=f"C{k % 10}",
                     label=f"plane {lab}" if many else "calibration poses")
        axes[1].plot(i[sel], after[sel], "o", ms=3, color=f"C{k % 10}",
                     label=(f"plane {lab}: RMS {r:.3f} mm" if many and r is not None
                            else f"plane {lab}" if many else "calibration poses"))
    if (plane_idx < 0).any():  # removed outliers: their plane is not in the result
        sel = plane_idx < 0
        axes[0].plot(i[sel], before[sel], "o", ms=3, color="0.5")
        axes[1].plot(i[sel], after[sel], "o", ms=3, color="0.5")
    test_after = _arr(result, "residuals_test_mm")
    test_before = _arr(result, "residuals_test_before_mm")
    if test_after is not None:
        j = np.arange(after.size + 1, after.size + 1 + test_after.size)
        if test_before is not None:
            axes[0].plot(j, test_before, "s", ms=3, color="0.3", label="test poses")
        axes[1].plot(j, test_after, "s", ms=3, color="0.3", label="test poses")
    if out.get("touches"):
        ko = np.array([t["index"] for t in out["touches"]])
        lab = "outliers (removed)" if removed else "outliers"
        axes[1].plot(ko + 1, after[ko], "x", ms=8, mew=2, color="k", label=lab)
    rb, ra = result.get("rms_before_mm"), result.get("rms_after_mm")
    axes[0].set_title(f"before: nominal model, RMS {rb:.3f} mm" if rb is not None else "before")
    axes[1].set_title(f"after: {str(result.get('method', '')).upper()} calibration, "
                      f"RMS {ra:.3f} mm" if ra is not None else "after")
    for ax in axes:
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("distance from plane (mm)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False,
                  borderaxespad=0.0)
    axes[1].set_xlabel("touch")
    return _png(fig)


def _plane_of(result: dict, count: int, kept: npt.NDArray[np.bool_] | None
              ) -> tuple[npt.NDArray[np.intp], list[str]]:
    """Plane index (-1 unknown) of each of ``count`` plotted touches and the plane labels,
    from ``view3d`` (the kept touches; ``kept`` maps them into all touches)."""
    v = result.get("view3d") or {}
    labels = [str(x) for x in v.get("plane_labels") or []] or ["plane"]
    of = np.asarray(v.get("plane_of") or [], dtype=np.intp)
    idx = np.zeros(count, dtype=np.intp)
    if kept is not None:
        idx[:] = -1
        if of.size == int(kept.sum()):
            idx[kept] = of
        elif of.size == 0:
            idx[kept] = 0
    elif of.size == count:
        idx = of
    return idx, labels


def residual_histogram(result: dict) -> bytes | None:
    """Histogram of the residuals after calibration with the expected normal density."""
    r = _arr(result, "residuals_after_mm")
    s = residual_sigma(result)
    if r is None or s is None or r.size == 0:
        return None
    r = r[np.isfinite(r)]
    fig = _figure(7, 4, top=0.5)
    ax = fig.subplots()
    bins = max(8, min(40, int(np.sqrt(r.size) * 2)))
    # one filled outline, not a patch per bar (cheaper to draw, the same picture)
    counts, edges, _ = ax.hist(r, bins=bins, color="C0", alpha=0.7, histtype="stepfilled",
                               label="residuals")
    x = np.linspace(min(edges[0], -4 * s), max(edges[-1], 4 * s), 300)
    width = edges[1] - edges[0]
    settings = result.get("settings") or {}
    src = ("estimated from the touches" if settings.get("plane_sigma_estimated") else
           "assumed" if settings.get("plane_sigma_mm") else "fitted")
    from statistics import NormalDist  # stdlib, but with decimal and fractions: only here

    pdf = np.array([NormalDist(0.0, s).pdf(float(v)) for v in x])
    ax.plot(x, r.size * width * pdf, "C3", label=f"expected normal, sigma {s:.3f} mm ({src})")
    ax.set_xlabel("distance from plane after calibration (mm)")
    ax.set_ylabel("touches")
    _legend_outside(ax, ncol=2)
    return _png(fig)


def normal_probability(result: dict) -> bytes | None:
    """Normal probability plot of the normalised residuals (Blom plotting positions)."""
    z = _arr(result, "normalised_residuals")
    if z is None or z.size < 3:
        return None
    z = np.sort(z[np.isfinite(z)])
    n = z.size
    from statistics import NormalDist  # as in the histogram: loaded at the first figure

    std = NormalDist()
    q = np.array([std.inv_cdf(float(p)) for p in (np.arange(1, n + 1) - 0.375) / (n + 0.25)])
    fig = _figure(5.5, 5, top=0.5, left=0.7)
    ax = fig.subplots()
    ax.plot(q, z, "o", ms=3, label="normalised residuals")
    lim = max(3.5, float(np.max(np.abs(np.concatenate([q, z])))))
    ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="normal: slope 1")
    ax.set_xlabel("normal quantile")
    ax.set_ylabel("normalised residual")
    ax.set_aspect("equal")
    _legend_outside(ax, ncol=2)
    return _png(fig)


def singular_values(result: dict) -> bytes | None:
    """Singular value spectrum of the unit-column identification Jacobian (log scale)."""
    s = _arr(result, "singular_values")
    if s is None or s.size == 0:
        return None
    fig = _figure(7, 3.8, left=0.85, top=0.4)
    ax = fig.subplots()
    k = np.arange(1, s.size + 1)
    ax.semilogy(k, np.where(s > 0, s, np.nan), "o-", ms=4)
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator  # loaded by now

    ax.yaxis.set_major_locator(LogLocator(numticks=8))
    ax.yaxis.set_minor_locator(NullLocator())  # minor ticks over 18 decades cost 0.4 s
    # "1e-08" labels: the default 10^x labels are mathtext, whose parser costs 0.2 s
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.0e}"))
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (unit columns)")
    cond = result.get("condition_number")
    nai = result.get("noise_amplification_index")
    if cond is not None and nai is not None:
        ax.set_title(f"condition number {cond:.4g}, noise amplification index {nai:.2e}")
    ax.grid(True, which="major", lw=0.3)
    return _png(fig)


def _error_panel(ax, nominal: npt.NDArray[np.float64], calibrated: npt.NDArray[np.float64],
                 xlabel: str, what: str) -> None:
    """Histogram of |error| of the nominal and the calibrated model, same bins."""
    nominal, calibrated = np.abs(nominal), np.abs(calibrated)
    nominal, calibrated = nominal[np.isfinite(nominal)], calibrated[np.isfinite(calibrated)]
    top = max(float(np.max(nominal, initial=0.0)), float(np.max(calibrated, initial=0.0)))
    bins = np.linspace(0.0, top * 1.02 or 1.0, max(8, min(30, int(np.sqrt(nominal.size)) * 2)))
    for v, col, lab in ((nominal, "0.45", "nominal"), (calibrated, "C0", "calibrated")):
        rms = float(np.sqrt(np.mean(v**2))) if v.size else float("nan")
        ax.hist(v, bins=bins, histtype="step", lw=1.8, color=col,
                label=f"{lab}: RMS {rms:.3f}, max {np.max(v, initial=0.0):.3f} mm")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(what)
    _legend_outside(ax)


def accuracy(result: dict) -> bytes | None:
    """Per-point error, nominal against calibrated: the external points' 3-D error
    (RESULT.json ``accuracy``) and the held-out touches' plane distance (the guard's
    cross-validation); one panel each, None when neither is there."""
    acc = result.get("accuracy")
    acc = acc if isinstance(acc, dict) else {}
    g = result.get("guard")
    g = g if isinstance(g, dict) else {}
    panels = []
    a_nom = as_array((acc.get("nominal") or {}).get("errors_mm"))
    a_cal = as_array((acc.get("calibrated") or {}).get("errors_mm"))
    if a_nom is not None and a_cal is not None and a_nom.size:
        panels.append((a_nom, a_cal, "3-D error at the external points (mm)", "points"))
    h_nom, h_cal = as_array(g.get("heldout_nominal_mm")), as_array(g.get("heldout_calibrated_mm"))
    if h_nom is not None and h_cal is not None and h_nom.size:
        panels.append((h_nom, h_cal, f"held-out touches ({g.get('folds')}-fold): |distance "
                                     "from plane| (mm)", "touches"))
    if not panels:
        return None
    fig = _figure(5.0 * len(panels), 3.8, left=0.65, right=0.15, top=0.62, wspace=0.25)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, args in zip(axes, panels, strict=True):
        _error_panel(ax, *args)
    return _png(fig)


FIGURES = {
    "accuracy": accuracy,
    "plane_distance": plane_distance,
    "residual_histogram": residual_histogram,
    "normal_probability": normal_probability,
    "singular_values": singular_values,
}
"""File stem -> figure function, in report order."""


def all_figures(result: dict) -> dict[str, bytes]:
    """Every figure the result has data for: file stem -> PNG bytes."""
    out = {}
    for name, fn in FIGURES.items():
        png = fn(result)
        if png is not None:
            out[name] = png
    return out
