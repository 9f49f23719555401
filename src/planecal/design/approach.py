"""Approach, guarded-move and via targets of planned touches, and the moves between them.

The kinematics of a touch programme (``output.program`` writes it as text):

- ``approach_targets`` / ``description_approach_targets``: on the nominal robot, the joint
  targets ``approach_mm`` above each touch along the plane normal and ``overshoot_mm``
  beyond it (the end of the guarded move), with the probe orientation of the planned touch;
- ``program_targets``: those targets for every touch of a plan, and why a touch cannot be
  run (a target out of reach, or an approach that does not keep clear of the robot's base
  and the planes, ``design.clearance``);
- ``touch_order`` (plane by plane, short joint moves), ``nearest_turns`` (no full-turn
  unwinding of a multi-turn joint) and ``free_moves`` (each joint move between approach
  targets sampled against the planes; a via pair above the touches where it comes near
  one, or a warning): the sequence.

Lengths mm, angles rad.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain
from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.ik import numerical_ik
from planecal.data.numik import limits_of, pose, solve
from planecal.design.clearance import (
    KeepOut,
    description_arm,
    model_arm,
    plane_clearance,
    violations,
)
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ProgramSettings:
    """Motion settings of a touch programme (mm, mm/s, deg/s).

    approach_mm : start of the guarded move, above the point along the plane normal.
    overshoot_mm : end of the guarded move, beyond the planned point (the real plane can be
        off the nominal one by the calibration errors); the move stops at contact before.
    contact_speed_mm_s : guarded-move speed (slow: the stopping distance grows with it).
    retract_speed_mm_s : speed of the retract along the normal.
    joint_speed_deg_s, joint_accel_deg_s2 : free joint moves between approach points.
    linear_accel_mm_s2 : acceleration of the linear moves.
    move_speed_mm_s : speed of the linear moves up to and down from a via pair (where a
        joint move between approach points would come near a plane, ``free_moves``).
    """

    approach_mm: float = 50.0
    overshoot_mm: float = 10.0
    contact_speed_mm_s: float = 5.0
    retract_speed_mm_s: float = 50.0
    joint_speed_deg_s: float = 20.0
    joint_accel_deg_s2: float = 40.0
    linear_accel_mm_s2: float = 100.0
    move_speed_mm_s: float = 100.0

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not np.isfinite(v) or v <= 0:
                raise InputError(f"programme setting {k} = {v}: must be a positive number")


def approach_targets(model: Model, theta: FloatArray, normals: FloatArray,
                     settings: ProgramSettings
                     ) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """Joint targets above each touch (approach) and beyond it (end of the guarded move).

    Parameters
    ----------
    model : the model the touches were planned on
    theta : (m, n) planned joint readings at the touches, rad
    normals : (m, 3) unit plane normals in frame -1, pointing to the robot's side

    Returns q_above, q_beyond (m, n) rad and ok (m,): both targets converged and lie in the
    joint limits in the touch's own turn of every joint (the guarded move starts at the
    touch's posture, so no joint may reach a limit by a whole turn). The probe orientation of
    each touch is kept; damped Newton from the touch pose.
    """
    (q_above, q_beyond), ok = _model_moved(model, theta, normals,
                                           (settings.approach_mm, -settings.overshoot_mm))
    return q_above, q_beyond, ok


def _model_moved(model: Model, theta: FloatArray, normals: FloatArray,
                 dists: tuple[float, ...]) -> tuple[list[FloatArray], npt.NDArray[np.bool_]]:
    """Readings with the tip moved by each of ``dists`` (mm) along the normals, the
    orientation kept (damped Newton from ``theta``), and whether all converged in limits."""
    theta = np.atleast_2d(np.asarray(theta, float))
    n = np.asarray(normals, float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    fk = chain(model.params, theta)
    tip, rot = fk.tip, fk.tip_rotation
    ok = np.ones(theta.shape[0], bool)
    out = []
    for dist in dists:
        q, conv = numerical_ik(model, tip + dist * n, rot, theta, tol_mm=1e-8)
        ok &= conv
        if model.joint_limits is not None:
            lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
            # the reading nearest the planned one among its whole-turn equivalents: the
            # guarded move is a short linear move, so no joint may go a turn away from the
            # touch to stay in its limits (that target is not reachable from the touch)
            q = theta + (q - theta + np.pi) % (2 * np.pi) - np.pi
            ok &= np.all((q >= lo - 1e-9) & (q <= hi + 1e-9), axis=1)
        out.append(q)
    return out, ok


def description_approach_targets(desc: RobotDescription, theta: FloatArray,
                                 normals: FloatArray, settings: ProgramSettings
                                 ) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """``approach_targets`` for a robot description (base frame, numerical IK).

    ``normals`` (m, 3) are unit plane normals in the base frame pointing to the robot's
    side. The targets put the probe point ``settings.approach_mm`` above the planned tip
    along the normal and ``settings.overshoot_mm`` beyond it, with the whole orientation of
    the last link frame of the planned touch (probe axis and spin), by damped least squares
    from the planned readings within the joint limits (``data.numik.solve``).
    """
    (q_above, q_beyond), ok = _description_moved(
        desc, theta, normals, (settings.approach_mm, -settings.overshoot_mm))
    return q_above, q_beyond, ok


def _description_moved(desc: RobotDescription, theta: FloatArray, normals: FloatArray,
                       dists: tuple[float, ...]
                       ) -> tuple[list[FloatArray], npt.NDArray[np.bool_]]:
    """``_model_moved`` for a description (numerical IK within the joint limits)."""
    theta = np.atleast_2d(np.asarray(theta, float))
    n = np.asarray(normals, float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    p = pose(desc, theta)
    assert p.xaxis is not None
    xaxis = p.xaxis
    ok = np.ones(theta.shape[0], bool)
    out = []
    for dist in dists:
        # from the planned reading, within the limits: a target that a limit keeps out of
        # reach is not retried a whole turn away (the move from the touch could not reach
        # it without unwinding that joint a turn)
        q, conv = solve(desc, p.tip + dist * n, p.axis, theta, xaxis=xaxis, max_iter=200,
                        tol_mm=1e-8)
        ok &= conv
        out.append(q)
    return out, ok


def moved_targets(robot: Model | RobotDescription, theta: FloatArray, normals: FloatArray,
                  dist: float) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """(m, n) readings with the tip ``dist`` mm along the (m, 3) normals from where
    ``theta`` puts it, the last frame's orientation kept, and (m,) converged in limits."""
    if isinstance(robot, RobotDescription):
        (q,), ok = _description_moved(robot, theta, normals, (dist,))
    else:
        (q,), ok = _model_moved(robot, theta, normals, (dist,))
    return q, ok


