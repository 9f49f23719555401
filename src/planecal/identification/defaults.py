"""The option choices and defaults of identification that the command line shows.

numpy-free, so that ``planecal COMMAND --help`` and a usage error import these and not the
pipeline; the modules that use them (``identify``, ``stages``, ``robust``) import them from
here."""

METHODS = ("nls", "ilm")
"""The engine's methods: least squares on the plane distances, the Implicit Loop Method."""
PIPELINE_METHODS = ("auto", *METHODS, "map")
"""Methods of ``calibrate``: the engine's ('nls', 'ilm'), 'map' and 'auto'."""
PROBE_REPEATABILITY_MM = 0.05
"""Default repeatability of one touch (mm, one sigma): the probe's own (1-5 um for a touch
probe) and the robot's (ISO 9283 pose repeatability, 20-50 um for industrial arms) together,
at the conservative end; the Motoman's touches repeat to 0.02 mm. Misfit beyond it is
unmodelled error (``identification.trust``). Measure yours: touch one point ten times."""

MODES = ("report", "remove")
"""``--outliers``: list the outlying touches, or also refit without them."""
LOSSES = ("cauchy", "huber", "soft_l1")
"""Robust losses of the outlier pass."""
DEFAULT_THRESHOLD = 4.5
"""|z| above this flags a touch. For normal noise, a 0.07% chance of a false flag among 100
clean touches; in 20 simulated clean paper-like data sets (100 touches) the largest |z| was
4.19, so 4.0 would flag natural touches now and then. A 3 mm error at sigma 0.25 mm is
z ~ 12."""
