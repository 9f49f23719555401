"""Touch programmes: the planned touches as a programme a robot can run.

``approach_targets`` computes, on the nominal model, the joint targets above each touch
point along the plane normal and just beyond it (the end of the guarded move), keeping
the probe orientation of the planned touch. ``urscript`` and ``program_json`` are pure
functions of joint targets (rad), tip points (mm) and plane normals -> text:

* URScript for Universal Robots (e-Series, PolyScope >= 5.4: ``tool_contact`` and
  ``get_actual_joint_positions_history``): per touch an approach (joint move above the
  point), a slow guarded linear move along the normal that stops on contact, the joint
  positions at contact written to the log, and a retract along the normal;
* JSON: the same targets and approach vectors for any other controller or MoveIt.

Both carry the safety caveats in their header. Units: mm and rad in the arguments; the
URScript uses the controller's SI units (m, m/s, rad, rad/s).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain
from planecal.core.model import Model
from planecal.data.ik import numerical_ik
from planecal.data.numik import limits_of, pose, solve
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]

FORMATS = ("urscript", "json")
JSON_FORMAT = "planecal touch programme 1"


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
    """

    approach_mm: float = 50.0
    overshoot_mm: float = 10.0
    contact_speed_mm_s: float = 5.0
    retract_speed_mm_s: float = 50.0
    joint_speed_deg_s: float = 20.0
    joint_accel_deg_s2: float = 40.0
    linear_accel_mm_s2: float = 100.0

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not np.isfinite(v) or v <= 0:
                raise InputError(f"programme setting {k} = {v}: must be a positive number")


