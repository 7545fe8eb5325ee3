"""
The ceiling of the full-Jacobian manipulability.

It shows why the paper's 0.9 and GCI 0.44 cannot come from its own 6x6 Jacobian.

The RCM Jacobian of eq (8) is ``J = [[A, 0], [B, C]]``: A = J_v (3x3), C = the three gimbal
axes (unit columns), B = the arm's angular columns (theta1, theta3 unit, theta2 zero).

Analytic bound (proved in docs/workspace.md, checked in the tests): with s = sigma_min,
S = sigma_max,
  (i)   s^2 <= lambda_min(C^T C) <= 1           (gimbal columns; trace C^T C = 3),
  (ii)  S^2 >= |J e1|^2 = |a1|^2 + 1            (theta1 column, unit angular part),
  (iii) s^2 <= |a1|^2 / (1 + 1/S^2)             (theta1 with its angular part cancelled by
                                                 the gimbal: v = e1 - C^-1 b1, |C^-1 b1| >= 1/S),
so s^2/S^2 <= min(1/S^2, (S^2 - 1)/(S^2 + 1)) <= sqrt(2) - 1, i.e. I2 <= 0.6436 for every
geometry, link length, length unit and mounting rotation.

Numerical ceiling: a multi-start Nelder-Mead over (a) a superset of the handle's Jacobians
(any A, any unit angular columns) and (b) the handle itself (joint angles, both link lengths
in any unit, any mounting rotation). The superset tops out at 0.4365, the handle at
0.41421 = sqrt(2) - 1 (tools/dexterity_ceiling.py, 100 starts each).
"""

import math

import numpy as np

from sinaflex_master_kinematics.core.dexterity import dexterity_indices
from sinaflex_master_kinematics.core.jacobian import jacobian_rcm_base
from sinaflex_master_kinematics.core.kinematics import HandleModel

ANALYTIC_BOUND = math.sqrt(math.sqrt(2.0) - 1.0)


def _unit(azimuth, elevation):
    return np.array([math.cos(azimuth) * math.cos(elevation),
                     math.sin(azimuth) * math.cos(elevation), math.sin(elevation)])


def superset_jacobian(x) -> np.ndarray:
    """
    Build a 6x6 of eq (8)'s structure from 19 numbers.

    The numbers: A (9), then 5 unit axes (2 angles each).
    """
    J = np.zeros((6, 6))
    J[:3, :3] = np.reshape(x[:9], (3, 3))
    axes = [_unit(x[9 + 2 * k], x[10 + 2 * k]) for k in range(5)]
    for col, axis in zip((0, 2, 3, 4, 5), axes):
        J[3:, col] = axis
    return J


def _rotation_vector(w):
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    k = np.asarray(w) / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def handle_jacobian(x, template: HandleModel) -> np.ndarray:
    """
    Return the handle's RCM Jacobian from 9 numbers.

    The numbers: theta2, theta3, yaw, pitch, log L1, log (L2 + d) (any length unit) and a
    rotation vector for ee1_R_0g.
    """
    t2, t3, yaw, pitch, log_l1, log_lr = x[:6]
    mount = tuple(_rotation_vector(x[6:9]).ravel())
    model = HandleModel(template.name, template.geometry, False, math.exp(log_l1),
                        math.exp(log_lr), template.r_ee_m, template.shoulder_offset_m,
                        mount)
    return jacobian_rcm_base(model, np.array([0.0, t2, t3, yaw, pitch, 0.0]))


def inverse_condition(J) -> float:
    """Return sigma_min / sigma_max of J, the core's general route (the optimiser's objective)."""
    return dexterity_indices(J).manipulability


def maximise(family, n_params, starts, rng, maxfev=20000):
    """
    Best inverse condition found by Nelder-Mead from ``starts`` seeded random points.

    Returns (best value, its parameters, the value reached from every start).
    """
    from scipy.optimize import minimize

    def negative(x):
        return -inverse_condition(family(x))
    best, best_x, reached = -1.0, None, []
    for _ in range(starts):
        x = rng.normal(size=n_params)
        for _ in range(2):  # a restart from the first optimum escapes a collapsed simplex
            res = minimize(negative, x, method='Nelder-Mead',
                           options=dict(maxfev=maxfev, xatol=1e-10, fatol=1e-13))
            x = res.x
        reached.append(-res.fun)
        if -res.fun > best:
            best, best_x = -res.fun, res.x
    return best, best_x, reached
