"""One handle's kinematics as generated straight-line code, traced from the entry formulas.

The formulas of kinematics.py, jacobian.py and dexterity.py are written once, on "entries"
(floats or arrays). Interpreted on floats, one configuration cost ~25 us, mostly in the
Python glue between them. This module runs them once per model on symbols (tracing.py) and
compiles one flat function: of the six joint angles for one configuration (the 1 kHz path),
of the joints' cosines and sines as numpy code for a batch. Nothing is re-derived here: the
generated code is the formulas' own operations in their own order, bit for bit (tested).
"""

import math

import numpy as np

from sinaflex_master_kinematics.core.dexterity import (ARRAY_MATH, closed_form_indices,
                                                       rcm_gram_arrowhead)
from sinaflex_master_kinematics.core.jacobian import chain_entries, shift_entries
from sinaflex_master_kinematics.core.tracing import Trace, TraceMath, compile_trace


def _handle_groups(model, c, s, xp, index_point, length, ee_jacobian, rcm_jacobian,
                   index_jacobian, arrowhead):
    """The named output groups of one handle, traced: poses, Jacobians, closed forms and
    (arrowhead) the RCM Gram's arrowhead for the batched 6x6 extremes."""
    r, p_rcm, p_ee, j_rcm = chain_entries(model, c, s)
    j_ee = shift_entries(j_rcm, tuple(a - b for a, b in zip(p_ee, p_rcm))) \
        if ee_jacobian else ()
    rcm = index_point == 'rcm'
    j_idx = j_rcm if rcm else j_ee
    if length != 1.0:
        j_idx = tuple(e / length for e in j_idx[:18]) + tuple(j_idx[18:])
    trans, rot, yoshikawa, trans_ic, rot_ic = closed_form_indices(j_idx, xp, rcm)
    groups = [('R_base_ee', r), ('p_base_rcm_m', p_rcm), ('p_base_ee_m', p_ee)]
    if rcm_jacobian:
        groups.append(('jacobian_rcm_base', j_rcm))
    if ee_jacobian:
        groups.append(('jacobian_ee_base', j_ee))
    if index_jacobian:
        groups.append(('index_jacobian', j_idx))
    groups += [('translational', trans), ('rotational', rot),
               ('yoshikawa', (math.nan if yoshikawa is None else yoshikawa,)),
               ('translational_inverse_condition', (trans_ic,)),
               ('rotational_inverse_condition', (rot_ic,))]
    if arrowhead:
        h1, h3, d, b1, b3 = rcm_gram_arrowhead(j_idx)
        groups.append(('arrowhead', (h1, h3) + tuple(d) + tuple(b1[1:]) + tuple(b3)))
    return groups


class _Program:
    """What both kinds of program share: reading the groups of an output."""

    def _laid_out(self, layout, index_point, length):
        self.layout = layout
        self.index_point, self.characteristic_length_m = index_point, length
        self._closed_at = layout['translational'][0]

    def group(self, out, name):
        """The values of one group in an output of the program."""
        a, b = self.layout[name]
        return out[a:b]

    def closed_forms(self, out):
        """The :func:`dexterity.closed_form_indices` tuple in an output of the program."""
        k = self._closed_at
        return ((out[k], out[k + 1]), (out[k + 2], out[k + 3]),
                out[k + 4] if self.index_point == 'rcm' else None, out[k + 5], out[k + 6])


