"""Figure 3 of the paper: the pose-study plot, written as a PNG file.

``figures`` holds the report figures drawn from a RESULT.json dictionary alone (PNG bytes);
this plot is drawn from a ``poses.PoseStudy`` object, which no RESULT dictionary carries, so
it lives here, shared by ``planecal posestudy`` and the paper reproduction
(``paper_report.write_report``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from planecal.data.io import atomic_open

if TYPE_CHECKING:
    from planecal.design.poses import PoseStudy


def plot_study(study: PoseStudy, path: Path) -> None:
    """PNG of the NAI distribution per size, the trend, grids and the paper's set."""
    # heavy: matplotlib loads only when a figure is drawn (keeps planecal --help fast)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, and only after matplotlib.use("Agg")

    fig, ax = plt.subplots(figsize=(8, 5))
    k = np.repeat(study.sizes, study.nai.shape[1])
    ax.scatter(k, study.nai.ravel(), s=4, alpha=0.25, color="tab:blue",
               label=f"random subsets of {study.candidates} random poses")
    ax.plot(study.sizes, np.median(study.nai, axis=1), color="tab:blue", lw=1.5,
            label="median")
    mm = np.linspace(study.sizes.min(), study.sizes.max(), 200)
    t = study.trend
    ax.plot(mm, t(mm), "k--", lw=1.2,
            label=f"fit {t.model}, a={t.a:.3g}, b={t.b:.3g}")
    gs = [g[0] * g[1] for g in study.grids]
    if study.grid_nai.size:
        ax.errorbar(gs, np.median(study.grid_nai, axis=1),
                    yerr=[np.median(study.grid_nai, axis=1) - study.grid_nai.min(axis=1),
                          study.grid_nai.max(axis=1) - np.median(study.grid_nai, axis=1)],
                    fmt="s", color="tab:red", capsize=3, label="grid plans (median, range)")
    if study.paper_nai.size:
        ax.plot([120], [np.median(study.paper_nai)], "D", color="tab:green", ms=7,
                label="8x12 grid + 24 random (median)")
    ax.axhline(study.full_nai, color="grey", lw=0.8, ls=":",
               label=f"all {study.candidates} candidates")
    ax.set_xlabel("number of poses")
    ax.set_ylabel("noise amplification index O4 = s_min^2 / s_max")
    ax.set_title("Pose selection using the noise amplification index (seed Figure 3)")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=120)
    plt.close(fig)
