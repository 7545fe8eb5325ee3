"""
Dexterity indices of a Jacobian (numba-compiled Python; never imports rclpy).

Definitions (paper eq 6 and common practice):
- condition number ``I1 = sigma_max / sigma_min`` (+inf at a singularity),
- manipulability ``I2 = 1 / I1 = sigma_min / sigma_max`` in [0, 1] (the paper's index),
- Yoshikawa's ``w = sqrt(det(J J^T))`` = the product of the singular values,
- translational / rotational inverse conditions: I2 of the linear rows / of the angular rows
  alone. These are free of the length unit; the full-J index is not (see
  ``characteristic_length_m``: the linear rows are divided by it first, so 1.0 means metres
  and 0.001 would mean millimetres).

Each index is computed once, by :func:`index_values` on one 6x6 Jacobian, in plain Python over
floats compiled by numba. The 3-row blocks have closed forms. The 6x6 extremes have two
routes, chosen by structure, not by speed: at the RCM (the paper's J) the Gram ``J^T J`` is an
arrowhead matrix whose extreme eigenvalues Laguerre's method finds in a few scalar steps,
certified by Sylvester's inertia to ``EXTREME_RTOL``; any other Jacobian, and the rare RCM one
the certificate rejects, takes the eigenvalues of ``J J^T`` by Jacobi rotations.
"""

from dataclasses import dataclass
import math

from numba import prange
import numpy as np

from sinaflex_master_kinematics.core.compiled import batch, formula

# Relative accuracy to which the arrowhead route certifies the extreme eigenvalues of J^T J
# (the smallest also to within 8 eps of the largest: LAPACK's accuracy there).
EXTREME_RTOL = 1e-12
_EPS = 2.220446049250313e-16
_SQRT_HALF = 0.7071067811865476
_LAGUERRE_STEPS = 12
LAGUERRE_SETTLED = 1e-9

# Columns of the index array a batch returns (DexterityIndices' fields, in order).
INDEX_FIELDS = ('sigma_min', 'sigma_max', 'condition_number', 'manipulability', 'yoshikawa',
                'translational_inverse_condition', 'rotational_inverse_condition')


@dataclass(slots=True)
class DexterityIndices:
    """Indices of one Jacobian (floats) or a batch (every field has the batch's shape)."""

    sigma_min: np.ndarray
    sigma_max: np.ndarray
    condition_number: np.ndarray
    manipulability: np.ndarray
    yoshikawa: np.ndarray
    translational_inverse_condition: np.ndarray
    rotational_inverse_condition: np.ndarray
    characteristic_length_m: float = 1.0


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


# --- The formulas, on one 6x6 Jacobian (linear rows already divided by the length). ------

@formula
def ratio(num, den, fallback):
    """Return num / den, or ``fallback`` where den <= 0."""
    return num / den if den > 0.0 else fallback


@formula
def sym3_eigenvalues(a11, a22, a33, a12, a13, a23):
    """
    Return the eigenvalues (largest, middle, smallest) of a symmetric 3x3 matrix.

    Smith's trigonometric closed form. Absolute error ~ eps * largest eigenvalue, growing to
    ~sqrt(eps) * largest where two eigenvalues nearly coincide (acos near +-1): 1e-8 relative
    at worst in an index.
    """
    q = (a11 + a22 + a33) / 3.0
    off = a12 * a12 + a13 * a13 + a23 * a23
    b11, b22, b33 = a11 - q, a22 - q, a33 - q
    p2 = (b11 * b11 + b22 * b22 + b33 * b33 + 2.0 * off) / 6.0
    p = math.sqrt(p2)
    # p = 0 means a multiple of the identity: all three equal q.
    inv = 1.0 / p if p2 > 0.0 else 1.0
    det = (b11 * (b22 * b33 - a23 * a23) - a12 * (a12 * b33 - a23 * a13)
           + a13 * (a12 * a23 - b22 * a13)) * inv * inv * inv
    phi = math.acos(min(max(0.5 * det, -1.0), 1.0)) / 3.0
    big = q + 2.0 * p * math.cos(phi)
    small = q + 2.0 * p * math.cos(phi + 2.0 * 3.141592653589793 / 3.0)
    return big, 3.0 * q - big - small, small


