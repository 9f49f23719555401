"""Sequential design on the posterior: the next touches that most reduce what a calibration
could not determine.

A calibration's RESULT.json carries its posterior (``posterior``: the calibrated
identification model, the planes, the covariance of the free parameters, the noise behind
the touches' information and a sample of its configurations; ``output.report``). Given
candidate touches (reachable poses on planes the user names, ``design.plan``), the touches
to add are chosen greedily by the reduction of the predicted frame-free 3-D error
(``uncertainty.frame_free_tip_std``: what an external instrument would see) at the
calibration's own configurations, with the exact rank-one update of the covariance per touch
(a touch adds k k^T / sigma^2 to the information, k its row of the plane Jacobian):

    Sigma' = Sigma - Sigma k k^T Sigma / (sigma^2 + k^T Sigma k),
    gain   = k^T Sigma B Sigma k / (sigma^2 + k^T Sigma k),    B = A_ff^T A_ff / M.

A plane the calibration has not seen adds its own 3 parameters, unknown: a greedy step
cannot value its first touch (it teaches nothing until the plane is known), so each new
plane is seeded with the 4 candidates that span it widest, and the greedy choice runs from
there. The parameters at fault (the prior-data conflict's) are reported before and after.

Units: mm and rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain, tip_jacobian
from planecal.core.model import Model
from planecal.core.planes import PlaneSpec, fit_plane_points, multi_plane_loop
from planecal.data.io import model_from_dict
from planecal.errors import InputError
from planecal.identification.identify import DEFAULT_PRIOR_STD, NO_PRIOR_FACTOR
from planecal.identification.priors import parameter_group
from planecal.identification.uncertainty import frame_free_rows

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

SEED_PER_NEW_PLANE = 4
"""Touches that seed a plane the calibration has not seen (its 3 parameters, and one more)."""
CONFIGURATIONS = 200
"""Most configurations of a calibration kept in its RESULT.json posterior."""


@dataclass(frozen=True)
class Posterior:
    """What a calibration knows, as its RESULT.json ``posterior`` holds it.

    model : the calibrated identification model (frame -1 on the reference plane).
    planes : the non-reference planes (specs), with ``values`` their u, v, e (rad, mm).
    names : every parameter name (robot, then u, v, e per plane); phi : (N_all,) values.
    free : the free names; covariance : (N, N) of the free parameters (mm, rad).
    reference : the reference plane's label; base_from_plane : (4, 4) or None.
    plane_sigma : mm, the noise behind the touches' information (after weighting).
    configurations : (M, n) rad, the calibration's configurations (a sample).
    at_fault : the parameters the prior-data conflict named.
    """

    model: Model
    planes: tuple[PlaneSpec, ...]
    names: tuple[str, ...]
    phi: FloatArray
    free: tuple[str, ...]
    covariance: FloatArray
    reference: str
    base_from_plane: FloatArray | None
    plane_sigma: float
    configurations: FloatArray
    at_fault: tuple[str, ...]

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.reference,) + tuple(sp.label for sp in self.planes)


def _array(doc: dict, key: str, source: str, shape: tuple[int | None, ...]) -> FloatArray:
    try:
        a = np.asarray(doc[key], dtype=float)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"{source}: posterior.{key} is missing or not numbers") from err
    if a.ndim != len(shape) or any(s is not None and a.shape[i] != s
                                   for i, s in enumerate(shape)):
        raise InputError(f"{source}: posterior.{key} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{source}: posterior.{key} holds NaN or inf")
    return a


def posterior_from_record(record: object, source: str) -> Posterior:
    """The ``Posterior`` of a RESULT.json document (``InputError`` naming what is wrong)."""
    if not isinstance(record, dict) or not isinstance(record.get("posterior"), dict):
        raise InputError(f"{source}: no 'posterior' entry: it is written by planecal calibrate "
                         "(plane touches) of this version; calibrate again")
    doc = record["posterior"]
    model = model_from_dict(doc.get("model"), f"{source}: posterior.model")
    names = tuple(str(s) for s in doc.get("names") or ())
    free = tuple(str(s) for s in doc.get("free") or ())
    phi = _array(doc, "phi", source, (len(names),))
    cov = _array(doc, "covariance", source, (len(free), len(free)))
    specs = []
    for k, sp in enumerate(doc.get("planes") or []):
        try:
            specs.append(PlaneSpec(label=str(sp["label"]), normal=np.asarray(
                sp["normal"], dtype=float), offset=float(sp["offset_mm"]),
                parallel=bool(sp["parallel"]), offset_known=None if sp.get(
                    "offset_known") is None else float(sp["offset_known"])))
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"{source}: posterior.planes[{k}] is not a plane") from err
    if set(free) - set(names) or len(names) != model.vector.size + 3 * len(specs):
        raise InputError(f"{source}: posterior.names do not match its model and planes")
    bfp = None if doc.get("base_from_plane") is None else _array(
        doc, "base_from_plane", source, (4, 4))
    conf = _array(doc, "configurations_rad", source, (None, model.n_joints))
    sigma = float(doc.get("plane_sigma_mm") or 0.0)
    if not sigma > 0:
        raise InputError(f"{source}: posterior.plane_sigma_mm must be > 0")
    return Posterior(model=model, planes=tuple(specs), names=names, phi=phi, free=free,
                     covariance=cov, reference=str(doc.get("reference") or "reference"),
                     base_from_plane=bfp, plane_sigma=sigma, configurations=conf,
                     at_fault=tuple(str(s) for s in doc.get("at_fault") or ()))


@dataclass(frozen=True)
class NextTouches:
    """The touches ``next_touches`` chose, and what they are predicted to do.

    indices : (count,) rows of the candidates, in the order chosen. frame_free_before /
    frame_free_after : the predicted frame-free RMS (mm, the posterior part, without the
    unmodelled error) now and with the chosen touches. at_fault : name -> (posterior/prior
    std now, after) for the parameters at fault (prior units where the prior is finite, else
    the std itself). new_planes : labels of planes the calibration had not seen.
    """

    indices: IntArray
    frame_free_before: float
    frame_free_after: float
    at_fault: dict[str, tuple[float, float]]
    new_planes: tuple[str, ...]


def _seed(tips: FloatArray, count: int) -> list[int]:
    """Farthest-point sample of ``count`` points of (m, 3) ``tips`` (the widest spread)."""
    c = tips.mean(axis=0)
    first = int(np.argmax(np.linalg.norm(tips - c, axis=1)))
    out = [first]
    d = np.linalg.norm(tips - tips[first], axis=1)
    while len(out) < min(count, len(tips)):
        k = int(np.argmax(d))
        out.append(k)
        d = np.minimum(d, np.linalg.norm(tips - tips[k], axis=1))
    return out


def next_touches(post: Posterior, theta: FloatArray, planes: tuple[str, ...], count: int,
                 prior_std: dict[str, float] | None = None) -> NextTouches:
    """Choose ``count`` of the candidate touches (``theta`` (C, n) readings, rad, on the planes
    labelled ``planes``) that most reduce the predicted frame-free error (module docstring).

    ``prior_std``: the prior std of the at-fault parameters (for their posterior/prior
    ratios), by name; missing ones report the std itself.
    """
    theta = np.asarray(theta, dtype=float)
    C = theta.shape[0]
    if count < 1 or count > C:
        raise InputError(f"choose 1..{C} touches of {C} candidates, not {count}")
    model = post.model
    labels = list(post.labels)
    specs = list(post.planes)
    new: list[str] = []
    tips = chain(model.params, theta).tip
    for lab in dict.fromkeys(planes):
        if lab in labels:
            continue
        pts = tips[np.array([p == lab for p in planes])]
        if len(pts) < SEED_PER_NEW_PLANE:
            raise InputError(f"plane '{lab}' has {len(pts)} candidates; a new plane needs at "
                             f"least {SEED_PER_NEW_PLANE}")
        n, e, _ = fit_plane_points(pts)
        specs.append(PlaneSpec(label=lab, normal=n, offset=e))
        labels.append(lab)
        new.append(lab)
    plane_of = np.array([labels.index(p) for p in planes], dtype=np.intp)
    n_robot = model.vector.size
    phi = np.concatenate([post.phi] + [sp.start() for sp in specs[len(post.planes):]])
    names = post.names + tuple(f"{lab}.{k}" for lab in new for k in ("u", "v", "e"))
    free = post.free + tuple(f"{lab}.{k}" for lab in new for k in ("u", "v", "e"))
    idx = np.array([names.index(nm) for nm in free], dtype=np.intp)
    N0, N = len(post.free), len(free)
    S = np.zeros((N, N))
    S[:N0, :N0] = post.covariance
    for j in range(N0, N):  # a plane the calibration has not seen: no information yet
        S[j, j] = (NO_PRIOR_FACTOR * DEFAULT_PRIOR_STD[0 if free[j].endswith(".e") else 1])**2
    loop = multi_plane_loop(model.params.shape, plane_of, tuple(specs))
    K = loop(phi, theta)[1][:, 0, idx]  # (C, N)
    # the target: frame-free tip variance of the robot parameters at the configurations
    robot = [k for k, nm in enumerate(free) if idx[k] < n_robot
             and parameter_group(nm, model) != "setup"]
    conf = post.configurations
    tj = tip_jacobian(model.params, conf)
    rot = chain(model.params, conf).tip_rotation
    cols = [int(idx[k]) for k in robot]
    A = frame_free_rows(tj.tip, rot, tj.d_params[:, :, cols])
    B = np.zeros((N, N))
    B[np.ix_(robot, robot)] = A.T @ A / conf.shape[0]
    s2 = post.plane_sigma**2

    def target(Sx: FloatArray) -> float:
        return float(np.sqrt(max(np.sum(B * Sx), 0.0)))

    def add(Sx: FloatArray, k: FloatArray) -> FloatArray:
        u = Sx @ k
        return Sx - np.outer(u, u) / (s2 + k @ u)

    before = target(S)
    chosen: list[int] = []
    for lab in new:  # seed each new plane with its widest-spread candidates
        rows = np.flatnonzero(plane_of == labels.index(lab))
        for r in _seed(tips[rows], SEED_PER_NEW_PLANE):
            if len(chosen) < count:
                chosen.append(int(rows[r]))
                S = add(S, K[rows[r]])
    left = np.setdiff1d(np.arange(C), chosen)
    while len(chosen) < count and left.size:
        U = K[left] @ S  # (c, N): Sigma k per candidate
        gain = np.einsum("ij,jk,ik->i", U, B, U) / (s2 + np.einsum("ij,ij->i", U, K[left]))
        best = int(left[int(np.argmax(gain))])
        chosen.append(best)
        S = add(S, K[best])
        left = left[left != best]
    prior = prior_std or {}
    fault = {}
    for nm in post.at_fault:
        if nm not in free:
            continue
        j = free.index(nm)
        p = prior.get(nm, np.nan)
        scale = p if np.isfinite(p) and p > 0 else 1.0
        fault[nm] = (float(np.sqrt(post.covariance[j, j]) / scale),
                     float(np.sqrt(S[j, j]) / scale))
    return NextTouches(indices=np.array(chosen, dtype=np.intp), frame_free_before=before,
                       frame_free_after=target(S), at_fault=fault, new_planes=tuple(new))
