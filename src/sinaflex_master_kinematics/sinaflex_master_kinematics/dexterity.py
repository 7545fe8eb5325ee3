"""Dexterity indices of a Jacobian (pure numpy; never imports rclpy).

Definitions (paper eq 6 and common practice):
- condition number ``I1 = sigma_max / sigma_min`` (+inf at a singularity),
- manipulability ``I2 = 1 / I1 = sigma_min / sigma_max`` in [0, 1] (the paper's index),
- Yoshikawa's ``w = sqrt(det(J J^T))`` = the product of the singular values,
- translational / rotational inverse conditions: I2 of the linear rows / of the angular rows
  alone. These are free of the length unit; the full-J index is not (see
  ``characteristic_length_m``: the linear rows are divided by it before the SVD, so 1.0 means
  metres and 0.001 would mean millimetres).

All functions accept one matrix (..., r, c) or a batch with any leading shape.
"""

from dataclasses import dataclass
import math

import numpy as np


class _FloatMath:
    """The few numpy functions the closed forms use, for Python floats (the 1 kHz path)."""

    sqrt = staticmethod(math.sqrt)
    arccos = staticmethod(math.acos)
    cos = staticmethod(math.cos)

    @staticmethod
    def clip(x, lo, hi):
        return min(max(x, lo), hi)

    @staticmethod
    def ratio(num, den, fallback):
        """num / den, or ``fallback`` where den <= 0."""
        return num / den if den > 0.0 else fallback


class _ArrayMath:
    """numpy counterparts of :class:`_FloatMath`."""

    sqrt = staticmethod(np.sqrt)
    arccos = staticmethod(np.arccos)
    cos = staticmethod(np.cos)
    clip = staticmethod(np.clip)

    @staticmethod
    def ratio(num, den, fallback):
        """num / den, or ``fallback`` where den <= 0."""
        ok = den > 0.0
        return np.where(ok, num / np.where(ok, den, 1.0), fallback)


FLOAT_MATH = _FloatMath()
ARRAY_MATH = _ArrayMath()

# The LAPACK gufunc behind np.linalg.eigvalsh, without the wrapper's checks (~3 us of the
# 1 kHz path's budget); the public function where a numpy build lacks it.
_EIGVALSH = getattr(getattr(np.linalg, '_umath_linalg', None), 'eigvalsh_lo', None)


def _eigvalsh_one(symmetric):
    if _EIGVALSH is not None:
        return _EIGVALSH(symmetric, signature='d->d')
    return np.linalg.eigvalsh(symmetric)


@dataclass(frozen=True)
class DexterityIndices:
    """Indices of one Jacobian or a batch (every field has the batch's leading shape)."""

    sigma_min: np.ndarray
    sigma_max: np.ndarray
    condition_number: np.ndarray
    manipulability: np.ndarray
    yoshikawa: np.ndarray
    translational_inverse_condition: np.ndarray
    rotational_inverse_condition: np.ndarray
    characteristic_length_m: float = 1.0


def singular_values(matrix) -> np.ndarray:
    """Singular values, descending, of one matrix or of a batch (..., r, c), by LAPACK SVD."""
    return np.linalg.svd(np.asarray(matrix, dtype=float), compute_uv=False)


def gram_singular_values(matrix) -> np.ndarray:
    """Singular values, descending, as ``sqrt(eig(A A^T))`` (..., r, c) with r <= c.

    About twice as fast as the SVD on batches of small matrices. The price: the smallest
    value's relative error grows like eps * cond^2 (1e-8 at cond = 1e4), so an exact
    singularity reads ~1e-8 instead of 0. The indices use it; tests bound the difference.
    """
    a = np.asarray(matrix, dtype=float)
    gram = a @ np.swapaxes(a, -1, -2)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(gram)[..., ::-1], 0.0))


def sym3_eigenvalues(a11, a22, a33, a12, a13, a23, xp=ARRAY_MATH):
    """Eigenvalues (largest, middle, smallest) of a symmetric 3x3 matrix, in closed form.

    Smith's trigonometric solution, written with operators and ``xp`` functions
    (``ARRAY_MATH`` for arrays, ``FLOAT_MATH`` for floats) so that one formula serves the
    batches and the 1 kHz path.
    Absolute error ~ eps * largest eigenvalue, growing to ~sqrt(eps) * largest where two
    eigenvalues nearly coincide (arccos near +-1): 1e-8 relative at worst in an index.
    """
    q = (a11 + a22 + a33) / 3.0
    off = a12 * a12 + a13 * a13 + a23 * a23
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p2 = (b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * off) / 6.0
    p = xp.sqrt(p2)
    safe = p2 > 0.0
    inv = 1.0 / (p + (1.0 - safe))  # p = 0 means a multiple of the identity: all equal q
    det = (b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13)
           + a13 * (a12 * a23 - b22 * a13)) * inv * inv * inv
    phi = xp.arccos(xp.clip(0.5 * det, -1.0, 1.0)) / 3.0
    big = q + 2.0 * p * xp.cos(phi)
    small = q + 2.0 * p * xp.cos(phi + 2.0 * 3.141592653589793 / 3.0)
    return big, 3.0 * q - big - small, small