@dataclass(frozen=True)
class ProgramTargets:
    """The programme of each planned touch (``program_targets``).

    Attributes
    ----------
    q_touch, q_above, q_beyond : (m, n) rad, the planned readings, the approach target and
        the end of the guarded move
    tips : (m, 3) mm, the planned probe tip points (frame of ``frame``)
    normals : (m, 3) unit plane normals towards the robot (same frame)
    reasons : (m,) why a touch cannot be programmed ('' when it can): a target out of reach
        or of the joint limits, or an approach that does not keep clear
        (``design.clearance.violations``)
    frame : 'plane' (an identification model's frame -1) or 'base' (a description)
    """

    q_touch: FloatArray
    q_above: FloatArray
    q_beyond: FloatArray
    tips: FloatArray
    normals: FloatArray
    reasons: tuple[str, ...]
    frame: str

    @property
    def ok(self) -> npt.NDArray[np.bool_]:
        return np.array([not r for r in self.reasons], dtype=bool)

    def subset(self, index: npt.ArrayLike) -> ProgramTargets:
        i = np.flatnonzero(index) if np.asarray(index).dtype == bool else np.asarray(index)
        return ProgramTargets(self.q_touch[i], self.q_above[i], self.q_beyond[i],
                              self.tips[i], self.normals[i],
                              tuple(self.reasons[k] for k in i), self.frame)


def _arm_and_tip(robot: Model | RobotDescription, q: FloatArray
                 ) -> tuple[FloatArray, FloatArray]:
    """(m, f, 3) joint origins and flange, (m, 3) tip, in the robot's frame."""
    if isinstance(robot, RobotDescription):
        return description_arm(robot, q), pose(robot, q).tip
    return model_arm(robot, q), chain(robot.params, q).tip