@formula
def row_dot(jac, i, k):
    """Dot product of rows i and k of a 6x6 matrix."""
    total = 0.0
    for j in range(6):
        total += jac[i, j] * jac[k, j]
    return total


@formula
def block_eigenvalues(jac, first):
    """Return (largest, smallest) eigenvalue of B B^T, B = rows first..first+2 of jac."""
    u, v, w = first, first + 1, first + 2
    big, _, small = sym3_eigenvalues(row_dot(jac, u, u), row_dot(jac, v, v), row_dot(jac, w, w),
                                     row_dot(jac, u, v), row_dot(jac, u, w), row_dot(jac, v, w))
    return big, small


@formula
def rcm_linear_eigenvalues(jac):
    """
    Return (largest, smallest) eigenvalue of J_v J_v^T for an RCM Jacobian.

    Its columns d1, d2, d3 (theta1..3; the gimbal's are zero) have d1 _|_ d2, d3 (theta1
    swings the RCM normal to the arm plane, where theta2 and theta3 move it), so the
    eigenvalues are |d1|^2 and those of the 2x2 Gram of d2, d3; the smaller of those as
    |d2 x d3|^2 / larger, free of the cancellation of the trigonometric 3x3 form (exact to
    eps where Smith's loses sqrt(eps) at a double eigenvalue).
    """
    d1 = (jac[0, 0], jac[1, 0], jac[2, 0])
    d2 = (jac[0, 1], jac[1, 1], jac[2, 1])
    d3 = (jac[0, 2], jac[1, 2], jac[2, 2])
    n1 = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    a = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    c = d3[0] * d3[0] + d3[1] * d3[1] + d3[2] * d3[2]
    b = d2[0] * d3[0] + d2[1] * d3[1] + d2[2] * d3[2]
    x = d2[1] * d3[2] - d2[2] * d3[1]
    y = d2[2] * d3[0] - d2[0] * d3[2]
    z = d2[0] * d3[1] - d2[1] * d3[0]
    cross = x * x + y * y + z * z
    half = 0.5 * (a - c)
    big2 = 0.5 * (a + c) + math.sqrt(half * half + b * b)
    return max(n1, big2), min(n1, ratio(cross, big2, 0.0))


@formula
def block_inverse_condition(big, small):
    """Return sqrt(small / big) of a block's Gram (a singular block may give small = -eps)."""
    return math.sqrt(ratio(small if small > 0.0 else 0.0, big, 0.0))


@formula
def det3_block(jac, row, col):
    """Return the determinant of the 3x3 block of jac at (row, col)."""
    e0, e1, e2 = jac[row, col], jac[row, col + 1], jac[row, col + 2]
    e3, e4, e5 = jac[row + 1, col], jac[row + 1, col + 1], jac[row + 1, col + 2]
    e6, e7, e8 = jac[row + 2, col], jac[row + 2, col + 1], jac[row + 2, col + 2]
    return (e0 * (e4 * e8 - e5 * e7) - e1 * (e3 * e8 - e5 * e6)
            + e2 * (e3 * e7 - e4 * e6))