def safety_lines(s: ProgramSettings) -> list[str]:
    """The caveats every programme states in its header."""
    return [
        "SAFETY: this programme was generated from the NOMINAL model; the real plane and "
        "robot differ from it by the very errors the calibration is to find.",
        "Check every target in simulation or step by step at a reduced speed (speed "
        "slider) before running it, with the emergency stop at hand; keep people out of "
        "the robot's reach.",
        "The joint targets are the model's joint readings; check that they match your "
        "controller's joint zeros and directions.",
        f"Approach: a free JOINT move to {s.approach_mm:g} mm above each point along the "
        "plane normal; joint moves are not straight lines and are not checked for "
        "collisions: they can pass closer to the plane or to fixtures than that distance.",
        f"Guarded move: linear along the normal at {s.contact_speed_mm_s:g} mm/s, at most "
        f"{s.approach_mm + s.overshoot_mm:g} mm (to {s.overshoot_mm:g} mm beyond the "
        "planned point); make sure the probe tolerates that overtravel if no contact is "
        "detected.",
        f"Retract: linear along the normal at {s.retract_speed_mm_s:g} mm/s back to the "
        "approach point. Free moves at "
        f"{s.joint_speed_deg_s:g} deg/s.",
    ]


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
    joint limits (a reading may move by whole turns to get there). The probe orientation of
    each touch is kept; damped Newton from the touch pose.
    """
    theta = np.atleast_2d(np.asarray(theta, float))
    n = np.asarray(normals, float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    fk = chain(model.params, theta)
    tip, rot = fk.tip, fk.tip_rotation
    ok = np.ones(theta.shape[0], bool)
    out = []
    for dist in (settings.approach_mm, -settings.overshoot_mm):
        q, conv = numerical_ik(model, tip + dist * n, rot, theta, tol_mm=1e-8)
        ok &= conv
        if model.joint_limits is not None:
            lo, hi = model.joint_limits[:, 0], model.joint_limits[:, 1]
            # the reading nearest the planned one among its whole-turn equivalents
            q = theta + (q - theta + np.pi) % (2 * np.pi) - np.pi
            shifted = np.where(q < lo, q + 2 * np.pi, np.where(q > hi, q - 2 * np.pi, q))
            q = np.where((q < lo) | (q > hi), shifted, q)
            ok &= np.all((q >= lo - 1e-9) & (q <= hi + 1e-9), axis=1)
        out.append(q)
    return out[0], out[1], ok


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
    theta = np.atleast_2d(np.asarray(theta, float))
    n = np.asarray(normals, float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    p = pose(desc, theta)
    assert p.xaxis is not None
    xaxis = p.xaxis
    lo, hi = limits_of(desc)
    # the whole-turn equivalent nearest the middle of the range, for a joint that the
    # planned reading puts near a limit of a multi-turn range (UR: +-360 deg)
    turned = theta - 2 * np.pi * np.round((theta - (lo + hi) / 2) / (2 * np.pi))
    turned = np.where((turned >= lo) & (turned <= hi), turned, theta)
    ok = np.ones(theta.shape[0], bool)
    out = []
    for dist in (settings.approach_mm, -settings.overshoot_mm):
        target = p.tip + dist * n
        q, conv = solve(desc, target, p.axis, theta, xaxis=xaxis, max_iter=200,
                        tol_mm=1e-8)
        bad = np.flatnonzero(~conv)
        if bad.size:  # a limit in the way: from the turned reading
            q2, c2 = solve(desc, target[bad], p.axis[bad], turned[bad], xaxis=xaxis[bad],
                           max_iter=200, tol_mm=1e-8)
            q[bad[c2]], conv[bad[c2]] = q2[c2], True
        ok &= conv
        out.append(q)
    return out[0], out[1], ok


def _vec(v: FloatArray, fmt: str = ".6f") -> str:
    return "[" + ", ".join(f"{x:{fmt}}" for x in v) + "]"


def _frame_name(frame: str) -> str:
    if frame not in ("plane", "base"):
        raise InputError(f"programme frame '{frame}': 'plane' or 'base'")
    return "plane frame" if frame == "plane" else "base frame"


def _label(text: str) -> str:
    """A name safe inside a URScript string literal and a comment."""
    return "".join(c if c.isalnum() or c in "-_.:" else "_" for c in str(text))[:40]


def urscript(names: tuple[str, ...], q_touch: FloatArray, q_above: FloatArray,
             q_beyond: FloatArray, tips_mm: FloatArray, normals: FloatArray, *,
             robot: str = "", settings: ProgramSettings | None = None,
             frame: str = "plane") -> str:
    """A URScript programme touching each point: approach, guarded move, record, retract.

    ``q_*`` (m, 6) rad; ``tips_mm`` (m, 3) and ``normals`` (m, 3) in the plane frame -1
    (``frame='plane'``) or the robot base frame (``frame='base'``, a robot description), for
    the comments. The joint positions at each contact are written to the controller log
    as ``planecal,<name>,[q1, ..., q6]`` (rad); collect them into a touch CSV (degrees).
    """
    s = settings or ProgramSettings()
    q_touch, q_above, q_beyond = (np.atleast_2d(np.asarray(a, float))
                                  for a in (q_touch, q_above, q_beyond))
    m = q_touch.shape[0]
    if q_touch.shape[1] != 6:
        raise InputError(f"URScript is for 6-joint Universal Robots; the model has "
                         f"{q_touch.shape[1]} joints (use --program json)")
    if not (len(names) == m and q_above.shape == q_beyond.shape == q_touch.shape):
        raise InputError("programme: names and joint targets have different counts")
    head = [f"# planecal touch programme (URScript) for robot {_label(robot) or '?'}: "
            f"{m} touches"]
    head += ["# " + ln for ln in safety_lines(s)]
    head += ["# Needs an e-Series controller (PolyScope >= 5.4: tool_contact, "
             "get_actual_joint_positions_history); the TCP must be the probe tip.",
             "# Each contact is logged as: planecal,<pose>,[q1, ..., q6] (rad). Lengths m, "
             "speeds m/s and rad/s below."]
    body = [
        "def planecal_touches():",
        f"  JOINT_V = {np.radians(s.joint_speed_deg_s):.4f}  # rad/s, free moves",
        f"  JOINT_A = {np.radians(s.joint_accel_deg_s2):.4f}  # rad/s^2",
        f"  CONTACT_V = {s.contact_speed_mm_s / 1000:.4f}  # m/s, guarded move",
        f"  RETRACT_V = {s.retract_speed_mm_s / 1000:.4f}  # m/s, retract",
        f"  LINEAR_A = {s.linear_accel_mm_s2 / 1000:.4f}  # m/s^2",
        "  planecal_target = [0, 0, 0, 0, 0, 0]",
        "  planecal_arrived = False",
        "  planecal_contacts = 0",
        "",
        "  thread planecal_guarded_thread():",
        "    movel(planecal_target, a=LINEAR_A, v=CONTACT_V)",
        "    planecal_arrived = True",
        "  end",
        "",
        "  # guarded move: linear to q_beyond until the tool feels contact; steps back or 0",
        "  def planecal_guarded(q_beyond):",
        "    planecal_target = q_beyond",
        "    planecal_arrived = False",
        "    thrd = run planecal_guarded_thread()",
        "    step_back = 0",
        "    while step_back <= 0 and not planecal_arrived:",
        "      step_back = tool_contact(direction=get_target_tcp_speed())",
        "      sync()",
        "    end",
        "    kill thrd",
        "    stopl(LINEAR_A * 10)",
        "    return step_back",
        "  end",
        "",
        "  # record: the joint positions at the contact instant, to the log",
        "  def planecal_record(name, step_back):",
        "    if step_back > 0:",
        "      q = get_actual_joint_positions_history(step_back)",
        "      textmsg(str_cat(\"planecal,\", name), str_cat(\",\", q))",
        "      planecal_contacts = planecal_contacts + 1",
        "    else:",
        "      textmsg(str_cat(\"planecal,\", name), \",NO CONTACT (skipped)\")",
        "    end",
        "  end",
        "",
    ]
    tips = np.asarray(tips_mm, float).reshape(-1, 3)
    nrm = np.asarray(normals, float).reshape(-1, 3)
    where = _frame_name(frame)
    for i in range(m):
        nm = _label(names[i])
        body += [
            f"  # --- touch {i + 1}/{m} {nm}: tip {_vec(tips[i], '.2f')} mm, plane normal "
            f"{_vec(nrm[i], '.4f')} ({where}) ---",
            f"  movej({_vec(q_above[i])}, a=JOINT_A, v=JOINT_V)  # approach: "
            f"{s.approach_mm:g} mm above the point",
            f"  step_back = planecal_guarded({_vec(q_beyond[i])})  # guarded move along the "
            "normal until contact",
            f"  planecal_record(\"{nm}\", step_back)  # record the joint positions",
            f"  movel({_vec(q_above[i])}, a=LINEAR_A, v=RETRACT_V)  # retract along the "
            "normal",
        ]
    body += [
        f"  textmsg(\"planecal: done, contacts \", planecal_contacts)  # of {m}",
        "end",
        "planecal_touches()",
    ]
    return "\n".join(head + body) + "\n"


def program_json(names: tuple[str, ...], q_touch: FloatArray, q_above: FloatArray,
                 q_beyond: FloatArray, tips_mm: FloatArray, normals: FloatArray, *,
                 robot: str = "", planes: tuple[str, ...] | None = None,
                 settings: ProgramSettings | None = None, frame: str = "plane") -> str:
    """The touches as JSON for any controller or MoveIt: joint targets (rad and deg) of the
    approach, the planned touch and the end of the guarded move, the tip point (mm, plane
    frame -1 or, ``frame='base'``, the robot base frame), the plane normal and the approach
    vector (the direction of the guarded move)."""
    s = settings or ProgramSettings()
    where = _frame_name(frame)
    q_touch, q_above, q_beyond = (np.atleast_2d(np.asarray(a, float))
                                  for a in (q_touch, q_above, q_beyond))
    tips = np.asarray(tips_mm, float).reshape(-1, 3)
    nrm = np.asarray(normals, float).reshape(-1, 3)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    touches = []
    for i in range(q_touch.shape[0]):
        t = {
            "pose": str(names[i]),
            "joints_rad": q_touch[i].tolist(),
            "joints_deg": np.degrees(q_touch[i]).tolist(),
            "approach_joints_rad": q_above[i].tolist(),
            "guarded_end_joints_rad": q_beyond[i].tolist(),
            "tip_mm": tips[i].tolist(),
            "plane_normal": nrm[i].tolist(),
            "approach_vector": (-nrm[i]).tolist(),
        }
        if planes is not None:
            t["plane"] = str(planes[i])
        touches.append(t)
    doc = {
        "format": JSON_FORMAT,
        "robot": str(robot),
        "safety": safety_lines(s),
        "frame": frame,
        "units": {"joints": "rad (joints_deg: deg)",
                  "tip_mm": ("mm, plane frame -1 of the model (the plane is z = 0)"
                             if frame == "plane" else "mm, robot base frame"),
                  "plane_normal": f"unit, {where}, towards the robot",
                  "approach_vector": f"unit, {where}: the direction of the guarded move "
                                     "(into the plane)"},
        "sequence": ["move to approach_joints_rad (free joint move)",
                     "guarded linear move towards guarded_end_joints_rad, stop on contact",
                     "record the joint positions at contact",
                     "retract linearly to approach_joints_rad"],
        "settings": asdict(s),
        "touches": touches,
    }
    return json.dumps(doc, indent=1) + "\n"
