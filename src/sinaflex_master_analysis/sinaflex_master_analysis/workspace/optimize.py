"""
Design optimisation: which geometry values maximise the workspace's dexterity and size.

The design space (a small YAML file) names geometry values (the dotted keys ``study --vary``
takes) with a [min, max] range, the constraints and the objectives. Every candidate is a full
sweep of the grid with the same code as ``sweep`` (evaluate_candidate, a plain function a
worker calls). The search is optuna's ask-and-tell loop in fixed-size batches: a batch is
asked in trial order, evaluated wherever (evaluate_batch), told back in trial order, so the
sequence of candidates depends on the seed, the batch size and the results alone, never on
how many workers computed them or in which order they finished. A resumed run replays the
recorded results through the same loop (no candidate is evaluated twice) and continues
exactly where an uninterrupted run would be.
"""

from dataclasses import dataclass, field
import hashlib
import math
import os
import time
from typing import Dict, Tuple
import warnings

import numpy as np
import yaml

from sinaflex_master_kinematics.core.geometry import GeometryError, set_value, validate_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel

from sinaflex_master_analysis.workspace.sweep import (DEFAULT_COUNTS, envelope, index_statistics,
                                                      make_grid, run_sweep)

# name -> what it is; every objective is maximised.
OBJECTIVES = {
    'translational_gci': 'GCI of the translational index (mean over the grid, paper eq 7)',
    'fraction_above_0_44': 'fraction of grid points whose translational index exceeds 0.44',
    'worst_index': 'lowest translational index over the grid (the worst pose)',
    'envelope_volume_m3': 'volume of the EE envelope box [m^3]',
    'paper_match': 'minus the distance of GCI, fraction above 0.44, largest index and '
                   'envelope from the paper\'s (0 = a perfect match; tools/tune_geometry.py)',
}
DEFAULT_OBJECTIVES = ('translational_gci', 'envelope_volume_m3')
PAPER_ENVELOPE_MM = (574.0, 484.0, 560.0)
PAPER = {'translational_gci': 0.44, 'fraction_above_0_44': 0.5, 'worst_index': 0.1,
         'envelope_volume_m3': float(np.prod(PAPER_ENVELOPE_MM)) * 1e-9,
         'paper_match': 0.0, 'extent_mm': list(PAPER_ENVELOPE_MM)}
# What the links between the shoulder and the RCM add up to: the arm's reach.
ARM_LINKS = ('upper_arm_length_m', 'forearm_length_m', 'rcm_offset_m')
MAX_SPACE_BYTES = 1 << 20
MAX_PARAMETERS = 16
MAX_BUDGET = 1_000_000
SPACE_KEYS = ('parameters', 'constraints', 'objectives')
CONSTRAINT_KEYS = ('min_envelope_mm', 'max_total_arm_length_m', 'min_points')


class SpaceError(ValueError):
    """An invalid design-space file or optimisation request."""


@dataclass(frozen=True)
class DesignSpace:
    """The ranges searched, the constraints and the objectives."""

    parameters: Dict[str, Tuple[float, float]]
    constraints: Dict[str, object] = field(default_factory=dict)
    objectives: Tuple[str, ...] = DEFAULT_OBJECTIVES
    sha256: str = ''

    def describe(self) -> dict:
        """JSON-ready content."""
        return {'parameters': {k: list(v) for k, v in self.parameters.items()},
                'constraints': dict(self.constraints), 'objectives': list(self.objectives)}


def _finite(value, where):
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise SpaceError(f'{where}: expected a finite number, got {value!r}')
    return float(value)


def check_objectives(names):
    """Return a tuple of known objective names, each once; SpaceError otherwise."""
    if isinstance(names, str) or not isinstance(names, (list, tuple)) or not names:
        raise SpaceError('objectives: expected a non-empty list of names from '
                         + ', '.join(OBJECTIVES))
    for n in names:
        if n not in OBJECTIVES:
            raise SpaceError(f'objectives: unknown {n!r} (choose from {", ".join(OBJECTIVES)})')
    if len(set(names)) != len(names):
        raise SpaceError('objectives: a name given twice')
    return tuple(names)