@formula
def rcm_gram_arrowhead(jac):
    """
    Return ``J^T J`` of an RCM Jacobian as a 6x6 arrowhead matrix: 16 floats.

    The Jacobian at the RCM has a structure that makes most of its column Gram vanish: the
    gimbal columns have no linear part; theta2 has no angular part; theta1 moves the RCM
    normal to the arm plane (where theta3 moves it) about an axis normal to theta3's; the
    gimbal axes are unit vectors with yaw _|_ pitch _|_ roll. So G12 = G13 = G24 = G25 =
    G26 = G45 = G56 = 0 and G44 = G55 = G66 = 1, and in the basis
    (theta1, theta3 | theta2, (yaw + roll)/sqrt2, (yaw - roll)/sqrt2, pitch)
    ``G = [[diag(h1, h3), B^T], [B, diag(d)]]`` with d = (G22, 1 + s, 1 - s, 1), s = G46.
    Row scaling by a characteristic length keeps the structure. Returns
    (h1, h3, d0..d3, p11_1..p11_3, p33_0..p33_3, p13_1..p13_3): the products b1 b1, b3 b3 and
    b1 b3 of the border columns b1, b3 (b1_0 is exactly 0).
    """
    h1 = h3 = 0.0
    for i in range(6):
        h1 += jac[i, 0] * jac[i, 0]
        h3 += jac[i, 2] * jac[i, 2]
    g14 = g15 = g16 = g34 = g35 = g36 = s = d0 = b30 = 0.0
    for i in range(3, 6):
        g14 += jac[i, 0] * jac[i, 3]
        g15 += jac[i, 0] * jac[i, 4]
        g16 += jac[i, 0] * jac[i, 5]
        g34 += jac[i, 2] * jac[i, 3]
        g35 += jac[i, 2] * jac[i, 4]
        g36 += jac[i, 2] * jac[i, 5]
        s += jac[i, 3] * jac[i, 5]
    for i in range(3):
        d0 += jac[i, 1] * jac[i, 1]
        b30 += jac[i, 1] * jac[i, 2]
    b11, b12, b13 = (g14 + g16) * _SQRT_HALF, (g14 - g16) * _SQRT_HALF, g15
    b31, b32, b33 = (g34 + g36) * _SQRT_HALF, (g34 - g36) * _SQRT_HALF, g35
    return (h1, h3, d0, 1.0 + s, 1.0 - s, 1.0,
            b11 * b11, b12 * b12, b13 * b13,
            b30 * b30, b31 * b31, b32 * b32, b33 * b33,
            b11 * b31, b12 * b32, b13 * b33)


@formula
def _border_sums(a, w0, w1, w2, w3):
    """(B^T W B)_11, _33, _13 of the arrowhead ``a`` for W = diag(w0..w3)."""
    s11 = w1 * a[6] + w2 * a[7] + w3 * a[8]
    s33 = w0 * a[9] + w1 * a[10] + w2 * a[11] + w3 * a[12]
    s13 = w1 * a[13] + w2 * a[14] + w3 * a[15]
    return s11, s33, s13


@formula
def arrowhead_schur(a, x):
    """
    Return (trace, determinant) of the arrowhead's 2x2 Schur complement at x.

    ``S(x) = diag(h1, h3) - x - B^T (d - x)^-1 B``; ``det(G - x) = det S(x) prod(d - x)``.
    """
    if x == a[2] or x == a[3] or x == a[4] or x == a[5]:
        return math.nan, math.nan       # at a pole of S: no verdict
    s11, s33, s13 = _border_sums(a, 1.0 / (a[2] - x), 1.0 / (a[3] - x), 1.0 / (a[4] - x),
                                 1.0 / (a[5] - x))
    p, r = a[0] - x - s11, a[1] - x - s33
    return p + r, p * r - s13 * s13


@formula
def arrowhead_laguerre_step(a, x):
    """
    Take one step of Laguerre's method on det(G - x), degree 6.

    Cubic convergence; from outside the spectrum it moves monotonically towards the nearest
    extreme eigenvalue.
    """
    if x == a[2] or x == a[3] or x == a[4] or x == a[5]:
        return math.nan                 # at a pole of S: stop here
    w0, w1, w2, w3 = 1.0 / (a[2] - x), 1.0 / (a[3] - x), 1.0 / (a[4] - x), 1.0 / (a[5] - x)
    a11, a33, a13 = _border_sums(a, w0, w1, w2, w3)
    b11, b33, b13 = _border_sums(a, w0 * w0, w1 * w1, w2 * w2, w3 * w3)
    c11, c33, c13 = _border_sums(a, w0 * w0 * w0, w1 * w1 * w1, w2 * w2 * w2, w3 * w3 * w3)
    s11, s33, s13 = a[0] - x - a11, a[1] - x - a33, -a13        # S
    t11, t33, t13 = -1.0 - b11, -1.0 - b33, -b13                # S'
    det_s = s11 * s33 - s13 * s13
    if det_s == 0.0:
        return math.nan                 # x is a root
    inv = 1.0 / det_s
    q11, q12 = (s33 * t11 - s13 * t13) * inv, (s33 * t13 - s13 * t33) * inv   # S^-1 S'
    q21, q22 = (s11 * t13 - s13 * t11) * inv, (s11 * t33 - s13 * t13) * inv
    tr_u = -2.0 * (s33 * c11 + s11 * c33 - 2.0 * s13 * c13) * inv          # tr(S^-1 S'')
    g = q11 + q22 - (w0 + w1 + w2 + w3)                                    # (log det)'
    h = (q11 * q11 + 2.0 * q12 * q21 + q22 * q22 + (w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3)
         - tr_u)                                                           # -(log det)''
    disc = math.sqrt(max(5.0 * (6.0 * h - g * g), 0.0))
    den = g + math.copysign(disc, g)
    return x - 6.0 / den if den != 0.0 else math.nan