def program_targets(robot: Model | RobotDescription, touches: Touches, keep_out: KeepOut,
                    settings: ProgramSettings | None = None) -> ProgramTargets:
    """Approach and guarded-move targets of every touch, and why a touch cannot be run.

    The normals are the planes' (``keep_out.inward``, negated: towards the robot); the
    targets come from ``approach_targets`` (an identification model) or
    ``description_approach_targets`` (a description). A touch is refused when a target is
    out of reach or of the joint limits, or when the approach (the approach point, the
    segment down to the touch, the arm at the touch and at the approach target) does not
    keep clear of the robot's base and the planes (``design.clearance.violations``).
    """
    s = settings or ProgramSettings()
    if abs(keep_out.approach_mm - s.approach_mm) > 1e-9:
        keep_out = replace(keep_out, approach_mm=s.approach_mm)
    theta = np.atleast_2d(touches.theta)
    own = _plane_rows(keep_out, touches)
    normals = -keep_out.inward[own]
    if isinstance(robot, RobotDescription):
        q_above, q_beyond, reach_ok = description_approach_targets(robot, theta, normals, s)
        frame = "base"
    else:
        q_above, q_beyond, reach_ok = approach_targets(robot, theta, normals, s)
        frame = "plane"
    arm_t, tips = _arm_and_tip(robot, theta)
    arm_a, tip_a = _arm_and_tip(robot, q_above)
    why = violations(keep_out, tips, None if touches.plane is None else touches.plane,
                     arm=np.concatenate([arm_t, arm_a], axis=1), approach=tip_a)
    reasons = tuple(
        ("approach or guarded-move end out of reach or of the joint limits" if not r else w)
        for r, w in zip(reach_ok, why, strict=True))
    if touches.points is not None and frame == "plane":
        tips = np.asarray(touches.points, dtype=float)
    return ProgramTargets(theta, q_above, q_beyond, tips, normals, reasons, frame)


def _plane_rows(k: KeepOut, touches: Touches) -> npt.NDArray[np.intp]:
    if touches.plane is None:
        return np.zeros(touches.count, dtype=np.intp)
    where = {lab: i for i, lab in enumerate(k.labels)}
    if any(lab not in where for lab in touches.plane):
        raise InputError("the plan's plane labels are not among the planes given")
    return np.array([where[lab] for lab in touches.plane], dtype=np.intp)


FREE_MOVE_SAMPLES = 24
"""Points along each joint move between approach targets checked against the planes."""
VIA_HEIGHTS_MM = (100.0, 200.0, 350.0, 500.0)
"""Heights above the approach points (along the normals) tried for a via pair, lowest
first, where the direct joint move comes near a plane."""


@dataclass(frozen=True)
class FreeMoves:
    """How the programme moves to each touch's approach target (``free_moves``).

    Attributes
    ----------
    via : (m, 2, n) rad, NaN where none: for touch i, the via pair: up from the previous
        approach target along its normal (a linear move), then a joint move to above touch
        i, then down along its normal (linear) to its approach target
    via_mm : (m,) the via height above the approach points, mm (0: a direct joint move)
    warnings : (m,) '' or why no move found keeps clear (the direct joint move is written)
    """

    via: FloatArray
    via_mm: FloatArray
    warnings: tuple[str, ...]


def _path_clearance(robot: Model | RobotDescription, keep_out: KeepOut, q: FloatArray
                    ) -> FloatArray:
    """(m, k) smallest clearance of the tip, joint origins and flange at (m, n) readings
    before each plane (mm; negative: behind it)."""
    arm, tip = _arm_and_tip(robot, q)
    return plane_clearance(keep_out, np.concatenate([arm, tip[:, None, :]], axis=1)).min(axis=1)


def _joint_move_clearance(robot: Model | RobotDescription, keep_out: KeepOut,
                          q_from: FloatArray, q_to: FloatArray) -> FloatArray:
    """(t, k) smallest clearance before each plane along joint moves (t, n) -> (t, n),
    sampled at the ``FREE_MOVE_SAMPLES`` - 2 inner points."""
    s = np.linspace(0.0, 1.0, FREE_MOVE_SAMPLES)[1:-1]
    path = q_from[:, None, :] + s[None, :, None] * (q_to - q_from)[:, None, :]
    c = _path_clearance(robot, keep_out, path.reshape(-1, q_from.shape[1]))
    return c.reshape(q_from.shape[0], s.size, -1).min(axis=1)


