"""Independent helpers for the kinematics tests (no use of the module's closed forms)."""

import numpy as np


def random_q(rng, n, scale=1.2):
    """
    Return n random configurations spread wider than the joint limits.

    The formulas do not care.
    """
    return rng.uniform(-scale, scale, size=(n, 6)) * np.array([1, 1, 1, 1.5, 1.2, 2.5])


def rodrigues(axis, angle):
    """exp([axis]x angle)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def rz(t):
    return rodrigues([0, 0, 1], t)


def rx(t):
    return rodrigues([1, 0, 0], t)


def vee(W):
    """Axial vector of the (nearly) skew matrices W (..., 3, 3)."""
    return np.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0],
                     W[..., 1, 0] - W[..., 0, 1]], axis=-1) / 2.0


def random_orthogonal(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, n)))
    return q * np.sign(np.diag(r))
