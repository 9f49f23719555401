"""Report figures as PNG bytes, from a RESULT.json dictionary alone.

Each function takes the result dictionary (``report.result_dict``, or a RESULT.json read
back) and returns PNG bytes, or None when the result lacks the data. Pure: nothing is
written here (``html.write_report`` writes the files atomically).
"""

from __future__ import annotations

import io

import numpy as np
import numpy.typing as npt
from scipy import stats


def _plt():
    # heavy: matplotlib loads only when a figure is drawn (keeps planecal --help fast)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, and only after matplotlib.use("Agg")

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    _plt().close(fig)
    return buf.getvalue()


def _arr(result: dict, key: str) -> npt.NDArray[np.float64] | None:
    v = result.get(key)
    if v is None:
        return None
    return np.array([np.nan if x is None else x for x in v], dtype=float)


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
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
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
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("pose")
    fig.tight_layout()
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
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = max(8, min(40, int(np.sqrt(r.size) * 2)))
    counts, edges, _ = ax.hist(r, bins=bins, color="C0", alpha=0.7, label="residuals")
    x = np.linspace(min(edges[0], -4 * s), max(edges[-1], 4 * s), 300)
    width = edges[1] - edges[0]
    src = "assumed" if (result.get("settings") or {}).get("plane_sigma_mm") else "fitted"
    ax.plot(x, r.size * width * stats.norm.pdf(x, scale=s), "C3",
            label=f"expected normal, sigma {s:.3f} mm ({src})")
    ax.set_xlabel("distance from plane after calibration (mm)")
    ax.set_ylabel("touches")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _png(fig)


def normal_probability(result: dict) -> bytes | None:
    """Normal probability plot of the normalised residuals (Blom plotting positions)."""
    z = _arr(result, "normalised_residuals")
    if z is None or z.size < 3:
        return None
    z = np.sort(z[np.isfinite(z)])
    n = z.size
    q = stats.norm.ppf((np.arange(1, n + 1) - 0.375) / (n + 0.25))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.plot(q, z, "o", ms=3, label="normalised residuals")
    lim = max(3.5, float(np.max(np.abs(np.concatenate([q, z])))))
    ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.8, label="normal: slope 1")
    ax.set_xlabel("normal quantile")
    ax.set_ylabel("normalised residual")
    ax.set_aspect("equal")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return _png(fig)


def singular_values(result: dict) -> bytes | None:
    """Singular value spectrum of the unit-column identification Jacobian (log scale)."""
    s = _arr(result, "singular_values")
    if s is None or s.size == 0:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.8))
    k = np.arange(1, s.size + 1)
    ax.semilogy(k, np.where(s > 0, s, np.nan), "o-", ms=4)
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (unit columns)")
    cond = result.get("condition_number")
    nai = result.get("noise_amplification_index")
    if cond is not None and nai is not None:
        ax.set_title(f"condition number {cond:.2f}, noise amplification index {nai:.2e}")
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    return _png(fig)


FIGURES = {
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
