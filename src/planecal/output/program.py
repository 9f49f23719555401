"""Touch programmes: the planned touches as a programme a robot can run.

The targets and the sequence are kinematics, in ``design.approach`` (re-exported here):
``approach_targets`` and ``program_targets`` (approach and guarded-move targets, and why a
touch cannot be run), ``touch_order``, ``nearest_turns`` and ``free_moves`` (the moves
between touches checked against the planes, via pairs, warnings). ``urscript`` and
``program_json`` are pure functions of joint targets (rad), tip points (mm) and plane
normals -> text:

* URScript for Universal Robots only (``check_program_format``; e-Series, PolyScope >= 5.4:
  ``tool_contact`` and ``get_actual_joint_positions_history``): per touch an approach
  (joint move above the point, or through the via pair), a slow guarded linear move along
  the normal that stops on contact, the joint positions at contact written to the log, and
  a retract along the normal;
* JSON: the same targets, vias and approach vectors for any other controller or MoveIt.

Both carry the safety caveats and what was checked in their header. Units: mm and rad in
the arguments; the URScript uses the controller's SI units (m, m/s, rad, rad/s).
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain
from planecal.core.model import Model
from planecal.core.names import one_line
from planecal.design.approach import (  # re-exported: the programme's public names
    FREE_MOVE_SAMPLES,
    FreeMoves,
    ProgramSettings,
    ProgramTargets,
    approach_targets,
    description_approach_targets,
    free_moves,
    nearest_turns,
    program_targets,
    touch_order,
)
from planecal.design.clearance import KeepOut
from planecal.errors import InputError
from planecal.output.defaults import PROGRAM_FORMATS
from planecal.robot.describe import RobotDescription
from planecal.robot.ur import description_not_ur, not_universal_robot

__all__ = ["FORMATS", "JSON_FORMAT", "FreeMoves", "ProgramSettings", "ProgramTargets",
           "approach_targets", "check_program_format", "description_approach_targets",
           "free_moves", "keep_out_lines", "nearest_turns", "program_json", "program_targets",
           "safety_lines", "touch_order", "urscript", "urscript_refusal"]

FloatArray = npt.NDArray[np.float64]

FORMATS = PROGRAM_FORMATS
JSON_FORMAT = "planecal touch programme 1"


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


def urscript_refusal(robot: Model | RobotDescription) -> str | None:
    """Why URScript cannot be written for ``robot`` (None: it is a Universal Robots arm,
    ``robot.ur.not_universal_robot``)."""
    if isinstance(robot, RobotDescription):
        return description_not_ur(robot)
    fk = chain(robot.params, np.zeros((1, robot.n_joints)))
    return not_universal_robot(robot.name, fk.rotations[1:robot.n_joints + 1, 0, :, 2])


def check_program_format(fmt: str, robot: Model | RobotDescription) -> None:
    """Refuse a programme format the robot cannot run (InputError), before any work."""
    if fmt not in FORMATS:
        raise InputError(f"programme format {fmt!r}: choose from {', '.join(FORMATS)}")
    why = urscript_refusal(robot) if fmt == "urscript" else None
    if why is not None:
        raise InputError(f"--program urscript: URScript runs only on Universal Robots "
                         f"controllers, and '{robot.name}' is not a UR arm: {why}. Use "
                         "--program json (joint targets and approach vectors for any "
                         "controller or MoveIt)")


def _vec(v: FloatArray, fmt: str = ".6f") -> str:
    return "[" + ", ".join(f"{x:{fmt}}" for x in v) + "]"


def _frame_name(frame: str) -> str:
    if frame not in ("plane", "base"):
        raise InputError(f"programme frame '{frame}': 'plane' or 'base'")
    return "plane frame" if frame == "plane" else "base frame"


def _label(text: str) -> str:
    """A name safe inside a URScript string literal and a comment."""
    return "".join(c if c.isalnum() or c in "-_.:" else "_" for c in str(text))[:40]


def keep_out_lines(keep_out: KeepOut | None) -> list[str]:
    """The header lines that say what the touches were checked against."""
    if keep_out is None:
        return []
    return [f"Checked: {keep_out.describe()} (the approach segment and the arm at the touch "
            "and at the approach target); every joint move between approach targets is "
            f"sampled ({FREE_MOVE_SAMPLES} points) against the planes: where it comes nearer, "
            "the programme goes up along the normal to a via pair (linear), across (joint) "
            "and down (linear), and a touch that no via clears carries a WARNING. Not "
            "checked: the move to the first approach (from where the robot stands), the "
            "links between the joint origins, the probe shaft, fixtures and the edges of the "
            "planes (taken as infinite)."]


def urscript(names: tuple[str, ...], q_touch: FloatArray, q_above: FloatArray,
             q_beyond: FloatArray, tips_mm: FloatArray, normals: FloatArray, *,
             robot: str = "", settings: ProgramSettings | None = None,
             frame: str = "plane", moves: FreeMoves | None = None,
             keep_out: KeepOut | None = None) -> str:
    """A URScript programme touching each point: approach, guarded move, record, retract.

    ``q_*`` (m, 6) rad; ``tips_mm`` (m, 3) and ``normals`` (m, 3) in the plane frame -1
    (``frame='plane'``) or the robot base frame (``frame='base'``, a robot description), for
    the comments. The joint positions at each contact are written to the controller log
    as ``planecal,<name>,[q1, ..., q6]`` (rad); collect them into a touch CSV (degrees).
    ``moves`` (``free_moves``): the via pairs (linear up, joint across, linear down) where a
    direct joint move would come near a plane, and a warning comment where no move keeps
    clear; ``keep_out``: what the touches were checked against (header).
    Write it only for a Universal Robots arm (``check_program_format``).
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
    head += ["# " + ln for ln in safety_lines(s) + keep_out_lines(keep_out)]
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
        f"  MOVE_V = {s.move_speed_mm_s / 1000:.4f}  # m/s, linear moves to and from vias",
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
    via, via_mm, notes = _moves(moves, m, q_touch.shape[1])
    for i in range(m):
        nm = _label(names[i])
        body += [
            f"  # --- touch {i + 1}/{m} {nm}: tip {_vec(tips[i], '.2f')} mm, plane normal "
            f"{_vec(nrm[i], '.4f')} ({where}) ---",
            *([f"  # WARNING: {one_line(notes[i])}"] if notes[i] else []),
            *([f"  movel({_vec(via[i, 0])}, a=LINEAR_A, v=MOVE_V)  # via: up "
               f"{via_mm[i]:g} mm from the last approach point (a direct joint move would "
               "come near a plane)",
               f"  movej({_vec(via[i, 1])}, a=JOINT_A, v=JOINT_V)  # via: {via_mm[i]:g} mm "
               "above this approach point"] if via_mm[i] > 0 else []),
            (f"  movej({_vec(q_above[i])}, a=JOINT_A, v=JOINT_V)  # approach: "
             f"{s.approach_mm:g} mm above the point" if via_mm[i] == 0 else
             f"  movel({_vec(q_above[i])}, a=LINEAR_A, v=MOVE_V)  # approach: "
             f"{s.approach_mm:g} mm above the point, down from the via"),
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


def _moves(moves: FreeMoves | None, m: int, n: int
           ) -> tuple[FloatArray, FloatArray, tuple[str, ...]]:
    if moves is None:
        return np.full((m, 2, n), np.nan), np.zeros(m), ("",) * m
    if moves.via.shape != (m, 2, n) or moves.via_mm.shape != (m,) or len(moves.warnings) != m:
        raise InputError("programme: the moves and the joint targets have different counts")
    return moves.via, moves.via_mm, moves.warnings


def program_json(names: tuple[str, ...], q_touch: FloatArray, q_above: FloatArray,
                 q_beyond: FloatArray, tips_mm: FloatArray, normals: FloatArray, *,
                 robot: str = "", planes: tuple[str, ...] | None = None,
                 settings: ProgramSettings | None = None, frame: str = "plane",
                 moves: FreeMoves | None = None, keep_out: KeepOut | None = None) -> str:
    """The touches as JSON for any controller or MoveIt: joint targets (rad and deg) of the
    approach, the planned touch and the end of the guarded move, the tip point (mm, plane
    frame -1 or, ``frame='base'``, the robot base frame), the plane normal and the approach
    vector (the direction of the guarded move). With ``moves`` (``free_moves``) each touch
    gets ``via_joints_rad`` (the via pair before its approach, or null), ``via_mm`` and a
    ``warning`` ('' none); ``keep_out`` adds its check to the safety lines."""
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
        if moves is not None:
            t["via_joints_rad"] = moves.via[i].tolist() if moves.via_mm[i] > 0 else None
            t["via_mm"] = float(moves.via_mm[i])
            t["warning"] = moves.warnings[i]
        touches.append(t)
    doc = {
        "format": JSON_FORMAT,
        "robot": str(robot),
        "safety": safety_lines(s) + keep_out_lines(keep_out),
        "frame": frame,
        "units": {"joints": "rad (joints_deg: deg)",
                  "tip_mm": ("mm, plane frame -1 of the model (the plane is z = 0)"
                             if frame == "plane" else "mm, robot base frame"),
                  "plane_normal": f"unit, {where}, towards the robot",
                  "approach_vector": f"unit, {where}: the direction of the guarded move "
                                     "(into the plane)"},
        "sequence": ["move to approach_joints_rad: a free joint move, or with "
                     "via_joints_rad [up, across]: linear up to the first (via_mm above the "
                     "last approach point), joint move to the second, linear down",
                     "guarded linear move towards guarded_end_joints_rad, stop on contact",
                     "record the joint positions at contact",
                     "retract linearly to approach_joints_rad"],
        "settings": asdict(s),
        "touches": touches,
    }
    return json.dumps(doc, indent=1) + "\n"
