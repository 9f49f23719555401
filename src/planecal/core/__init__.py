"""The kinematic core: the identification model, forward kinematics with analytic Jacobians,
the plane parameters and the one least-squares engine. Imports nothing else of planecal but
``planecal.errors``."""
