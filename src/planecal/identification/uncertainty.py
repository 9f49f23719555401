"""What a plane calibration can and cannot claim: predicted 3-D accuracy, and what rests on
the prior or the nominal model rather than on the data.

Plane touches measure distances to planes whose poses are unknown. They cannot see the
robot's absolute scale (the constraint is homogeneous in the lengths), nor the geometry
between planes (each plane's pose is fitted with it), and a held-out plane is refitted too,
so no touch-only check can see these errors either. Every result therefore states:

- ``predicted_tip_std``: the posterior covariance of the robot's parameters propagated to tip
  positions over random configurations within the span of the touched joint readings (mean
  and worst 3-D std, mm). Set-up parameters (frame -1, ``gamma1``, the planes) are left out:
  they place the robot relative to the planes, not the tip relative to the robot's base.
- ``scale_statement``: what sets the absolute scale.
- ``prior_bound``: the free parameters whose posterior std is still above 90% of their prior
  std (the data do not move them; they rest on the prior).

Units: mm and rad.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain, tip_jacobian
from planecal.core.problem import PlaneProblem, is_length
from planecal.identification.identify import Calibration
from planecal.identification.priors import Tolerances, parameter_group

FloatArray = npt.NDArray[np.float64]

TIP_STD_CONFIGURATIONS = 1000
"""Random configurations the predicted tip std is averaged over; also the most touch poses
the frame-free prediction uses (evenly spaced in the data's order beyond that)."""
PRIOR_BOUND_RATIO = 0.9
PRIOR_PART_RATIO = 0.5
"""A direction whose posterior variance is above this fraction of its prior variance is
counted in the prior part of the frame-free prediction (the touches barely see it)."""


def predicted_tip_std(problem: PlaneProblem, cal: Calibration, *,
                      count: int = TIP_STD_CONFIGURATIONS,
                      rng: np.random.Generator | None = None) -> dict[str, float | int]:
    """Mean and worst predicted 3-D tip std (mm) over ``count`` random configurations.

    Configurations are uniform within the span of the touches' joint readings (poses the
    robot reached). The std of configuration k is sqrt(trace(J_k C J_k^T)) with J_k the tip
    Jacobian w.r.t. the free robot parameters (set-up parameters excluded) and C their block
    of the calibration's covariance.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    model = cal.model
    robot = [k for k, nm in enumerate(cal.free)
             if nm in model.names and parameter_group(nm, model) != "setup"]
    lo, hi = problem.theta.min(axis=0), problem.theta.max(axis=0)
    theta = lo + (hi - lo) * rng.random((count, problem.theta.shape[1]))
    if not robot:
        return {"mean": 0.0, "max": 0.0, "configurations": count}
    cols = [model.index(cal.free[k]) for k in robot]
    J = tip_jacobian(model.params, theta).d_params[:, :, cols]  # (K, 3, N_r)
    C = cal.covariance[np.ix_(robot, robot)]
    var = np.einsum("kij,jl,kil->k", J, C, J)
    std = np.sqrt(np.clip(var, 0.0, None))
    return {"mean": float(std.mean()), "max": float(std.max()), "configurations": count}


def frame_free_rows(points: FloatArray, rotations: FloatArray, J: FloatArray) -> FloatArray:
    """(3M, N): the tip Jacobian ``J`` (M, 3, N) with the part an external instrument absorbs
    removed: its own rigid frame (3 rotations about its origin, 3 translations) and the
    marker's position on the last link (3, along the last frame's axes ``rotations``
    (M, 3, 3)), at tip ``points`` (M, 3) mm. Least-squares projection on the complement of
    those 9 columns (method note section 9)."""
    M = points.shape[0]
    G = np.zeros((M, 3, 9))
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    # d p / d omega = omega x p  ->  -[p]x
    G[:, 0, 1], G[:, 0, 2] = pz, -py
    G[:, 1, 0], G[:, 1, 2] = -pz, px
    G[:, 2, 0], G[:, 2, 1] = py, -px
    G[:, :, 3:6] = np.eye(3)
    G[:, :, 6:9] = rotations
    Gs = G.reshape(3 * M, 9)
    Js = J.reshape(3 * M, -1)
    coef = np.linalg.lstsq(Gs, Js, rcond=None)[0]
    return Js - Gs @ coef


def frame_free_tip_std(problem: PlaneProblem, cal: Calibration, *, unmodelled_mm: float = 0.0,
                       noise_mm: float | None = None,
                       count: int = TIP_STD_CONFIGURATIONS) -> dict[str, object]:
    """The predicted 3-D error that an external instrument sees (mm), at the touch poses.

    A laser tracker fits its own frame (6) and the marker on the last link (3), so it sees
    only the part of the tip covariance orthogonal to those 9 directions (``S_ff``, method
    note section 9). Evaluated at the calibration's own poses (at most ``count``, evenly
    spaced): a calibration is only claimed inside the span it saw.

    Three parts, summed in quadrature (each an RMS over the poses):

    - ``prior``: the posterior covariance along directions the touches barely see (posterior
      variance above ``PRIOR_PART_RATIO`` of the prior's): what rests on the tolerances;
    - ``noise``: the data-determined rest, as it would be with only the touches'
      repeatability ``noise_mm`` behind it (the covariance scales with the noise variance);
    - ``unmodelled``: the rest of the data-determined part (the touches weighted below their
      count, ``identification.conflict``) and the unmodelled error itself in 3-D:
      ``sqrt(3) unmodelled_mm``, the misfit along the normals beyond the repeatability, taken
      as one component of an error with no preferred direction (an upper estimate: a probe
      that is not a sphere adds to the misfit, not to the robot's 3-D error).

    Returns ``{"mean": RMS over the poses, "max": the worst pose, "configurations": M,
    "parts": {"noise", "unmodelled", "prior"}}`` (mm).
    """
    model = cal.model
    robot = [k for k, nm in enumerate(cal.free)
             if nm in model.names and parameter_group(nm, model) != "setup"]
    theta = problem.theta
    if theta.shape[0] > count:
        theta = theta[np.linspace(0, theta.shape[0] - 1, count).round().astype(int)]
    M = theta.shape[0]
    direct = np.sqrt(3.0) * max(float(unmodelled_mm), 0.0)
    if not robot or M < 4:
        tot = direct
        return {"mean": tot, "max": tot, "configurations": M,
                "parts": {"noise": 0.0, "unmodelled": direct, "prior": 0.0}}
    cols = [model.index(cal.free[k]) for k in robot]
    tj = tip_jacobian(model.params, theta)
    rot = chain(model.params, theta).tip_rotation
    A = frame_free_rows(tj.tip, rot, tj.d_params[:, :, cols])
    C = cal.covariance[np.ix_(robot, robot)]
    prior = (cal.settings or {}).get("prior_std") or {}
    p = np.array([prior.get(cal.free[k], np.inf) for k in robot], dtype=float)
    finite = np.isfinite(p)
    C_prior = np.zeros_like(C)
    C_data = C
    if finite.any():
        # split in prior units along the eigen-directions of the posterior
        sc = np.where(finite, p, 1.0)
        post = C / np.outer(sc, sc)
        w, V = np.linalg.eigh(0.5 * (post + post.T))
        # directions the prior bounds: posterior variance near the prior's (only where the
        # direction lies in the finite-prior block)
        weight = np.sum(V[finite] ** 2, axis=0)
        weak = (w > PRIOR_PART_RATIO) & (weight > 0.5)
        Pw = (V[:, weak] * w[weak]) @ V[:, weak].T
        C_prior = Pw * np.outer(sc, sc)
        C_data = C - C_prior
    sigma_used = float(problem.plane_sigma or 0.0)
    if cal.method == "nls":
        sigma_used = float(np.sqrt(np.sum(cal.residuals_after**2) / max(cal.dof, 1)))
    frac = 1.0 if noise_mm is None or sigma_used <= 0 else min((noise_mm / sigma_used) ** 2, 1.0)

    def per_pose(Cx: FloatArray) -> FloatArray:
        v = np.einsum("ij,jk,ik->i", A, Cx, A).reshape(M, 3).sum(axis=1)
        return np.clip(v, 0.0, None)

    v_prior = per_pose(C_prior)
    v_data = per_pose(C_data)
    v_noise = frac * v_data
    v_unmod = (1 - frac) * v_data + direct**2
    total = v_prior + v_noise + v_unmod
    return {"mean": float(np.sqrt(total.mean())), "max": float(np.sqrt(total.max())),
            "configurations": M,
            "parts": {"noise": float(np.sqrt(v_noise.mean())),
                      "unmodelled": float(np.sqrt(v_unmod.mean())),
                      "prior": float(np.sqrt(v_prior.mean()))}}


def prior_bound(cal: Calibration) -> list[str]:
    """Free parameters whose posterior std is above 90% of their finite prior std."""
    prior = (cal.settings or {}).get("prior_std") or {}
    out = []
    for nm, p in prior.items():
        if np.isfinite(p) and nm in cal.std and cal.std[nm] > PRIOR_BOUND_RATIO * p:
            out.append(nm)
    return out


SCALE_NOMINAL_WARNING = (
    "the absolute scale rests on unmeasured nominal length(s) ({what}): plane touches "
    "cannot see the robot's size, so every calibrated length is only as right as they are; "
    "give a measured length ({hint}) or the known separation of two parallel planes "
    "(option separations)")
SCALE_HINT = "option fixed={name}=MM with the length you measured; {name}, nominal {value:g} " \
    "mm, is this robot's longest calibrated link length"
"""The example of the scale warning, for this robot's own longest calibrated length."""
FRAME_STATEMENT = (
    "the base frame is not calibrated by a plane: touches see the robot relative to the "
    "planes, never relative to its base, so the exported robot keeps its first link where "
    "the nominal description has it (axis 1, joint 1's offset and its height along axis 1: "
    "the entries marked not determined) and everything after it is calibrated")


MIRROR_STATEMENT = (
    "the handedness: a robot and its mirror image (every joint sign and joint offset "
    "flipped, every twist negated, the tool's y negated) touch the mirrored planes at the "
    "same joint readings, so plane touches cannot tell them apart; the joint signs and "
    "twists of the description are taken as given (check a joint's direction by moving it)")


def longest_length(cal: Calibration) -> tuple[str, float] | None:
    """The free link length (not set-up, not the probe) of largest magnitude: (name, mm)."""
    lengths = [(nm, cal.values[nm]) for nm in cal.free if nm in cal.nominal.names
               and is_length(nm) and parameter_group(nm, cal.nominal) == "length"]
    return max(lengths, key=lambda t: abs(t[1]), default=None)


def scale_info(problem: PlaneProblem, cal: Calibration, *, given: tuple[str, ...] = (),
               terms: dict[str, tuple[str, float, bool]] | None = None,
               hint: tuple[str, float] | None = None) -> dict:
    """What sets the absolute scale of this calibration.

    Parameters
    ----------
    given : identification names whose held value the user gave (measured).
    terms : identification name -> (the user's entry label, e.g. 'joint4.d', its value mm,
        given) for held lengths that are a DH-table entry of a robot description.
    hint : (name, nominal mm) of the length the warning suggests measuring (a description's
        entry, e.g. ('joint4.d', 335.0)); default ``longest_length``.

    Returns
    -------
    dict with ``statement`` (one sentence), ``source`` ('separation', 'held length',
    'prior'), ``lengths`` [{name, entry, value_mm, given}], ``measured`` (False when the
    scale rests on a nominal value) and ``warning`` (a sentence, or None).
    """
    terms = terms or {}
    seps = [sp for sp in problem.planes if sp.offset_known is not None]
    if seps:
        return {"statement": "the scale rests on the known separation of plane(s) "
                + ", ".join(f"'{sp.label}' ({sp.offset_known:g} mm)" for sp in seps),
                "source": "separation", "lengths": [], "measured": True, "warning": None}
    values = cal.fixed_values or {}
    held = [nm for nm in cal.fixed if nm in cal.nominal.names and is_length(nm)
            and parameter_group(nm, cal.nominal) != "setup" and abs(values.get(nm, 0.0)) > 1.0]
    lengths: list[dict] = []
    for nm in held:
        if nm in terms:
            label, v, was_given = terms[nm]
        else:
            label, v, was_given = nm, values[nm], nm in given
        lengths.append({"name": nm, "entry": label, "value_mm": round(float(v), 6),
                        "given": bool(was_given)})
    text = ", ".join(f"{ln['entry']} = {ln['value_mm']:.6g} mm "
                     f"({'given' if ln['given'] else 'nominal'})" for ln in lengths)
    measured = any(ln["given"] for ln in lengths)
    nominal = [str(ln["entry"]) for ln in lengths if not ln["given"]]
    if lengths:
        statement = f"the scale rests on the held length(s) {text}"
        if cal.method == "map":
            statement += " and the tolerance prior of the other link lengths"
        source = "held length"
    elif cal.method == "map":
        statement = ("the scale rests on the tolerance prior of the link lengths, i.e. on the "
                     "nominal link lengths (plane touches cannot see the scale)")
        source = "prior"
        nominal = ["the nominal link lengths through the tolerance prior"]
    else:
        statement = "no length is held: the scale is determined only through the prior"
        source = "prior"
        nominal = ["the prior mean of the link lengths"]
    hint = hint or longest_length(cal)
    example = "option fixed=NAME=MM" if hint is None else SCALE_HINT.format(
        name=hint[0], value=round(hint[1], 4))
    warning = None if measured else SCALE_NOMINAL_WARNING.format(what="; ".join(nominal),
                                                                 hint=example)
    return {"statement": statement, "source": source, "lengths": lengths,
            "measured": measured, "warning": warning}


def scale_statement(problem: PlaneProblem, cal: Calibration, **kwargs) -> str:
    """One sentence: what sets the absolute scale of this calibration (``scale_info``)."""
    return str(scale_info(problem, cal, **kwargs)["statement"])


def limits_text(problem: PlaneProblem, cal: Calibration, tip: dict[str, float | int],
                scale: str | None = None) -> list[str]:
    """The 'what a plane cannot check' lines of a summary (``scale``: the scale sentence,
    default ``scale_statement``)."""
    lines = [f"predicted 3-D tip std over the touched workspace: mean {tip['mean']:.3f} mm, "
             f"worst {tip['max']:.3f} mm ({tip['configurations']} random configurations; "
             "robot parameters only, not the base frame)",
             "scale: " + (scale or scale_statement(problem, cal)),
             "frame: " + FRAME_STATEMENT,
             "not checked by plane touches: the base frame (a plane fixes 3 of its 6 degrees "
             "of freedom) and the geometry between planes (each plane's pose is fitted); "
             "check 3-D accuracy with external points (planecal accuracy)",
             "not checked by plane touches: " + MIRROR_STATEMENT]
    bound = prior_bound(cal)
    if bound:
        lines.append(f"resting on the prior, not on the data ({len(bound)}): "
                     + ", ".join(bound[:12]) + (" ..." if len(bound) > 12 else ""))
    return lines


def held_sensitivity(problem: PlaneProblem, cal: Calibration, kept: npt.NDArray[np.bool_],
                     tolerances: Tolerances) -> dict:
    """What the held parameters can cost: the std with their possible errors included.

    A held (fixed, auto-fixed or frozen-joint) parameter is taken as exact, and the reported
    std are conditional on that: if it is wrong, the free parameters absorb its error. With
    the sensitivity G = -C J^T J_h / s^2 of the estimate to the held parameters (C the
    reported covariance, J and J_h the Jacobians of the kept touches, s^2 the residual
    variance the covariance uses), and the held values wrong by the stated ``tolerances``
    (by kind: joint zeros, lengths, twists, probe; set-up parameters and structurally
    defined ones are not counted), the honest covariance is C + G T G^T.

    Returns ``{"held": [names], "tolerance": {name: std (mm, rad)}, "std": {free: std with
    the held errors (mm, rad)}, "inflation_max": max ratio to the conditional std}``.
    """
    model = problem.model
    defined = set(model.defined_names())
    held = [nm for nm in problem.fixed if nm in model.names and nm not in defined
            and parameter_group(nm, model) != "setup"]
    out: dict = {"held": held, "tolerance": {}, "std": dict(cal.std), "inflation_max": 1.0}
    if not held or not cal.free:
        return out
    tol = {nm: tolerances.std_of(parameter_group(nm, model)) for nm in held}
    out["tolerance"] = tol
    hidx = np.array([problem.index(nm) for nm in held], dtype=np.intp)
    if cal.gram_all is not None and kept.all() and cal.poses == problem.count:
        JtJh = cal.gram_all[np.ix_(problem.free_index(), hidx)]  # a blocked fit's own
    else:
        phi = problem.solution_phi(cal.values)
        sub = problem.subset(kept)
        K = sub.loop()(phi, sub.theta)[1][:, 0, :]
        JtJh = K[:, sub.free_index()].T @ K[:, hidx]
    if cal.method == "nls":
        s2 = float(np.sum(cal.residuals_after**2)) / max(cal.dof, 1)
    else:
        sigma = (cal.settings or {}).get("plane_sigma_mm") or 1.0
        s2 = float(sigma) ** 2
    G = -cal.covariance @ JtJh / s2
    T = np.diag([tol[nm] ** 2 for nm in held])
    total = cal.covariance + G @ T @ G.T
    std = np.sqrt(np.clip(np.diag(total), 0.0, None))
    base = np.array([cal.std[nm] for nm in cal.free])
    out["std"] = {nm: float(v) for nm, v in zip(cal.free, std, strict=True)}
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(base > 0, std / base, 1.0)
    out["inflation_max"] = float(np.max(ratio))
    return out


def held_text(info: dict, tolerances: Tolerances) -> str | None:
    """One line on what the std are conditional on, or None when nothing is held."""
    if not info["held"]:
        return None
    return (f"the std are conditional on the held parameters ({', '.join(info['held'])}) "
            "being exact; with them wrong by the stated tolerances (joint zeros "
            f"{tolerances.offset_rad * 1e3:g} mrad, lengths {tolerances.length_mm:g} mm, "
            f"twists {tolerances.twist_rad * 1e3:g} mrad, probe {tolerances.tool_mm:g} mm) the "
            f"std grow by up to {info['inflation_max']:.3g}x (std_with_held in RESULT.json)")