@formula
def _laguerre_extremes(a, top, bottom):
    """
    Take Laguerre steps down from ``top`` and up from ``bottom`` until each is settled.

    A step settles when it moves less than LAGUERRE_SETTLED (|x| + the top's value): the
    smallest extreme is known to ~eps lambda_max at best. The two sequences are independent
    and interleaved (the processor overlaps them). A NaN step (at a root or a pole) keeps x.
    """
    top_done = bottom_done = False
    for _ in range(_LAGUERRE_STEPS):
        if not top_done:
            step = arrowhead_laguerre_step(a, top)
            top_done = math.isnan(step) or abs(step - top) <= LAGUERRE_SETTLED * abs(step)
            top = top if math.isnan(step) else step
        if not bottom_done:
            step = arrowhead_laguerre_step(a, bottom)
            bottom_done = math.isnan(step) or (abs(step - bottom)
                                               <= LAGUERRE_SETTLED * (abs(step) + top))
            bottom = bottom if math.isnan(step) else step
        if top_done and bottom_done:
            break
    return bottom, top


@formula
def arrowhead_extreme_eigenvalues(a, upper):
    """
    Return (smallest, largest, certified) eigenvalues of the arrowhead ``a``.

    Laguerre's method from outside the spectrum: down from ``upper`` (an upper bound of the
    largest eigenvalue), up from just below 0. Then a certificate by Sylvester's inertia
    (Haynsworth: inertia(G - x) = inertia(diag(d) - x) + inertia(S(x))) that no eigenvalue
    lies beyond the value found and one lies within EXTREME_RTOL of it. ``certified`` is
    False where that fails (an extreme on a pole of S, overflow); the caller then takes
    :func:`gram_eigenvalues`.
    """
    d_max = max(max(a[2], a[3]), max(a[4], a[5]))
    d_min = min(min(a[2], a[3]), min(a[4], a[5]))
    lmin, lmax = _laguerre_extremes(a, upper * (1.0 + 1e-6), -1e-9 * (a[0] + a[1]))
    slack = EXTREME_RTOL * lmax
    tr, det = arrowhead_schur(a, lmax + slack)
    ok = lmax + slack > d_max and det > 0.0 and tr < 0.0
    tr, det = arrowhead_schur(a, lmax - slack)
    ok = ok and (lmax - slack <= d_max or det < 0.0 or tr > 0.0)
    slack = EXTREME_RTOL * abs(lmin) + 8.0 * _EPS * lmax
    tr, det = arrowhead_schur(a, lmin - slack)
    ok = ok and lmin - slack < d_min and det > 0.0 and tr > 0.0
    tr, det = arrowhead_schur(a, lmin + slack)
    ok = ok and (lmin + slack >= d_min or det < 0.0 or tr < 0.0)
    return lmin, lmax, ok


@formula
def gram_eigenvalues(jac):
    """
    Return the eigenvalues, ascending, of ``J J^T`` of a 6x6 J (an array of 6).

    Cyclic Jacobi rotations on the symmetric 6x6 until the off-diagonal part is below
    1e-17 of the whole (quadratic convergence: 5-8 sweeps); each eigenvalue's absolute error
    is then ~eps * lambda_max, as LAPACK's.
    """
    a = np.empty((6, 6))
    total = 0.0
    for i in range(6):
        for k in range(i, 6):
            a[i, k] = a[k, i] = row_dot(jac, i, k)
            total += a[i, k] * a[i, k] * (1.0 if i == k else 2.0)
    for _ in range(30):
        off = 0.0
        for p in range(5):
            for q in range(p + 1, 6):
                off += a[p, q] * a[p, q]
        if not off > 1e-34 * total:     # also stops on NaN
            break
        for p in range(5):
            for q in range(p + 1, 6):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta     # theta^2 would overflow; t = 1 / (2 theta) to eps
                else:
                    t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(6):
                    akp, akq = a[k, p], a[k, q]
                    a[k, p], a[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(6):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k], a[q, k] = c * apk - s * aqk, s * apk + c * aqk
    eig = np.empty(6)
    for i in range(6):
        # Insertion into ascending order.
        v, j = a[i, i], i
        while j > 0 and eig[j - 1] > v:
            eig[j] = eig[j - 1]
            j -= 1
        eig[j] = v
    return eig