def load_space(path, base_geometry) -> DesignSpace:
    """
    Read and check a design-space YAML file; SpaceError names the first problem.

    Every parameter is set once on ``base_geometry`` at the middle of its range, so a key
    the geometry does not have is refused before anything runs.
    """
    try:
        if os.path.isdir(path):
            raise SpaceError(f'{path}: is a directory, not a design-space file')
        with open(path, 'rb') as f:
            raw = f.read(MAX_SPACE_BYTES + 1)
    except OSError as exc:
        raise SpaceError(f'{path}: cannot read ({exc.strerror or exc})') from None
    if len(raw) > MAX_SPACE_BYTES:
        raise SpaceError(f'{path}: larger than {MAX_SPACE_BYTES:,} bytes; not a design space')
    try:
        data = yaml.safe_load(raw.decode('utf-8'))
    except UnicodeDecodeError:
        raise SpaceError(f'{path}: not UTF-8 text') from None
    except yaml.YAMLError as exc:
        where = getattr(exc, 'problem_mark', None)
        line = f' (line {where.line + 1})' if where is not None else ''
        raise SpaceError(f'{path}: not valid YAML{line}') from None
    except RecursionError:
        raise SpaceError(f'{path}: nested too deeply') from None
    if not isinstance(data, dict):
        raise SpaceError(f'{path}: expected a mapping with "parameters", got '
                         f'{type(data).__name__}')
    unknown = [k for k in data if k not in SPACE_KEYS]
    if unknown:
        raise SpaceError(f'{path}: unknown key {unknown[0]!r} (expected {", ".join(SPACE_KEYS)})')
    params = data.get('parameters')
    if not isinstance(params, dict) or not params:
        raise SpaceError(f'{path}: "parameters" must map geometry keys to [min, max]')
    if len(params) > MAX_PARAMETERS:
        raise SpaceError(f'{path}: at most {MAX_PARAMETERS} parameters, got {len(params)}')
    parameters = {}
    for key, rng in params.items():
        if not isinstance(key, str):
            raise SpaceError(f'parameters: key {key!r} is not a dotted geometry key')
        if not isinstance(rng, (list, tuple)) or len(rng) != 2:
            raise SpaceError(f'parameters.{key}: expected [min, max], got {rng!r}')
        lo, hi = (_finite(v, f'parameters.{key}') for v in rng)
        if not lo < hi:
            raise SpaceError(f'parameters.{key}: min {lo} must be below max {hi}')
        if isinstance(_node(base_geometry.to_dict(), key), list):
            raise SpaceError(f'parameters.{key}: names a list, not a number; vary one '
                             f'entry ({key}.0, {key}.1, ...)')
        try:
            set_value(base_geometry, key, 0.5 * (lo + hi))
        except GeometryError as exc:
            raise SpaceError(f'parameters.{key}: {exc}') from None
        parameters[key] = (lo, hi)
    constraints = _constraints(data.get('constraints') or {})
    objectives = check_objectives(data['objectives']) if 'objectives' in data \
        else DEFAULT_OBJECTIVES
    return DesignSpace(parameters, constraints, objectives, hashlib.sha256(raw).hexdigest())


def _node(data, dotted_key):
    # The value a dotted key names in the geometry's dict, or None if there is none.
    node = data
    try:
        for part in dotted_key.split('.'):
            node = node[int(part)] if isinstance(node, list) else node[part]
    except (KeyError, IndexError, ValueError, TypeError):
        return None
    return node


