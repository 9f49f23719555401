"""Simulated 3-D point measurements for open-loop calibration (``planecal.identification.points``).

A marker on the last link of a true robot, seen by an instrument (laser tracker, Optotrak,
motion capture) at a random or given pose, with Gaussian instrument and joint-reading noise.
Units: mm and rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.pointmodel import with_identity_base
from planecal.data.simulate import check_simulation_size
from planecal.errors import PlanecalError

FloatArray = npt.NDArray[np.float64]

DEFAULT_POINT_NOISE_MM = 0.1
"""Default instrument noise std per axis, mm."""


@dataclass(frozen=True)
class PointSimulation:
    """Simulated marker measurements.

    theta_true, theta_read : (m, n) rad; points : (m, 3) measured, instrument frame, mm;
    points_true : (m, 3) noise-free; instrument_from_base : (4, 4) the true instrument pose.
    """

    theta_true: FloatArray
    theta_read: FloatArray
    points: FloatArray
    points_true: FloatArray
    instrument_from_base: FloatArray


def random_instrument_frame(rng: np.random.Generator, distance_mm: float = 2500.0) -> FloatArray:
    """(4, 4) uniformly random rotation, robot base ``distance_mm`` from the instrument."""
    # heavy: scipy.spatial.transform takes ~0.25 s; keeps planecal --help fast
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    u = rng.normal(size=3)
    T[:3, 3] = distance_mm * u / np.linalg.norm(u)
    return T


def workspace_poses(model: Model, count: int, rng: np.random.Generator, *,
                    min_wrist_deg: float = 10.0) -> FloatArray:
    """(count, n) joint readings uniform within the joint limits (rad), spread through
    the workspace; 6-joint robots keep |theta5 + gamma5| >= ``min_wrist_deg``.

    Without joint limits each joint is uniform in (-pi, pi].
    """
    n = model.n_joints
    lim = model.joint_limits if model.joint_limits is not None else np.tile([-np.pi, np.pi],
                                                                             (n, 1))
    lo = lim[:, 0]
    hi = np.minimum(lim[:, 1], lo + 2 * np.pi)

    check_simulation_size(count, "points")
    out = np.empty((0, n))
    for _ in range(100):  # bounded: a wrist range inside the singular band never fills
        if len(out) >= count:
            break
        th = rng.uniform(lo, hi, size=(2 * count, n))
        if n == 6:
            th = th[np.abs(np.sin(th[:, 4] + model.params[5, 0])) >= np.sin(
                np.radians(min_wrist_deg))]
        out = np.vstack([out, th])
    if len(out) < count:
        raise PlanecalError(
            f"'{model.name}': the joint-5 range keeps the wrist within {min_wrist_deg:g} deg "
            "of its singularity; widen joint_limits of joint 5")
    return out[:count]


def simulate_points(true: Model, theta_true: FloatArray, rng: np.random.Generator, *,
                    noise_mm: float | tuple[float, float, float] = DEFAULT_POINT_NOISE_MM,
                    joint_noise_rad: float | FloatArray = 0.0,
                    instrument_from_base: FloatArray | None = None) -> PointSimulation:
    """Marker points of ``true`` at ``theta_true`` (m, n) rad, seen by an instrument.

    The marker is the true robot's tip (row n). ``noise_mm`` per instrument axis; joint
    readings get ``joint_noise_rad``. The instrument frame is random (``rng``) unless given.
    """
    theta_true = np.asarray(theta_true, dtype=float)
    T = random_instrument_frame(rng) if instrument_from_base is None else np.asarray(
        instrument_from_base, dtype=float)
    p0 = tip_position(with_identity_base(true).params, theta_true)
    exact = p0 @ T[:3, :3].T + T[:3, 3]
    noise = np.broadcast_to(np.asarray(noise_mm, dtype=float), (3,))
    pts = exact + rng.normal(size=exact.shape) * noise
    jn = np.broadcast_to(np.asarray(joint_noise_rad, dtype=float), (theta_true.shape[1],))
    read = theta_true + rng.normal(size=theta_true.shape) * jn
    return PointSimulation(theta_true=theta_true, theta_read=read, points=pts,
                           points_true=exact, instrument_from_base=T)