@formula
def index_values(jac, rcm_structure):
    """
    Return every index of one 6x6 Jacobian [v; w], in INDEX_FIELDS order (7 floats).

    ``jac``'s linear rows are already divided by the characteristic length.
    ``rcm_structure``: jac is an RCM Jacobian (jacobian.py), so its known zeros give the
    translational block's and the 6x6's closed forms and Yoshikawa's index as a product of
    two 3x3 determinants (block lower-triangular J, exact to eps where the product of the
    eigenvalues of J J^T loses the small ones).
    """
    rot_big, rot_small = block_eigenvalues(jac, 3)
    if rcm_structure:
        trans_big, trans_small = rcm_linear_eigenvalues(jac)
        yoshikawa = abs(det3_block(jac, 0, 0) * det3_block(jac, 3, 3))
        # Weyl: lambda_max(J^T J) <= lambda_max(J_v J_v^T) + lambda_max(J_w J_w^T).
        lmin, lmax, ok = arrowhead_extreme_eigenvalues(rcm_gram_arrowhead(jac),
                                                       trans_big + rot_big)
        if not ok:
            eig = gram_eigenvalues(jac)
            lmin, lmax = eig[0], eig[5]
    else:
        trans_big, trans_small = block_eigenvalues(jac, 0)
        eig = gram_eigenvalues(jac)
        lmin, lmax = eig[0], eig[5]
        product = 1.0
        for e in eig:
            product *= max(e, 0.0)
        yoshikawa = math.sqrt(product)
    smax, smin = math.sqrt(max(lmax, 0.0)), math.sqrt(max(lmin, 0.0))
    return (smin, smax, ratio(smax, smin, math.inf), ratio(smin, smax, 0.0), yoshikawa,
            block_inverse_condition(trans_big, trans_small),
            block_inverse_condition(rot_big, rot_small))


@formula
def scaled_into(jac, length, out):
    """Write jac with its three linear-velocity rows divided by ``length`` into out."""
    for i in range(6):
        for j in range(6):
            out[i, j] = jac[i, j] / length if i < 3 else jac[i, j]


@batch
def _indices_of(jac, rcm_structure, out):
    for i in prange(jac.shape[0]):
        values = index_values(jac[i], rcm_structure)
        for f in range(7):
            out[f, i] = values[f]


def dexterity_indices(jacobian, characteristic_length_m: float = 1.0,
                      rcm_structure: bool = False) -> DexterityIndices:
    """
    Return all indices of a 6x6 Jacobian [v; w], one (6, 6) or a batch (N, 6, 6).

    ``rcm_structure=True`` only for RCM Jacobians of jacobian.py (their known zeros are
    assumed); any other matrix takes the general route.
    """
    jac = np.asarray(jacobian, dtype=float)
    if jac.shape[-2:] != (6, 6) or jac.ndim not in (2, 3):
        raise ValueError(f'expected a 6x6 Jacobian [v; w] or a batch (N, 6, 6), '
                         f'got shape {jac.shape}')
    length = check_characteristic_length(characteristic_length_m)
    rows = np.array(jac.reshape(-1, 6, 6), dtype=float, order='C', copy=True)
    rows[:, :3, :] /= length
    out = np.empty((7, rows.shape[0]))
    _indices_of(rows.shape[0], rows, bool(rcm_structure), out)
    if jac.ndim == 2:
        return DexterityIndices(*out[:, 0].tolist(), length)
    return DexterityIndices(*out, length)
