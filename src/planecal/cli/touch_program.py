"""The ``--program`` options of ``planecal plan``: the planned touches as a programme."""

from __future__ import annotations

import argparse

import numpy as np

from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.design.clearance import KeepOut
from planecal.errors import InputError
from planecal.output.program import (
    ProgramSettings,
    ProgramTargets,
    check_program_format,
    free_moves,
    nearest_turns,
    program_json,
    urscript,
)
from planecal.robot.describe import RobotDescription


def check_program_args(args: argparse.Namespace) -> None:
    if (args.program is None) != (args.program_out is None):
        raise InputError("--program and --program-out go together: give both, e.g. "
                         "--program json --program-out touches.json")


def check_program_robot(args: argparse.Namespace, robot: Model | RobotDescription) -> None:
    """Refuse, before anything is computed or written, a programme the robot cannot run."""
    if args.program is not None:
        check_program_format(args.program, robot)


def program_text(args: argparse.Namespace, robot: Model | RobotDescription, plan: Touches,
                 targets: ProgramTargets, keep_out: KeepOut) -> tuple[str, str]:
    """The programme of ``plan`` (its ``targets``, all programmable) and one line to print."""
    s = ProgramSettings()
    names = plan.pose or tuple(f"P{i + 1:03d}" for i in range(plan.count))
    targets = nearest_turns(robot, targets)
    moves = free_moves(robot, targets, keep_out)
    t = targets
    if args.program == "urscript":
        text = urscript(names, t.q_touch, t.q_above, t.q_beyond, t.tips, t.normals,
                        robot=robot.name, settings=s, frame=t.frame, moves=moves,
                        keep_out=keep_out)
    else:
        text = program_json(names, t.q_touch, t.q_above, t.q_beyond, t.tips, t.normals,
                            robot=robot.name, planes=plan.plane, settings=s, frame=t.frame,
                            moves=moves, keep_out=keep_out)
    line = (f"wrote {args.program_out} ({args.program} programme, {plan.count} touches; "
            "read the safety notes in its header before running it)")
    vias = int(np.count_nonzero(moves.via_mm))
    if vias:
        line += (f"; {vias} moves between touches go through a via above the approach points "
                 "(a direct joint move would come near a plane)")
    flagged = [names[i] for i, w in enumerate(moves.warnings) if w]
    if flagged:
        line += (f"; {len(flagged)} moves come near a plane even so (WARNING in the "
                 f"programme: check them): to {', '.join(flagged)}")
    return text, line
