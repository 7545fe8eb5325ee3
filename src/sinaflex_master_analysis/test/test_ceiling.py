"""The ceiling of the full-Jacobian manipulability: analytic bound and optimisation."""

import math

import numpy as np

from sinaflex_master_analysis.workspace.ceiling import (ANALYTIC_BOUND, handle_jacobian,
                                                        inverse_condition, maximise,
                                                        superset_jacobian)
from sinaflex_master_analysis.reports.workspace import NUMERICAL_CEILING
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.geometry import load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel


def test_analytic_bound_value():
    assert ANALYTIC_BOUND == math.sqrt(math.sqrt(2) - 1)
    assert 0.643 < ANALYTIC_BOUND < 0.644


def test_bound_ingredients_hold_on_random_jacobians():
    # The three inequalities of the proof, on 20,000 random members of the superset.
    rng = np.random.default_rng(7)
    for _ in range(20_000):
        J = superset_jacobian(rng.normal(size=19) * rng.choice([0.1, 1.0, 5.0]))
        s = np.linalg.svd(J, compute_uv=False)
        smin2, smax2 = s[-1] ** 2, s[0] ** 2
        C = J[3:, 3:]
        assert smin2 <= np.linalg.eigvalsh(C.T @ C)[0] + 1e-9 <= 1.0 + 1e-9     # (i)
        a1 = J[:3, 0]
        assert smax2 >= a1 @ a1 + 1.0 - 1e-9                                       # (ii)
        assert smin2 <= (a1 @ a1) / (1.0 + 1.0 / smax2) + 1e-9                     # (iii)
        assert s[-1] / s[0] <= ANALYTIC_BOUND + 1e-12


def test_no_handle_configuration_beats_the_ceiling():
    # 200,000 random configurations, lengths in m, dm, cm and mm.
    g = load_geometry()
    rng = np.random.default_rng(11)
    for length in (1.0, 0.1, 0.01, 0.001):
        st = evaluate(HandleModel.from_geometry(g, 'right'),
                      rng.uniform(-math.pi, math.pi, size=(50_000, 6)),
                      keep_jacobians=False, characteristic_length_m=length)
        assert st.indices.manipulability.max() < NUMERICAL_CEILING['superset'] + 1e-3


def test_short_optimisation_stays_below_the_recorded_ceiling():
    # A few starts of the optimiser the tool runs (tools/dexterity_ceiling.py, 100 starts):
    # it must get close to, and never beyond, the recorded ceiling.
    template = HandleModel.from_geometry(load_geometry(), 'right')
    best, x, reached = maximise(lambda x: handle_jacobian(x, template), 9, 4,
                                np.random.default_rng(0), maxfev=4000)
    assert 0.38 < best <= NUMERICAL_CEILING['handle'] + 1e-3
    assert inverse_condition(handle_jacobian(x, template)) == best
    best_s, _, _ = maximise(superset_jacobian, 19, 2, np.random.default_rng(1), maxfev=6000)
    assert 0.30 < best_s <= NUMERICAL_CEILING['superset'] + 1e-3
