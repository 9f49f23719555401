"""The option choices and defaults of pose design that the command line shows.

numpy-free, so that ``planecal COMMAND --help`` and a usage error import these and not
the design code; the modules that use them import them from here."""

import os

BODY_CLEARANCE_MM = 150.0
"""Default radius kept clear about the first joint axis (mm): the base and first column."""
PLANE_CLEARANCE_MM = 20.0
"""Default clearance of the tip, approach point, joint origins and flange from the planes
(mm, on the robot's side)."""
DESCRIPTION_TILT_DEG = 45.0
"""Default largest probe tilt from the plane normal for a robot description (deg)."""
INDEX_CHOICES = ("O1", "O2", "O3", "O4", "O5")
"""Observability indices a selection can maximise (``select.select_touches``)."""


def default_jobs() -> int:
    """Worker processes of ``--jobs`` by default: the CPU count."""
    return max(1, os.cpu_count() or 1)
