"""Tracing: run formulas written on plain arithmetic once on symbols, compile the record.

The project's formulas are written once, on "entries" (Python floats or numpy arrays) and a
few ``xp`` functions (sqrt, maximum, ratio, ...). Run on :class:`Symbol` values instead,
they record every operation; :func:`compile_trace` turns the record into one flat Python
function with no glue left between the formulas (tuples, calls, attribute look-ups).

What tracing folds is exact on finite values: constants (lengths, mounting rotations,
structural zeros), x + 0, x - 0, 0 - x, x * 1, x * 0, x / 1, x + (-y) = x - y; repeated
sub-expressions are merged; commutative operands are put in a canonical order, which IEEE
arithmetic does not notice; what no output needs is dropped. So a generated function
equals the interpreted formulas bit for bit (up to the sign of a zero); tests check it.
Used by straight_line.py (the handle's kinematics) and dexterity.py (the arrowhead steps).
"""

import math
import numbers
import re

import numpy as np

_COMMUTATIVE = frozenset('+*')
_COMPARISONS = frozenset(('>', '<', '>=', '<='))


def _operator(op, reflected=False):
    if reflected:
        return lambda self, other: self.trace.binary(op, other, self)
    return lambda self, other: self.trace.binary(op, self, other)


class Symbol:
    """A value in a trace: the name of the local variable that will hold it."""

    __slots__ = ('name', 'trace')

    def __init__(self, name, trace):
        self.name, self.trace = name, trace

    __add__, __radd__ = _operator('+'), _operator('+', True)
    __sub__, __rsub__ = _operator('-'), _operator('-', True)
    __mul__, __rmul__ = _operator('*'), _operator('*', True)
    __truediv__, __rtruediv__ = _operator('/'), _operator('/', True)
    __pow__ = _operator('**')
    __gt__, __lt__, __ge__, __le__ = (_operator(op) for op in ('>', '<', '>=', '<='))

    def __neg__(self):
        return self.trace.negate(self)

    def __abs__(self):
        return self.trace.call('abs', self)

    def __bool__(self):
        raise TypeError('a traced formula branches on a value; give it an xp function')


def _is_number(x):
    return isinstance(x, numbers.Real) and not isinstance(x, Symbol)


class Trace:
    """Records operations as lines ``tN = ...``, merging repeats."""

    def __init__(self):
        self.lines = []         # (target, expression, names it reads)
        self.seen = {}
        self.negation_of = {}   # name of -x -> x
        self.booleans = set()   # names of comparison results (never updated in place)

    def emit(self, expr, *deps):
        sym = self.seen.get(expr)
        if sym is None:
            sym = Symbol(f't{len(self.lines)}', self)
            self.lines.append((sym.name, expr, [d.name for d in deps if isinstance(d, Symbol)]))
            self.seen[expr] = sym
        return sym

    def negate(self, x):
        inner = self.negation_of.get(x.name)
        if inner is not None:
            return inner
        sym = self.emit(f'-{x.name}', x)
        self.negation_of[sym.name] = x
        return sym

    def symbol(self, name):
        return Symbol(name, self)

    @staticmethod
    def text(x):
        if isinstance(x, Symbol):
            return x.name
        text = repr(float(x))
        # A negative literal in parentheses: -0.5 ** t would be -(0.5 ** t).
        return f'({text})' if text.startswith('-') else text

    def binary(self, op, a, b):
        a_num, b_num = _is_number(a), _is_number(b)
        if a_num and b_num:
            return {'+': a + b, '-': a - b, '*': a * b, '/': a / b, '**': a ** b,
                    '>': a > b, '<': a < b, '>=': a >= b, '<=': a <= b}[op]
        # Exact identities on finite values (up to the sign of a zero): x + 0, x - 0, 0 - x,
        # x * 1, x * 0, x / 1, and x + (-y) = x - y, x - (-y) = x + y.
        if op in '+-':
            if b_num and b == 0.0:
                return a
            if a_num and a == 0.0:
                return b if op == '+' else self.negate(b)
            neg_b = self.negation_of.get(b.name) if isinstance(b, Symbol) else None
            if neg_b is not None:
                return self.binary('-' if op == '+' else '+', a, neg_b)
            neg_a = self.negation_of.get(a.name) if isinstance(a, Symbol) else None
            if op == '+' and neg_a is not None:
                return self.binary('-', b, neg_a)
        elif op == '*':
            for k, other in ((a, b), (b, a)):
                if _is_number(k):
                    if k == 0.0:
                        return 0.0
                    if k == 1.0:
                        return other
        elif op == '/' and b_num and b == 1.0:
            return a
        ta, tb = self.text(a), self.text(b)
        if op in _COMMUTATIVE and tb < ta:
            ta, tb = tb, ta
        sym = self.emit(f'{ta} {op} {tb}', a, b)
        if op in _COMPARISONS:
            self.booleans.add(sym.name)
        return sym

    def call(self, fn, *args):
        if all(_is_number(a) for a in args):
            return _FUNCTIONS[fn](*args)
        return self.emit(f'{fn}({", ".join(self.text(a) for a in args)})', *args)

    def live_lines(self, outputs):
        """The (target, expression, names read) lines that the outputs need, in order (dead
        code dropped)."""
        needed = {o.name for o in outputs if isinstance(o, Symbol)}
        keep = []
        for line in reversed(self.lines):
            if line[0] in needed:
                keep.append(line)
                needed.update(line[2])
        return keep[::-1]


