"""Test support that does not depend on the simulation module: touches made by
adjusting two joints with Newton until p_z = 0 (minimum-norm steps)."""

import numpy as np

from planecal.core.kinematics import tip_jacobian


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
