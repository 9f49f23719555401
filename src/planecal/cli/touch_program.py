"""The ``--program`` options of ``planecal plan``: the planned touches as a programme."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.io import check_not_input, write_text
from planecal.data.numik import pose
from planecal.data.planespec import planes_from_options
from planecal.errors import InputError
from planecal.output.program import (
    FORMATS,
    ProgramSettings,
    approach_targets,
    description_approach_targets,
    program_json,
    urscript,
)
from planecal.robot.describe import RobotDescription


def add_program_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--program", choices=FORMATS,
                   help="also write the planned touches as a programme: urscript (Universal "
                        "Robots: approach, guarded move, record, retract) or json (joint "
                        "targets and approach vectors for other controllers or MoveIt)")
    p.add_argument("--program-out", metavar="FILE", help="the programme file (with --program)")


def check_program_args(args: argparse.Namespace, inputs: list) -> None:
    if (args.program is None) != (args.program_out is None):
        raise InputError("--program and --program-out go together: give both, e.g. "
                         "--program urscript --program-out touches.script")
    if args.program_out is not None:
        check_not_input(args.program_out, inputs)
        if str(args.program_out) == str(getattr(args, "out", "")):
            raise InputError(f"--program-out {args.program_out} is the --out file; give "
                             "another name")


def robot_side_normals(desc: RobotDescription, args: argparse.Namespace,
                       plan: Touches) -> np.ndarray:
    """(m, 3) unit normals of each planned touch's plane (base frame), towards the robot:
    the side the planned probe axis comes from (it points into the plane)."""
    planes = {pl.label: pl for pl in planes_from_options(args.planes, args.plane)}
    if plan.plane is None or any(lab not in planes for lab in plan.plane):
        raise InputError("the plan's plane labels are not among the planes given")
    axis = pose(desc, plan.theta).axis
    nrm = np.array([planes[lab].normal for lab in plan.plane])
    sign = np.where(np.sum(nrm * axis, axis=1) > 0, -1.0, 1.0)
    return nrm * sign[:, None]


def write_program(args: argparse.Namespace, model: Model | RobotDescription,
                  plan: Touches) -> str:
    """Write the programme of ``plan``; one line.

    An identification model: touches on the plane z = 0 of frame -1 (its IK). A robot
    description: touches on the planes of --planes/--plane, tip points and normals in the
    base frame, targets by the numerical IK of the description.
    """
    if args.program is None:
        return ""
    s = ProgramSettings()
    if isinstance(model, RobotDescription):
        normals = robot_side_normals(model, args, plan)
        q_above, q_beyond, ok = description_approach_targets(model, plan.theta, normals, s)
        frame = "base"
        plan = Touches(theta=plan.theta, pose=plan.pose, plane=plan.plane,
                       points=pose(model, plan.theta).tip)
    else:
        if plan.points is None:
            raise InputError("the plan has no tip points; cannot write a touch programme")
        normals = np.tile([0.0, 0.0, 1.0], (plan.count, 1))  # the plane z = 0, robot side +z
        q_above, q_beyond, ok = approach_targets(model, plan.theta, normals, s)
        frame = "plane"
    names = plan.pose or tuple(f"P{i + 1:03d}" for i in range(plan.count))
    if not ok.any():
        raise InputError("no planned touch has its approach and guarded-move end within "
                         "reach and the joint limits; plan another region")
    left_out = [names[i] for i in np.flatnonzero(~ok)]
    keep = np.flatnonzero(ok)
    plan = plan.subset(keep)
    names = tuple(names[i] for i in keep)
    q_above, q_beyond, pts = q_above[keep], q_beyond[keep], plan.points
    assert pts is not None
    if args.program == "urscript":
        text = urscript(names, plan.theta, q_above, q_beyond, pts, normals[keep],
                        robot=model.name, settings=s, frame=frame)
    else:
        text = program_json(names, plan.theta, q_above, q_beyond, pts, normals[keep],
                            robot=model.name, planes=plan.plane, settings=s, frame=frame)
    write_text(args.program_out, text)
    line = (f"wrote {args.program_out} ({args.program} programme, {plan.count} touches; "
            "read the safety notes in its header before running it)")
    if left_out:
        line += (f"; left out {len(left_out)} touches whose approach ({s.approach_mm:g} mm "
                 f"above) or guarded-move end ({s.overshoot_mm:g} mm beyond) is out of reach "
                 f"or of the joint limits: {', '.join(left_out)}")
    return line