# What a traced call runs, for floats and for arrays (``ratio`` for arrays: the caller's).
_FUNCTIONS = {'sqrt': math.sqrt, 'acos': math.acos, 'cos': math.cos, 'sin': math.sin,
              'max': max, 'min': min, 'abs': abs, 'copysign': math.copysign}
_ARRAY_FUNCTIONS = {'sqrt': np.sqrt, 'acos': np.arccos, 'cos': np.cos, 'sin': np.sin,
                    'max': np.maximum, 'min': np.minimum, 'abs': np.abs,
                    'copysign': np.copysign}


class TraceMath:
    """The ``xp`` functions of the formulas (dexterity.FLOAT_MATH / ARRAY_MATH), recorded."""

    def __init__(self, trace, arrays=False):
        self.t, self.arrays = trace, arrays

    def sqrt(self, x):
        return self.t.call('sqrt', x)

    def arccos(self, x):
        return self.t.call('acos', x)

    def cos(self, x):
        return self.t.call('cos', x)

    def maximum(self, a, b):
        return self.t.call('max', a, b)

    def minimum(self, a, b):
        return self.t.call('min', a, b)

    def copysign(self, a, b):
        return self.t.call('copysign', a, b)

    def clip(self, x, lo, hi):
        return self.minimum(self.maximum(x, lo), hi)

    def ratio(self, num, den, fallback):
        t = self.t
        if all(_is_number(v) for v in (num, den)):
            return num / den if den > 0.0 else fallback
        if self.arrays:
            return t.emit(f'ratio({t.text(num)}, {t.text(den)}, {t.text(fallback)})',
                          num, den, fallback)
        return t.emit(f'({t.text(num)} / {t.text(den)} if {t.text(den)} > 0.0 '
                      f'else {t.text(fallback)})', num, den, fallback)


_BINARY = re.compile(r'^(\w+) ([-+*/]) (\S+)$')


def _in_place(target, expr, dying):
    """``a op= b`` for ``target = a op b`` when a (or, for + and *, b) is a float temporary
    used for the last time: no new array, and the chunk's working set stays in the cache."""
    m = _BINARY.match(expr)
    if m is None:
        return None
    a, op, b = m.groups()
    if a not in dying and op in _COMMUTATIVE and b in dying:
        a, b = b, a
    if a not in dying:
        return None
    return f'{a} {op}= {b}; {target} = {a}'


def compile_trace(trace, label, params, groups, arrays, functions=None):
    """Compile the trace into ``program(*params)`` returning the groups' values flat.

    ``groups``: (name, values) in output order; ``functions``: extra names the generated
    code may call (``ratio`` for arrays).

    With arrays, each temporary is deleted after its last use (keeping ~300 arrays of a
    chunk alive until the return pushes the working set out of the cache: 1.5x slower), and
    an operation whose operand dies with it is done in place.
    Returns (function, source, layout {group: (start, stop)}, number of operations).
    """
    outputs = [v for _, values in groups for v in values]
    lines = trace.live_lines(outputs)
    if arrays:
        keep = {o.name for o in outputs if isinstance(o, Symbol)}
        last = {}
        for i, (_, _, deps) in enumerate(lines):
            for d in deps:
                last[d] = i
        body = []
        for i, (target, expr, deps) in enumerate(lines):
            dead = {d for d in deps if last[d] == i and d not in keep and d not in params}
            body.append(_in_place(target, expr, dead - trace.booleans) or
                        f'{target} = {expr}')
            if dead:
                body.append(f'del {", ".join(sorted(dead))}')
    else:
        body = [f'{target} = {expr}' for target, expr, _ in lines]
    layout, k = {}, 0
    for name, values in groups:
        layout[name] = (k, k + len(values))
        k += len(values)
    source = (f'def program({", ".join(params)}):\n    ' + '\n    '.join(body)
              + f'\n    return ({", ".join(trace.text(v) for v in outputs)},)\n')
    namespace = dict(_ARRAY_FUNCTIONS if arrays else _FUNCTIONS, nan=math.nan, inf=math.inf,
                     **(functions or {}))
    exec(compile(source, f'<traced {label}>', 'exec'), namespace)
    return namespace['program'], source, layout, len(lines)