def nearest_turns(robot: Model | RobotDescription, targets: ProgramTargets) -> ProgramTargets:
    """The targets with each touch's readings moved by whole turns, joint by joint, to lie
    nearest the previous touch's approach target within the joint limits (a multi-turn
    joint, e.g. a UR's +-360 deg, would else unwind a full turn in a joint move and sweep
    the arm through a plane). The same shift for the touch, approach and guarded-move end:
    the same posture."""
    if isinstance(robot, RobotDescription):
        lo, hi = limits_of(robot)
    elif robot.joint_limits is not None:
        lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    else:
        return targets
    qt, qa, qb = targets.q_touch.copy(), targets.q_above.copy(), targets.q_beyond.copy()
    for i in range(1, qa.shape[0]):
        shift = 2 * np.pi * np.round((qa[i - 1] - qa[i]) / (2 * np.pi))
        for k in np.flatnonzero(shift):
            for sh in (shift[k], 0.0):  # the nearest turn if all three stay within limits
                v = np.array([qt[i, k], qa[i, k], qb[i, k]]) + sh
                if np.all((v >= lo[k] - 1e-9) & (v <= hi[k] + 1e-9)):
                    qt[i, k], qa[i, k], qb[i, k] = v
                    break
    return replace(targets, q_touch=qt, q_above=qa, q_beyond=qb)


def touch_order(q_above: FloatArray, labels: tuple[str, ...] | None) -> npt.NDArray[np.intp]:
    """(m,) an order of the touches with short joint moves: plane by plane (in the order
    they first appear), and within a plane always the nearest next approach target (the
    largest joint change, which sets a joint move's time), starting from the touch nearest
    the previous plane's last."""
    q = np.atleast_2d(np.asarray(q_above, dtype=float))
    m = q.shape[0]
    labs = labels if labels is not None else ("",) * m
    order: list[int] = []
    for lab in dict.fromkeys(labs):
        left = [i for i in range(m) if labs[i] == lab]
        while left:
            if order:
                d = np.abs(q[left] - q[order[-1]]).max(axis=1)
                nxt = left[int(np.argmin(d))]
            else:
                nxt = left[0]
            order.append(nxt)
            left.remove(nxt)
    return np.array(order, dtype=np.intp)


def free_moves(robot: Model | RobotDescription, targets: ProgramTargets, keep_out: KeepOut
               ) -> FreeMoves:
    """The moves between touches, checked against the planes.

    The move from the previous touch's approach target to the next is a joint move when
    the tip, the joint origins and the flange keep ``keep_out.plane_mm`` before every plane
    at ``FREE_MOVE_SAMPLES`` points of it (a joint move is a straight line in joint space:
    the probe swings about the wrist and can dip below the approach height). Else it goes
    through a via pair at the lowest of ``VIA_HEIGHTS_MM`` above both approach points that
    keeps clear (the linear moves along the normals keep the tip on the robot's side of
    every plane: that side is convex; the via targets themselves and the joint move between
    them are checked). Else the direct joint move is kept with a warning naming the plane
    and the smallest clearance. The move to the first target (from where the robot stands)
    is not checked.
    """
    qa = targets.q_above
    m, n = qa.shape
    via = np.full((m, 2, n), np.nan)
    via_mm = np.zeros(m)
    warn = [""] * m
    if m < 2:
        return FreeMoves(via, via_mm, tuple(warn))
    low = _joint_move_clearance(robot, keep_out, qa[:-1], qa[1:])  # (m - 1, k)
    todo = np.flatnonzero(low.min(axis=1) < keep_out.plane_mm)
    for h in VIA_HEIGHTS_MM:
        if todo.size == 0:
            break
        up, ok_up = moved_targets(robot, qa[todo], targets.normals[todo], h)
        down, ok_down = moved_targets(robot, qa[todo + 1], targets.normals[todo + 1], h)
        ok = ok_up & ok_down
        ok &= _path_clearance(robot, keep_out, up).min(axis=1) >= keep_out.plane_mm
        ok &= _path_clearance(robot, keep_out, down).min(axis=1) >= keep_out.plane_mm
        ok &= _joint_move_clearance(robot, keep_out, up, down).min(axis=1) >= keep_out.plane_mm
        done = todo[ok]
        via[done + 1, 0], via[done + 1, 1], via_mm[done + 1] = up[ok], down[ok], h
        todo = todo[~ok]
    for i in todo:
        p = int(np.argmin(low[i]))
        side = "behind" if low[i, p] < 0 else "within"
        warn[i + 1] = (f"the joint move to this approach passes {side} plane "
                       f"'{keep_out.labels[p] or 'the plane'}' ({low[i, p]:.0f} mm, keep "
                       f"{keep_out.plane_mm:g}), and no via up to {VIA_HEIGHTS_MM[-1]:g} mm "
                       "above the approach points keeps clear: check it, or teach a via point")
    return FreeMoves(via, via_mm, tuple(warn))