class ScalarProgram(_Program):
    """One configuration's poses, Jacobians and closed-form indices as one generated function.

    ``program(q0, ..., q5)`` returns a flat tuple of floats laid out by ``layout``:
    ``R_base_ee`` (9, row-major), ``p_base_rcm_m``, ``p_base_ee_m`` (3 each),
    ``jacobian_rcm_base`` (36), ``jacobian_ee_base`` (36, if traced with it),
    ``index_jacobian`` (36: the Jacobian the indices are of, linear rows divided by the
    characteristic length; only when that is not the RCM Jacobian itself), the (largest,
    smallest) eigenvalues of the translational and rotational 3-row blocks, Yoshikawa's
    index (RCM point only; NaN otherwise) and the two block inverse conditions.
    """

    def __init__(self, model, index_point='rcm', characteristic_length_m=1.0,
                 ee_jacobian=True):
        ee_jacobian = ee_jacobian or index_point == 'ee'
        length = float(characteristic_length_m)
        scaled = length != 1.0 or index_point != 'rcm'
        trace = Trace()
        q = [trace.symbol(f'q{i}') for i in range(6)]
        c = tuple(trace.call('cos', qi) for qi in q)
        s = tuple(trace.call('sin', qi) for qi in q)
        groups = _handle_groups(model, c, s, TraceMath(trace), index_point, length,
                                ee_jacobian, True, scaled, False)
        self.program, self.source, layout, self.n_operations = compile_trace(
            trace, f'{model.name} {index_point}', [x.name for x in q], groups, False)
        self._laid_out(layout, index_point, length)
        self.ee_jacobian = ee_jacobian
        # The matrices and vectors come first (one array for them all); then the closed forms.
        self.n_arrays = self._closed_at
        self.slices = {name: slice(*layout[name]) for name in
                       ('R_base_ee', 'p_base_rcm_m', 'p_base_ee_m', 'jacobian_rcm_base',
                        'jacobian_ee_base') if name in layout}
        index = 'index_jacobian' if scaled else 'jacobian_rcm_base'
        self.index_jacobian = slice(*layout[index])

    def __call__(self, q0, q1, q2, q3, q4, q5):
        return self.program(q0, q1, q2, q3, q4, q5)


class BatchProgram(_Program):
    """The same groups for a batch, as one generated numpy function of the joints' cosines
    and sines (12 arrays (N,)): ``program(c0, ..., c5, s0, ..., s5)``.

    Groups as :class:`ScalarProgram`'s, except: ``jacobian_rcm_base`` and
    ``jacobian_ee_base`` only when kept; ``index_jacobian`` only for the EE point (its 6x6
    singular values come from LAPACK); ``arrowhead`` (RCM point: h1, h3, d (4), b1[1:] (3),
    b3 (4), see dexterity.rcm_gram_arrowhead) for the certified 6x6 extremes. Values that
    the model makes constant come back as arrays too.
    """

    def __init__(self, model, index_point='rcm', characteristic_length_m=1.0,
                 ee_jacobian=True, keep_jacobians=True):
        rcm = index_point == 'rcm'
        length = float(characteristic_length_m)
        trace = Trace()
        c = tuple(trace.symbol(f'c{i}') for i in range(6))
        s = tuple(trace.symbol(f's{i}') for i in range(6))
        self.ee_jacobian = (ee_jacobian and keep_jacobians) or not rcm
        groups = _handle_groups(model, c, s, TraceMath(trace, arrays=True), index_point,
                                length, self.ee_jacobian, keep_jacobians, not rcm, rcm)
        self._program, self.source, layout, self.n_operations = compile_trace(
            trace, f'{model.name} {index_point} batch', [x.name for x in c + s], groups,
            True, {'ratio': ARRAY_MATH.ratio})
        self._laid_out(layout, index_point, length)

    def __call__(self, c, s):
        out = self._program(*c, *s)
        n = c[0].shape
        return tuple(np.full(n, v) if isinstance(v, float) else v for v in out)


_CACHE = {}


def _cached(kind, model, *options):
    key = (kind, id(model)) + options
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not model:
        if len(_CACHE) >= 64:       # bounded: a swept parameter must not grow it for ever
            _CACHE.pop(next(iter(_CACHE)))
        hit = (model, kind(model, *options))
        _CACHE[key] = hit
    return hit[1]


def scalar_program(model, index_point='rcm', characteristic_length_m=1.0, ee_jacobian=True):
    """The :class:`ScalarProgram` of a model and options, generated once (~3 ms) and cached.

    Models are frozen, so a model object always maps to the same program.
    """
    return _cached(ScalarProgram, model, index_point, float(characteristic_length_m),
                   bool(ee_jacobian or index_point == 'ee'))


def batch_program(model, index_point='rcm', characteristic_length_m=1.0, ee_jacobian=True,
                  keep_jacobians=True):
    """The :class:`BatchProgram` of a model and options, generated once and cached."""
    return _cached(BatchProgram, model, index_point, float(characteristic_length_m),
                   bool(ee_jacobian), bool(keep_jacobians))