def _constraints(table):
    if not isinstance(table, dict):
        raise SpaceError('constraints: expected a mapping')
    out = {}
    for key, value in table.items():
        if key not in CONSTRAINT_KEYS:
            raise SpaceError(f'constraints: unknown {key!r} (expected '
                             f'{", ".join(CONSTRAINT_KEYS)})')
        if key == 'min_envelope_mm':
            if value == 'paper':
                value = list(PAPER_ENVELOPE_MM)
            if not isinstance(value, (list, tuple)) or len(value) != 3:
                raise SpaceError('constraints.min_envelope_mm: expected [x, y, z] in mm or '
                                 '"paper"')
            out[key] = [_finite(v, f'constraints.{key}') for v in value]
        elif key == 'max_total_arm_length_m':
            v = _finite(value, f'constraints.{key}')
            if v <= 0:
                raise SpaceError(f'constraints.{key}: must be positive')
            out[key] = v
        else:
            v = _finite(value, f'constraints.{key}')
            if v < 0 or v != int(v):
                raise SpaceError(f'constraints.{key}: must be a non-negative integer')
            out[key] = int(v)
    return out


def candidate_geometry(base, parameters):
    """Return the validated geometry with the candidate's values set (GeometryError if invalid)."""
    g = base
    for key, value in parameters.items():
        g = set_value(g, key, float(value))
    return g


def constraint_values(constraints, geometry, points, extent_mm):
    """Each constraint as a value that is <= 0 when it holds (optuna's convention)."""
    out = {}
    if 'min_envelope_mm' in constraints:
        for axis, need, have in zip('xyz', constraints['min_envelope_mm'], extent_mm):
            out[f'envelope_{axis}_mm'] = float(need - have)
    if 'max_total_arm_length_m' in constraints:
        total = sum(getattr(geometry, k) for k in ARM_LINKS)
        out['total_arm_length_m'] = float(total - constraints['max_total_arm_length_m'])
    out['points'] = float(max(1, constraints.get('min_points', 1)) - points)
    return out


def evaluate_candidate(base_data, parameters, constraints, handle='right',
                       counts=DEFAULT_COUNTS):
    """
    Sweep one candidate design and return its objectives and constraint values.

    ``base_data``: the base geometry as its dict; ``parameters``: {key: value}. A candidate
    the geometry rejects (e.g. a lower limit above the upper) gets ``error`` and no
    objectives. Plain values in and out: this is what a worker runs.
    """
    t0 = time.perf_counter()
    out = {'parameters': dict(parameters), 'objectives': None, 'constraints': None,
           'feasible': False, 'points': 0, 'extent_mm': None, 'error': None}
    try:
        g = candidate_geometry(validate_geometry(base_data), parameters)
    except GeometryError as exc:
        out['error'] = str(exc)
        out['elapsed_s'] = time.perf_counter() - t0
        return out
    result = run_sweep(HandleModel.from_geometry(g, handle), make_grid(g, counts, force=True))
    n = int(result.q.shape[0])
    extent = envelope(result.p_ee_m)['extent_mm'] if n else [0.0, 0.0, 0.0]
    if n:
        stats = index_statistics(result.readings['translational'])
        objectives = {'translational_gci': stats['gci'],
                      'fraction_above_0_44': stats['fraction_above_0_44'],
                      'worst_index': stats['min'],
                      'envelope_volume_m3': float(np.prod(extent)) * 1e-9,
                      'paper_match': -paper_distance(stats, extent)}
    else:
        objectives = {k: 0.0 for k in OBJECTIVES}
        objectives['paper_match'] = -paper_distance(None, extent)
    cons = constraint_values(constraints, g, n, extent)
    out.update(objectives=objectives, constraints=cons, points=n, extent_mm=extent,
               feasible=all(v <= 0 for v in cons.values()),
               elapsed_s=time.perf_counter() - t0)
    return out


def paper_distance(stats, extent_mm):
    """
    How far a sweep is from the paper's section IV, as a weighted sum of squares.

    GCI 0.44, at least 53 % above 0.44 (the paper: more than half), the largest index 0.9
    and the envelope 574 x 484 x 560 mm (relative errors), the weights of the original
    tune_geometry fit. ``stats`` None (no point) is the worst case of the index terms.
    """
    ext = (np.asarray(extent_mm, float) - PAPER_ENVELOPE_MM) / PAPER_ENVELOPE_MM
    if stats is None:
        return float(100 * 0.44 ** 2 + 100 * 0.53 ** 2 + 10 * 0.81 + 10 * np.sum(ext ** 2))
    return float(100 * (stats['gci'] - 0.44) ** 2
                 + 100 * max(0.0, 0.53 - stats['fraction_above_0_44']) ** 2
                 + 10 * (stats['max'] - 0.9) ** 2 + 10 * np.sum(ext ** 2))


