"""``--fix`` for every command: an identification model's names, or a description's own
DH-table entries (``joint4.d=302.7``, ``U.d``) and identification names."""

from __future__ import annotations

import math

from planecal.cli.common import MAX_FIX_VALUE, parse_fix
from planecal.core.model import Model
from planecal.data.io import split_list
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription
from planecal.robot.terms import is_entry_spec, parse_entry


def parse_description_fix(items: list[str], robot: RobotDescription
                          ) -> tuple[tuple[str, ...], dict[str, float | None]]:
    """``--fix`` for a robot description: DH-table entries (``joint4.d=302.7``, mm or deg,
    or names only) and identification-model names (names only). Returns the names and the
    entries (spec -> value mm/rad, or None for nominal)."""
    names: list[str] = []
    entries: dict[str, float | None] = {}
    for item in items:
        spec, eq, val = (t.strip() for t in item.partition("="))
        if is_entry_spec(spec):
            entry = parse_entry(spec, robot)  # one-line error naming what is allowed
            value = None
            if eq:
                try:
                    value = float(val)
                except ValueError:
                    raise InputError(f"--fix {item}: '{val}' is not a number (mm or deg)") \
                        from None
                if not (math.isfinite(value) and abs(value) <= MAX_FIX_VALUE):
                    raise InputError(f"--fix {item}: the value must be a finite number with "
                                     f"|value| <= {MAX_FIX_VALUE:g} (mm or deg)")
                value = value if entry.is_length else math.radians(value)
            entries[spec] = value
        elif eq:
            raise InputError(f"--fix {item}: with a robot description give identification "
                             "names only (held at the nominal value), or an entry of your DH "
                             "table with its value, e.g. joint4.d=302.7")
        else:
            names.append(spec)
    return tuple(names), entries


def parse_robot_fix(items: list[str] | None, robot: Model | RobotDescription
                    ) -> tuple[tuple[str, ...] | None, dict[str, float | None],
                               Model | RobotDescription]:
    """``--fix`` of any command for any robot: (names or None when ``--fix`` is absent, the
    description's entries, the robot with an identification model's given values set)."""
    if items is None:
        return None, {}, robot
    if isinstance(robot, Model):
        names, robot = parse_fix(items, robot)
        return names, {}, robot
    names, entries = parse_description_fix(split_list(items), robot)
    return names, entries, robot
