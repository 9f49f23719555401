"""Test support that does not depend on the simulation module: touches made by
adjusting two joints with Newton until p_z = 0 (minimum-norm steps)."""

import numpy as np

from planecal.core.kinematics import tip_jacobian
from planecal.core.problem import Touches
from planecal.robot.convert import to_identification
from planecal.robot.describe import RobotDescription, description_fk


def touches_by_newton(params, theta0, joints=(1, 2), iters=30):
    theta = np.array(theta0, dtype=float)
    j = list(joints)
    for _ in range(iters):
        tj = tip_jacobian(params, theta)
        r = tj.tip[:, 2]
        a = tj.d_theta[:, 2, j]
        step = -(r / np.sum(a * a, axis=1))[:, None] * a
        theta[:, j] += step
    ok = np.abs(tip_jacobian(params, theta).tip[:, 2]) < 1e-9
    return theta[ok]


def motoman_three_planes(desc: RobotDescription, rng: np.random.Generator,
                         noise_mask=None) -> Touches:
    """120 touches of the Motoman (``desc``) with its torso joint frozen at 0: 40 on a wall
    (x normal) and 40 on each of two tables (z normal), found by Newton on joints 2-3 from
    3000 random postures, with N(0, 1e-4 rad) reading noise (times ``noise_mask`` per
    joint, e.g. 0 for the frozen torso)."""
    th0 = np.deg2rad(np.column_stack([
        np.zeros(3000), rng.uniform(-40, 40, 3000), rng.uniform(-10, 50, 3000),
        rng.uniform(-60, 0, 3000), rng.uniform(-90, 90, 3000), rng.uniform(-100, 100, 3000),
        rng.uniform(-180, 180, 3000)]))
    tips = description_fk(desc, th0)
    mask = np.ones(th0.shape[1]) if noise_mask is None else np.asarray(noise_mask, float)
    theta, labels = [], []
    for label, normal, q in (("wall", [1, 0, 0], 50), ("high", [0, 0, 1], 65),
                             ("low", [0, 0, 1], 35)):
        normal = np.array(normal, float)
        conv = to_identification(desc, normal, normal * np.percentile(tips @ normal, q),
                                 towards=np.zeros(3))
        th = touches_by_newton(conv.model.params, th0, joints=(2, 3))[:40]
        theta.append(th + rng.normal(0, 1e-4, th.shape) * mask)
        labels += [label] * len(th)
    return Touches(theta=np.vstack(theta), plane=tuple(labels))
