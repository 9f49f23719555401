"""The top-level Python API (issue 22 item 6): ``planecal.calibrate`` and friends, lazily."""

from __future__ import annotations

import subprocess
import sys

import planecal
from planecal.data import io
from planecal.identification import accuracy, pipeline, stages
from planecal.output import htmlreport, report


def test_top_level_names_are_the_library_functions():
    assert planecal.calibrate is pipeline.calibrate
    assert planecal.CalibrationOptions is stages.CalibrationOptions
    assert planecal.load_robot is io.load_robot
    assert planecal.read_touches is io.read_touches
    assert planecal.read_touch_files is io.read_touch_files
    assert planecal.accuracy is accuracy.accuracy
    assert planecal.run_result_dict is report.run_result_dict
    assert planecal.write_report is htmlreport.write_report
    for name in planecal.__all__:
        assert getattr(planecal, name) is not None
        assert name in dir(planecal)
        assert name in planecal.__doc__ or name.startswith("_") or name.endswith("Error") \
            or name == "Model"


def test_import_planecal_imports_no_numpy():
    """``import planecal`` stays light (the CLI imports it first); the names load on use."""
    code = ("import sys, planecal\n"
            "assert 'numpy' not in sys.modules and 'planecal.identification' not in sys.modules\n"
            "f = planecal.calibrate\n"
            "assert 'numpy' in sys.modules and f.__module__ == 'planecal.identification.pipeline'\n"
            "try:\n    planecal.no_such_name\nexcept AttributeError as e:\n    print(e)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert "has no attribute 'no_such_name'" in res.stdout
