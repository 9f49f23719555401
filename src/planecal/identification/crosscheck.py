"""Frame-free comparison of two kinematic models (seed paper section 5.1), and the paper's
procedure for choosing the scale length of a plane calibration.

``crosscheck``: the tip points of both models at the same joint readings, all pairwise
inter-point distances, and the RMS and maximum of their difference. Distances do not depend
on the base frame, so a plane model (frame -1 on the plane) and an open-loop model (frame -1 =
the instrument) compare fairly.

The "mixed parameter set" (``mixed_model``): the *internal* parameters from one model, the base
and end link from the other. Internal parameters (``internal_names``) are those of rows
1..n-1 that neither calibration defines by its own frame choice: the geometry between
consecutive joint axes (a_j, alpha_j, d_j or beta_j) and the joint offsets gamma_2..gamma_{n-1}.
Not internal: row 0 (the base: plane or instrument frame), gamma_1 and d_1 (where frame 0
sits on axis 1 and where its x axis points), row n (the probe or marker on the last link),
and every structurally defined parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.pointmodel import rigid_fit
from planecal.errors import InputError

if TYPE_CHECKING:  # annotations only: imported at run time inside the functions
    pass

FloatArray = npt.NDArray[np.float64]


def internal_names(model: Model) -> tuple[str, ...]:
    """Internal parameters of ``model`` (module docstring): rows 1..n-1 without gamma1, d1
    and the per-row structural zeros (beta of dh rows, d of hayati rows)."""
    n = model.n_joints
    out = []
    for j in range(1, n):
        for kind in ("gamma", "d", "a", "alpha", "beta"):
            nm = f"{kind}{j}"
            if nm in ("gamma1", "d1"):
                continue
            if (kind == "beta" and model.conventions[j] == "dh") or (
                    kind == "d" and model.conventions[j] == "hayati"):
                continue
            out.append(nm)
    return tuple(out)


def mixed_model(internal_from: Model, frame_from: Model, name: str | None = None) -> Model:
    """``frame_from`` with its internal parameters replaced by those of ``internal_from``.

    Both models must have the same rows and conventions.
    """

    if (internal_from.params.shape != frame_from.params.shape
            or internal_from.conventions[1:] != frame_from.conventions[1:]):
        raise InputError(f"models '{internal_from.name}' and '{frame_from.name}' have different "
                         "rows; a mixed parameter set needs the same robot structure")
    vals = {nm: internal_from.value(nm) for nm in internal_names(frame_from)}
    return frame_from.with_values(
        vals, name=name or f"{frame_from.name} with internal parameters of {internal_from.name}")


def aligned_rms(tips: FloatArray, reference: FloatArray) -> float:
    """RMS 3-D distance (mm) of ``tips`` (m, 3) to ``reference`` after the best rigid fit."""
    R, t = rigid_fit(tips, reference)
    r = tips @ R.T + t - reference
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


@dataclass(frozen=True)
class CrossCheck:
    """Result of ``crosscheck``, mm.

    rms_mm, max_mm : RMS and maximum |d_a - d_b| over all pairs of inter-point distances.
    mean_mm : mean of d_a - d_b (a scale difference shows here).
    pairs, poses : number of pairs m(m-1)/2 and of poses m.
    aligned_rms_a_mm, aligned_rms_b_mm : each model's RMS tip error against ``true`` after
        the best rigid alignment (None without a true model).
    rms_a_true_mm, rms_b_true_mm : the inter-distance RMS of each model against ``true``.
    """

    rms_mm: float
    max_mm: float
    mean_mm: float
    pairs: int
    poses: int
    name_a: str
    name_b: str
    aligned_rms_a_mm: float | None = None
    aligned_rms_b_mm: float | None = None
    rms_a_true_mm: float | None = None
    rms_b_true_mm: float | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


PAIR_SAMPLE_MAX = 2000
"""``distance_stats`` compares all pairs of at most this many tip points: every point up to
this count, above it this many drawn by ``pair_sample`` (~2e6 pairs, ~50 MB at any count,
where all pairs of 1e5 points would need 120 GB)."""
PAIR_SAMPLE_SEED = 0


def pair_sample(count: int, limit: int = PAIR_SAMPLE_MAX, seed: int = PAIR_SAMPLE_SEED
                ) -> npt.NDArray[np.intp] | slice:
    """The points whose pairwise distances are compared: all of them up to ``limit``, else
    ``limit`` drawn without replacement by ``numpy.random.default_rng(seed)``, in order (the
    same points for the same count: repeatable)."""
    if count <= limit:
        return slice(None)
    return np.sort(np.random.default_rng(seed).choice(count, limit, replace=False))


def pair_distances(points: FloatArray) -> FloatArray:
    """(k (k - 1) / 2,) Euclidean distances of every pair i < j of ``points`` (k, 3), in
    the order of ``scipy.spatial.distance.pdist`` (numpy only, one row at a time)."""
    k = len(points)
    out = np.empty(k * (k - 1) // 2)
    at = 0
    for i in range(k - 1):
        d = points[i + 1:] - points[i]
        out[at:at + k - 1 - i] = np.sqrt(np.einsum("ij,ij->i", d, d))
        at += k - 1 - i
    return out


def distance_stats(pa: FloatArray, pb: FloatArray) -> tuple[float, float, float]:
    """RMS, maximum |.| and mean of the inter-point distance differences of two (m, 3) point
    sets at the same poses, mm (free of either frame): all m (m - 1) / 2 pairs up to
    ``PAIR_SAMPLE_MAX`` points, the pairs of ``pair_sample``'s points above."""
    pick = pair_sample(len(pa))
    diff = pair_distances(pa[pick]) - pair_distances(pb[pick])
    return (float(np.sqrt(np.mean(diff**2))), float(np.max(np.abs(diff))),
            float(np.mean(diff)))


def crosscheck(model_a: Model, model_b: Model, theta: FloatArray, *,
               true: Model | None = None) -> CrossCheck:
    """Compare two models by the inter-point distances of their tips at ``theta`` (m, n) rad.

    Needs m >= 2. With ``true`` (simulation) each model is also compared with the truth.
    """

    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    if theta.shape[0] < 2:
        raise InputError("a cross-check needs at least 2 poses")
    for mdl in (model_a, model_b) + ((true,) if true is not None else ()):
        if mdl.n_joints != theta.shape[1]:
            raise InputError(f"model '{mdl.name}' has {mdl.n_joints} joints, the poses have "
                             f"{theta.shape[1]}")
    pa, pb = tip_position(model_a.params, theta), tip_position(model_b.params, theta)
    rms, mx, mean = distance_stats(pa, pb)
    m = theta.shape[0]
    out = CrossCheck(rms_mm=rms, max_mm=mx, mean_mm=mean, pairs=m * (m - 1) // 2, poses=m,
                     name_a=model_a.name, name_b=model_b.name)
    if true is not None:
        pt = tip_position(true.params, theta)
        out = replace(out, aligned_rms_a_mm=aligned_rms(pa, pt),
                      aligned_rms_b_mm=aligned_rms(pb, pt),
                      rms_a_true_mm=distance_stats(pa, pt)[0],
                      rms_b_true_mm=distance_stats(pb, pt)[0])
    return out


# ---------------------------------------------------------------------------------------
# the paper's choice of the scale length (section 5.1, Table 2)
# ---------------------------------------------------------------------------------------
