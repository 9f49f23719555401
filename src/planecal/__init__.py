"""planecal: kinematic calibration of serial robots from plane touches.

The method is Ikits & Hollerbach, "Kinematic Calibration Using a Plane Constraint"
(ICRA 1997): the base frame is fixed to the plane, and every touched point must satisfy
p_z = 0 in that frame.

Everything ``planecal calibrate`` does is one call::

    import planecal

    robot = planecal.load_robot("motoman_right")
    touches, paths = planecal.read_touch_files(["wall.csv", "table.csv"], robot.n_joints)
    run = planecal.calibrate(robot, touches, planecal.CalibrationOptions(auto_fix=True))
    record = planecal.run_result_dict(run)  # RESULT.json: the numbers the command writes

The top-level names (imported on first use, so that ``import planecal`` and the command
line stay fast):

``load_robot(spec) -> Model | RobotDescription``
    A built-in name (``'puma560'``, ``'ur5'``, ``'motoman_right'``, ...) or a YAML file: a
    robot description (DH table or URDF in the robot's base frame; lengths mm, angles deg
    in the file) or an identification model (rows relative to the plane).
``read_touches(path, n_joints=None) -> Touches``
    One touch CSV (``q1..qn`` in degrees, optional ``pose``, ``plane``, ``x,y,z`` mm).
    ``Touches.theta`` is (m, n) joint readings in **radians**; ``plane`` and ``pose`` are
    (m,) labels or None; ``points`` (m, 3) mm or None.
``read_touch_files(paths, n_joints=None) -> (Touches, list[str])``
    Several touch CSVs (a list or a comma-separated string), merged in order.
``CalibrationOptions(...)``
    The options of ``calibrate`` as keywords, e.g. ``method='nls' | 'ilm' | 'map'``,
    ``fixed=('a2',)``, ``auto_fix=True``, ``plane_sigma=0.25`` (mm); checked up front.
``calibrate(robot, touches, options=None, *, test=None) -> CalibrationRun``
    The calibration: ``run.calibration.values`` and ``.std``, dicts {identification
    parameter name: value} in mm and rad (``.covariance`` (N, N) in the order of
    ``.free``), ``run.model`` (the model to use), ``run.predicted_tip_std`` (mm),
    ``run.warnings``, ``run.notes``; ``test``: held-out touches, predicted only.
``run_result_dict(run, provenance=None, *, points=None) -> dict``
    The RESULT.json document of a run (mm and degrees at the boundary, as the command); a
    description's calibrated table in its own DH terms is ``record["description_table"]``;
    ``points``: tracker touches (q1..qn and x, y, z mm) add the 3-D ``accuracy`` of the
    nominal and the calibrated robot.
``write_report(record, directory) -> Path``
    The HTML report of a RESULT.json document (figures, tables, the 3-D view) into
    ``directory``; returns the report's path.
``accuracy(robot, theta, points) -> AccuracyReport``
    3-D accuracy against external measurements (a laser tracker): ``theta`` (m, n) rad,
    ``points`` (m, 3) mm in the instrument's frame; the instrument frame and the marker are
    fitted; ``rms_mm``, ``max_mm``, ``per_axis_rms_mm`` (3,), inter-point distance errors.

Errors are ``PlanecalError`` (``InputError`` for bad input, ``IdentifiabilityError`` for
what the touches cannot determine).
"""

from __future__ import annotations

import importlib

from planecal.errors import IdentifiabilityError, InputError, PlanecalError

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (10 ms); mypy: True
if TYPE_CHECKING:  # the lazy names below, for type checkers and editors
    from planecal.core.model import Model
    from planecal.data.io import load_robot, read_touch_files, read_touches
    from planecal.identification.accuracy import accuracy
    from planecal.identification.pipeline import calibrate
    from planecal.identification.stages import CalibrationOptions
    from planecal.output.htmlreport import write_report
    from planecal.output.report import run_result_dict

__version__ = "0.1.0"

_LAZY = {
    "Model": "planecal.core.model",
    "load_robot": "planecal.data.io",
    "read_touches": "planecal.data.io",
    "read_touch_files": "planecal.data.io",
    "CalibrationOptions": "planecal.identification.stages",
    "calibrate": "planecal.identification.pipeline",
    "accuracy": "planecal.identification.accuracy",
    "run_result_dict": "planecal.output.report",
    "write_report": "planecal.output.htmlreport",
}
"""name -> the module it is imported from on first use (``__getattr__``)."""

__all__ = ["CalibrationOptions", "IdentifiabilityError", "InputError", "Model", "PlanecalError",
           "__version__", "accuracy", "calibrate", "load_robot", "read_touch_files",
           "read_touches", "run_result_dict", "write_report"]


def __getattr__(name: str):
    # lazy, so that importing the package (e.g. for the CLI) does not import numpy, scipy
    # and the calibration stack first: each name imports its module on first use
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # the next access skips __getattr__
        return value
    raise AttributeError(f"module 'planecal' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
