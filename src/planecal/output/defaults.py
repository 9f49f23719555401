"""The option choices and defaults of the outputs that the command line shows.

numpy-free, so that ``planecal COMMAND --help`` and a usage error import these and not
the writers; the modules that use them import them from here."""

PER_TOUCH_LIST_MAX = 20_000
"""RESULT.json lists per-touch values (``residuals_after_mm``, ``residuals_before_mm``,
``normalised_residuals``, ``theta_corrected_deg``, the outliers' per-touch lists) for at most
this many touches, and the test lists for at most this many test touches. Above it each of
those keys is null and ``per_touch`` holds their summaries (``residual_summary``); the full
lists go to a side file on request (``per_touch_table``, ``planecal calibrate
--residuals-out``). At 20,000 touches the lists are ~1.5 MB of JSON; at 1e6, ~150 MB and
most of the run's time, for numbers no reader can take in one by one."""
EXPORT_FORMATS = ("dh", "standard_dh", "modified_dh", "dh_common_normal", "urdf",
                  "urdf_calibration", "ur")
"""Formats of ``--export`` (``robotfile.export_robot``)."""
PROGRAM_FORMATS = ("urscript", "json")
"""Formats of a touch programme (``--program``, ``program``)."""
