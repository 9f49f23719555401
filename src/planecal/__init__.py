"""planecal: kinematic calibration of serial robots from plane touches.

The method is Ikits & Hollerbach, "Kinematic Calibration Using a Plane Constraint"
(ICRA 1997): the base frame is fixed to the plane, and every touched point must satisfy
p_z = 0 in that frame.
"""

from planecal.errors import IdentifiabilityError, InputError, PlanecalError

__version__ = "0.1.0"

__all__ = ["IdentifiabilityError", "InputError", "Model", "PlanecalError", "__version__"]


def __getattr__(name: str):
    # lazy, so that importing the package (e.g. for the CLI) does not import numpy first
    if name == "Model":
        from planecal.core.model import Model

        return Model
    raise AttributeError(f"module 'planecal' has no attribute {name!r}")
