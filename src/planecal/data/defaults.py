"""The option choices and defaults of the data layer that the command line shows.

numpy-free, so that ``planecal COMMAND --help`` and a usage error import these and not the
simulation or the bag reader; the modules that use them import them from here."""

from __future__ import annotations

import math
from dataclasses import dataclass

AXES = ("x", "y", "z", "+x", "+y", "+z", "-x", "-y", "-z")
"""Force axes of a wrench topic's touch event (``rosbag.EventRules``)."""


@dataclass(frozen=True)
class ErrorStd:
    """Std of the random errors of a true robot, per parameter kind (mm and deg).

    The defaults are the manufacturing tolerances of the 'map' calibration prior
    (``planecal.identification.priors.Tolerances``): joint zeros 3 mrad, link lengths
    0.1 mm, twists 0.1 mrad, probe point 1 mm.
    """

    joint_zero_deg: float = math.degrees(3e-3)
    length_mm: float = 0.1
    twist_deg: float = math.degrees(1e-4)
    tool_mm: float = 1.0

    def scaled(self, factor: float) -> ErrorStd:
        return ErrorStd(self.joint_zero_deg * factor, self.length_mm * factor,
                        self.twist_deg * factor, self.tool_mm * factor)

    def describe(self) -> str:
        return (f"joint zeros {self.joint_zero_deg:.3g} deg, lengths {self.length_mm:.3g} mm, "
                f"twists {self.twist_deg:.3g} deg, probe {self.tool_mm:.3g} mm (std)")
