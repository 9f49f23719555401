"""Touch-pose design on any robot: the Jacobian of a plane problem, and candidate touches.

``design_jacobian`` is the Jacobian that pose selection and the observability report use:
d (plane distance) / d (free parameters, robot and planes) at the nominal model, with its
component along the nominal residual removed. For touches whose nominal tips are not
exactly on the plane (real or simulated readings) that component makes the common scale of
the lengths look determinable (J @ lengths = residual, since a distance is homogeneous of
degree one in the lengths); without it the scale is an exact null direction, as for
noise-free candidates, and auto-fix holds a length.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from planecal.core.problem import PlaneProblem, Touches, is_length
from planecal.data.describesim import TouchSide, simulate_description
from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]


def design_jacobian(problem: PlaneProblem) -> tuple[FloatArray, tuple[str, ...], FloatArray]:
    """(m, N) Jacobian (residual component removed), the N free names, their values."""
    free = problem.free
    idx = [problem.index(nm) for nm in free]
    g, K, _ = problem.loop()(problem.phi_bar, problem.theta)
    J = K[:, 0, idx]
    r = g[:, 0]
    nr = float(np.linalg.norm(r))
    if nr > 0:
        rhat = r / nr
        J = J - np.outer(rhat, rhat @ J)
    return J, free, problem.phi_bar[idx]


def length_mask(names: tuple[str, ...]) -> npt.NDArray[np.bool_]:
    return np.array([is_length(nm) for nm in names])


def candidate_touches(desc: RobotDescription, sides: tuple[TouchSide, ...], count: int,
                      tilt_max_deg: float, rng: np.random.Generator) -> Touches:
    """``count`` noise-free random reachable touch poses spread over the planes (nominal IK).

    The count is split evenly over the planes (the first planes get the remainder).
    """
    k = len(sides)
    per = [count // k + (1 if i < count % k else 0) for i in range(k)]
    parts = [simulate_description(desc, (s,), rng, random=c, tilt_max_deg=tilt_max_deg)
             for s, c in zip(sides, per, strict=True) if c > 0]
    theta = np.vstack([p.theta_true for p in parts])
    labels = tuple(lab for p in parts for lab in p.plane)
    return Touches(theta=theta, plane=labels, pose=tuple(f"c{i}" for i in range(len(theta))),
                   points=None)
