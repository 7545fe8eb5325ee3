"""
The EE twist (core/crtk.py) and the body Jacobian the node publishes.

Both are checked against finite differences of the pose.
"""

import numpy as np

from sinaflex_master_kinematics.core.crtk import ee_twist_base
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.jacobian import jacobian_in_ee_frame
from sinaflex_master_kinematics.core.kinematics import HandleModel


def _vee(W):
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def test_twist_and_body_jacobian_equal_finite_differences(rng):
    g = load_geometry()
    lo, hi = (np.array(v) for v in g.limits_array())
    for handle in ('left', 'right'):
        model = HandleModel.from_geometry(g, handle)
        for _ in range(5):
            q = rng.uniform(lo * 0.8, hi * 0.8)
            qd = rng.normal(size=6)
            st = evaluate(model, q, ee_jacobian=True)
            R, h = st.R_base_ee, 1e-7
            fd_body = np.zeros((6, 6))
            for i in range(6):
                e = np.zeros(6)
                e[i] = h
                a, b = evaluate(model, q + e), evaluate(model, q - e)
                fd_body[:3, i] = R.T @ (a.p_base_ee_m - b.p_base_ee_m) / (2 * h)
                fd_body[3:, i] = _vee(R.T @ (a.R_base_ee - b.R_base_ee) / (2 * h))
            assert np.allclose(jacobian_in_ee_frame(st.jacobian_ee_base, R), fd_body, atol=1e-6)
            a, b = evaluate(model, q + h * qd), evaluate(model, q - h * qd)
            v = (a.p_base_ee_m - b.p_base_ee_m) / (2 * h)
            w = _vee((a.R_base_ee - b.R_base_ee) / (2 * h) @ R.T)
            assert np.allclose(ee_twist_base(st.jacobian_ee_base, qd), np.concatenate([v, w]),
                               atol=1e-6)