def inverse_condition(sv) -> np.ndarray:
    """``sigma_min / sigma_max`` from descending singular values (0 for an all-zero matrix)."""
    sv = np.asarray(sv, dtype=float)
    return ARRAY_MATH.ratio(sv[..., -1], sv[..., 0], 0.0)


def condition_number(sv) -> np.ndarray:
    """``sigma_max / sigma_min`` from descending singular values (+inf when singular)."""
    sv = np.asarray(sv, dtype=float)
    return ARRAY_MATH.ratio(sv[..., 0], sv[..., -1], np.inf)


def check_characteristic_length(characteristic_length_m) -> float:
    """Return the length as a float, or raise ValueError if it is not positive and finite."""
    try:
        length = float(characteristic_length_m)
    except (TypeError, ValueError):
        length = float('nan')
    if not (length > 0.0 and math.isfinite(length)):
        raise ValueError(f'characteristic_length_m must be a positive finite length [m], '
                         f'got {characteristic_length_m!r}')
    return length


def scale_linear_rows(jacobian, characteristic_length_m: float) -> np.ndarray:
    """Divide the three linear-velocity rows by a characteristic length [m]."""
    characteristic_length_m = check_characteristic_length(characteristic_length_m)
    jac = np.array(jacobian, dtype=float, copy=True)
    if characteristic_length_m != 1.0:
        jac[..., :3, :] /= characteristic_length_m
    return jac


def _block_inverse_condition(entries, first_row, xp):
    """I2 of three rows of a 6x6 Jacobian given as 36 row-major entries (floats or arrays)."""
    rows = [entries[6 * r:6 * r + 6] for r in range(first_row, first_row + 3)]

    def dot(u, v):
        # Written out: a generator costs ~2 us per call on the 1 kHz path.
        return (u[0] * v[0] + u[1] * v[1] + u[2] * v[2] + u[3] * v[3] + u[4] * v[4]
                + u[5] * v[5])
    big, _, small = sym3_eigenvalues(dot(rows[0], rows[0]), dot(rows[1], rows[1]),
                                     dot(rows[2], rows[2]), dot(rows[0], rows[1]),
                                     dot(rows[0], rows[2]), dot(rows[1], rows[2]), xp)
    # A singular block's smallest eigenvalue may come out at -eps: clamp it to zero.
    return xp.sqrt(xp.ratio(small * (small > 0.0), big, 0.0))


def indices_from_entries(entries, jacobian, characteristic_length_m=1.0,
                         chunk: int = 8192) -> DexterityIndices:
    """Indices from a Jacobian given both as 36 entries and as an array (6, 6) or (N, 6, 6).

    The entries (floats for one matrix, (N,) arrays for a batch) feed the closed forms; the
    array feeds LAPACK for the full 6x6 singular values (in cache-sized chunks).
    """
    if characteristic_length_m != 1.0:
        jacobian = scale_linear_rows(jacobian, characteristic_length_m)
        entries = tuple(e / characteristic_length_m for e in entries[:18]) + tuple(entries[18:])
    if jacobian.ndim == 2:
        xp = FLOAT_MATH
        # gram_singular_values without its array wrappers (they cost ~2 us at 1 kHz).
        eig = [max(e, 0.0) for e in _eigvalsh_one(jacobian @ jacobian.T).tolist()]
        smax, smin = math.sqrt(eig[-1]), math.sqrt(eig[0])
        yoshikawa = math.sqrt(math.prod(eig))
    else:
        xp = ARRAY_MATH
        sv = np.empty((jacobian.shape[0], 6))
        for i in range(0, jacobian.shape[0], chunk):
            sv[i:i + chunk] = gram_singular_values(jacobian[i:i + chunk])
        smax, smin = sv[:, 0], sv[:, -1]
        yoshikawa = np.prod(sv, axis=-1)
    return DexterityIndices(
        sigma_min=smin,
        sigma_max=smax,
        condition_number=xp.ratio(smax, smin, np.inf),
        manipulability=xp.ratio(smin, smax, 0.0),
        yoshikawa=yoshikawa,
        translational_inverse_condition=_block_inverse_condition(entries, 0, xp),
        rotational_inverse_condition=_block_inverse_condition(entries, 3, xp),
        characteristic_length_m=float(characteristic_length_m),
    )


def dexterity_indices(jacobian, characteristic_length_m: float = 1.0) -> DexterityIndices:
    """All indices of a 6x6 Jacobian in the [v; w] row layout, one (6, 6) or a batch (N, 6, 6).

    The full-J singular values come from LAPACK (``gram_singular_values``); the two 3-row
    blocks use the closed-form symmetric 3x3 eigenvalues.
    """
    jac = np.asarray(jacobian, dtype=float)
    if jac.shape[-2:] != (6, 6) or jac.ndim not in (2, 3):
        raise ValueError(f'expected a 6x6 Jacobian [v; w] or a batch (N, 6, 6), '
                         f'got shape {jac.shape}')
    check_characteristic_length(characteristic_length_m)
    if jac.ndim == 2:
        entries = tuple(jac.ravel().tolist())
    else:
        entries = tuple(jac[:, i, j] for i in range(6) for j in range(6))
    return indices_from_entries(entries, jac, characteristic_length_m)