def dominates(a, b):
    """Objective vector ``a`` is at least as good as ``b`` everywhere and better somewhere."""
    return all(x >= y for x, y in zip(a, b)) and any(x > y for x, y in zip(a, b))


def pareto_numbers(evaluations, objectives):
    """Trial numbers of the feasible evaluations no other feasible one dominates."""
    feasible = [e for e in evaluations if e['error'] is None and e['feasible']]
    vectors = [[e['objectives'][k] for k in objectives] for e in feasible]
    front = []
    for i, e in enumerate(feasible):
        if not any(dominates(vectors[j], vectors[i]) for j in range(len(feasible)) if j != i):
            front.append(e['number'])
    return front


def best_numbers(evaluations, objectives):
    """Per objective, the trial number of the best feasible evaluation (lowest number on ties)."""
    feasible = [e for e in evaluations if e['error'] is None and e['feasible']]
    return {k: max(feasible, key=lambda e: (e['objectives'][k], -e['number']))['number']
            for k in objectives} if feasible else {}


def sampler_for(objectives, seed, batch_size):
    """
    Return the optuna sampler: NSGA-II for several objectives, TPE for one.

    NSGA-II's population is the batch, so each batch is one generation; TPE's constant liar
    spreads the candidates of one batch (asked before any of them is told). Both read the
    constraint values each trial carries (Trial.set_constraint).
    """
    import optuna
    if len(objectives) > 1:
        return optuna.samplers.NSGAIISampler(population_size=max(2, batch_size), seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=max(10, batch_size),
                                          multivariate=True, constant_liar=True)


class OptimizeError(RuntimeError):
    """A resumed run whose record does not match what the loop asks again."""


def optimize(space, budget, seed, batch_size, evaluate_batch, previous=(), on_batch=None):
    """
    Run the search: ``budget`` candidates in batches of ``batch_size``.

    ``evaluate_batch([(number, parameters), ...])`` returns {number: evaluation}
    (evaluate_candidate's dict, plus ``worker``), computed anywhere. ``previous``: the
    evaluations of an earlier run of the same space, seed and batch size; each is told again
    instead of being evaluated. ``on_batch(evaluations, n_new)`` after every batch.
    Returns (evaluations in trial order, how many were evaluated in this call, the optuna
    study).
    """
    import optuna
    from optuna.distributions import FloatDistribution
    from optuna.trial import TrialState
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    objectives = space.objectives
    study = optuna.create_study(directions=['maximize'] * len(objectives),
                                sampler=sampler_for(objectives, seed, batch_size))
    dists = {k: FloatDistribution(lo, hi) for k, (lo, hi) in space.parameters.items()}
    known = {e['number']: e for e in previous}
    evaluations, n_new = [], 0
    while len(evaluations) < budget:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            trials = [study.ask(dists) for _ in range(min(batch_size,
                                                          budget - len(evaluations)))]
        todo = []
        for t in trials:
            e = known.get(t.number)
            if e is None:
                todo.append((t.number, dict(t.params)))
            elif e['parameters'] != t.params:
                raise OptimizeError(f'candidate {t.number}: the recorded parameters differ '
                                    f'from what the search asks again (another optuna '
                                    f'version?); start a fresh --out')
        fresh = evaluate_batch(todo) if todo else {}
        n_new += len(todo)
        for t in trials:
            e = known.get(t.number) or {'number': t.number, **fresh[t.number]}
            if e['error'] is None:
                for name, value in e['constraints'].items():
                    t.set_constraint(name, value)
                study.tell(t, [e['objectives'][k] for k in objectives])
            else:
                study.tell(t, state=TrialState.FAIL)
            evaluations.append(e)
        if on_batch is not None:
            on_batch(evaluations, n_new)
    return evaluations, n_new, study
