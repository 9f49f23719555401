"""Touch-pose design on any robot: candidate touches to choose from.

``generate_candidates`` draws noise-free random reachable touch poses of the nominal robot:
on the plane p_z = 0 of frame -1 for an identification model, spread over given planes for
a robot description. Pose selection (``design.select``) chooses among them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data.describesim import TouchSide, simulate_description
from planecal.data.simulate import TouchPlan, candidate_poses
from planecal.errors import InputError
from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]

MODEL_TILT_DEG = 60.0
"""Default largest probe tilt from the plane normal for an identification model (deg)."""
DESCRIPTION_TILT_DEG = 45.0
"""Default largest probe tilt from the plane normal for a robot description (deg)."""


def default_tilt(robot: Model | RobotDescription) -> float:
    """The default largest probe tilt (deg) of generated touches of ``robot``."""
    return DESCRIPTION_TILT_DEG if isinstance(robot, RobotDescription) else MODEL_TILT_DEG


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


def generate_candidates(robot: Model | RobotDescription, count: int, rng: np.random.Generator,
                        *, sides: tuple[TouchSide, ...] = (), tilt_max_deg: float | None = None,
                        region_mm: tuple[float, float, float, float] | None = None) -> Touches:
    """``count`` noise-free random reachable touch poses of the nominal ``robot``.

    An identification model: on its plane p_z = 0 of frame -1 over ``region_mm`` (default
    ``TouchPlan``'s), with the tip points x, y, z in frame -1; a description: spread over
    the planes ``sides`` (``data.describesim.robot_side``; plane column, no points).
    ``tilt_max_deg``: largest probe tilt from the plane normal (default ``default_tilt``).
    """
    if count < 1:
        raise InputError(f"candidate count {count}: must be >= 1")
    tilt = default_tilt(robot) if tilt_max_deg is None else float(tilt_max_deg)
    if isinstance(robot, RobotDescription):
        if not sides:
            raise InputError(f"{robot.name} is a robot description: give the touch planes "
                             "in its base frame")
        if region_mm is not None:
            raise InputError("a region in frame -1 is for an identification model; for a "
                             "robot description give each plane's region")
        return candidate_touches(robot, sides, count, tilt, rng)
    if sides:
        raise InputError("touch planes in the base frame are for a robot description; an "
                         "identification model's plane is p_z = 0 of frame -1")
    kw: dict[str, Any] = {} if region_mm is None else {"region_mm": region_mm}
    plan = TouchPlan(grid=(0, 0), random=count, plane_noise_mm=(0.0, 0.0, 0.0),
                     joint_noise_rad=0.0, tilt_max_deg=tilt, **kw)
    sim = candidate_poses(robot, count, plan, rng)
    return Touches(theta=sim.theta_true, pose=tuple(f"c{i}" for i in range(count)),
                   points=sim.target)
