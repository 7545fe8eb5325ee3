"""
Load and validate the console's geometry (YAML) into frozen dataclasses.

:class:`ConsoleGeometry` holds the console's design values as the YAML gives them (links,
mounting, limits, transmissions, which handles are mirrored): constant, validated once, shared by
the node, the CLI and the analysis tools. One handle's chain, the model the formulas read, is
``core.kinematics.HandleModel`` (built from it). Every length is in metres and every angle in
radians.
"""

from dataclasses import dataclass, field
from functools import cached_property
import hashlib
import json
import math
import os
from typing import Mapping, Optional, Tuple

from sinaflex_master_kinematics.core.bounded_yaml import (MAX_FILE_BYTES, YamlLimitError,
                                                          describe, load_bounded_yaml, short)

ARM_JOINTS = ('theta1', 'theta2', 'theta3')
GIMBAL_JOINTS = ('yaw', 'pitch', 'roll')
KINEMATIC_JOINTS = ARM_JOINTS + GIMBAL_JOINTS
ALL_JOINTS = KINEMATIC_JOINTS + ('gripper',)
MOTOR_JOINTS = ARM_JOINTS
ENCODER_JOINTS = GIMBAL_JOINTS + ('gripper',)
HANDLE_NAMES = ('left', 'right')
FORMAT_VERSION = 1
# Bounds that keep every later sum and product finite (and catch unit mistakes: mm for m).
MAX_LENGTH_M = 100.0
MIN_LENGTH_M = 1e-6
MAX_ANGLE_RAD = 100.0
MAX_RATIO = 1e6


class GeometryError(ValueError):
    """A geometry file or value is invalid; the message names the offending key."""


@dataclass(frozen=True)
class Transmission:
    """Driver reading to joint angle: ``joint = sign * (raw - zero_offset_rad) / ratio``."""

    ratio: float = 1.0
    sign: int = 1
    zero_offset_rad: float = 0.0

    def to_joint(self, raw_rad):
        """Convert a raw driver reading [rad] (scalar or array) to the joint angle [rad]."""
        return self.sign * (raw_rad - self.zero_offset_rad) / self.ratio

    def to_raw(self, joint_rad):
        """Inverse of :meth:`to_joint` (used by the simulator)."""
        return joint_rad * self.ratio * self.sign + self.zero_offset_rad


@dataclass(frozen=True)
class ConsoleGeometry:
    """The console's design values, both handles. See config/geometry.yaml, docs/kinematics.md."""

    shoulder_offset_m: Tuple[float, float, float]
    upper_arm_length_m: float
    forearm_length_m: float
    rcm_offset_m: float
    r_ee_m: float
    ee1_R_0g: Tuple[Tuple[float, float, float], ...]
    joint_limits_rad: Mapping[str, Tuple[float, float]]
    theta2_minus_theta3_rad: Tuple[float, float]
    motor_transmissions: Mapping[str, Transmission]
    encoder_transmissions: Mapping[str, Transmission]
    mirrored: Mapping[str, bool]
    source: Optional[str] = field(default=None, compare=False)

    @property
    def rcm_distance_m(self) -> float:
        """Distance from the elbow to the RCM along the last link, L2 + rcm offset [m]."""
        return self.forearm_length_m + self.rcm_offset_m

    @property
    def handles(self) -> Tuple[str, ...]:
        """Names of the handles this geometry defines."""
        return tuple(self.mirrored)

    def limits_array(self, joints=KINEMATIC_JOINTS):
        """Return (lower, upper) tuples of the limits of ``joints`` [rad]."""
        if joints == KINEMATIC_JOINTS:
            return self._kinematic_limits
        return self._limits(joints)

    @cached_property
    def _kinematic_limits(self):
        # Cached: the 1 kHz path checks the limits of every sample.
        return self._limits(KINEMATIC_JOINTS)

    def _limits(self, joints):
        lower = tuple(self.joint_limits_rad[j][0] for j in joints)
        upper = tuple(self.joint_limits_rad[j][1] for j in joints)
        return lower, upper

    def to_dict(self) -> dict:
        """Return the geometry in the YAML file's layout (round-trips through load)."""
        def tx(table):
            return {k: {'ratio': v.ratio, 'sign': v.sign, 'zero_offset_rad': v.zero_offset_rad}
                    for k, v in table.items()}
        return {
            'format_version': FORMAT_VERSION,
            'links': {
                'shoulder_offset_m': list(self.shoulder_offset_m),
                'upper_arm_length_m': self.upper_arm_length_m,
                'forearm_length_m': self.forearm_length_m,
                'rcm_offset_m': self.rcm_offset_m,
                'r_ee_m': self.r_ee_m,
            },
            'mounting': {'ee1_R_0g': [list(r) for r in self.ee1_R_0g]},
            'joint_limits_rad': {k: list(v) for k, v in self.joint_limits_rad.items()},
            'interference': {'theta2_minus_theta3_rad': list(self.theta2_minus_theta3_rad)},
            'transmissions': {'motor': tx(self.motor_transmissions),
                              'encoder': tx(self.encoder_transmissions)},
            'handles': {k: {'mirrored': v} for k, v in self.mirrored.items()},
        }

    def sha256(self) -> str:
        """Hash of the geometry's values (not of the file's text), for report provenance."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()


def config_path(filename: str) -> str:
    """Path of a file of the package's config folder: installed (share), else the source's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        path = os.path.join(get_package_share_directory('sinaflex_master_kinematics'),
                            'config', filename)
        if os.path.isfile(path):
            return path
    except Exception:  # noqa: BLE001 - not installed / no ament index: use the source copy
        pass
    package_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return os.path.join(package_root, 'config', filename)


def default_geometry_path() -> str:
    """Path of the installed default geometry (share folder), else the source tree's copy."""
    return config_path('geometry.yaml')


def load_geometry(path: Optional[str] = None) -> ConsoleGeometry:
    """
    Load and validate a geometry YAML file (the installed default when ``path`` is None).

    Bounded whatever the file holds: at most 1 MiB is read, the YAML is built by
    :func:`load_bounded_yaml` (duplicate and non-string keys, alias bombs, deep nesting, long
    scalars and unusual tags are errors), and every error is one GeometryError line naming the
    key, never the repr of a whole value.
    """
    path = path or default_geometry_path()
    name = short(path, 200)
    try:
        with open(path, 'rb') as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise GeometryError(f'cannot read geometry file {name}: {exc.strerror}') from None
    if len(raw) > MAX_FILE_BYTES:
        raise GeometryError(f'geometry file {name}: larger than {MAX_FILE_BYTES} bytes '
                            f'(1 MiB); a geometry file is a few KB')
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise GeometryError(f'geometry file {name}: not UTF-8 text (byte {exc.start})') from None
    try:
        data = load_bounded_yaml(text, where=f'geometry file {name}')
    except YamlLimitError as exc:
        raise GeometryError(str(exc)) from None
    return validate_geometry(data, source=path)


def _string_keys(table, where):
    for k in table:
        if not isinstance(k, str):
            raise GeometryError(f'{where}: non-string key {describe(k)}; keys are names')


def _names(keys, limit=5):
    keys = [short(k) for k in keys]
    more = f' (and {len(keys) - limit} more)' if len(keys) > limit else ''
    return ', '.join(keys[:limit]) + more


def _check_keys(table, expected, where):
    if not isinstance(table, dict):
        raise GeometryError(f'{where}: expected a mapping, got {type(table).__name__}')
    _string_keys(table, where)
    unknown = sorted(set(table) - set(expected))
    missing = [k for k in expected if k not in table]
    if unknown:
        raise GeometryError(f'{where}: unknown key(s) {_names(unknown)} '
                            f'(expected {", ".join(expected)})')
    if missing:
        raise GeometryError(f'{where}: missing key(s) {", ".join(missing)}')


def _number(value, key, positive=False, bound=MAX_LENGTH_M, unit='m'):
    """Return a finite float with ``|value| <= bound`` (and ``>= MIN_LENGTH_M`` when positive)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = ''
        if isinstance(value, str) and _looks_like_a_number(value):
            # YAML 1.1 reads 1e-3 (no dot) and 1.0e3 (no sign) as text.
            hint = ' (YAML reads this as text: write exponents as 1.0e-3 or 1.0e+3)'
        raise GeometryError(f'{key}: expected a number, got {describe(value)}{hint}')
    try:
        as_float = float(value)
    except OverflowError:
        raise GeometryError(f'{key}: {describe(value)} is too large (|value| <= {bound:g} '
                            f'[{unit}])') from None
    if not math.isfinite(as_float):
        raise GeometryError(f'{key}: must be finite, got {as_float!r}')
    if abs(as_float) > bound:
        raise GeometryError(f'{key}: {as_float:.6g} is out of range (|value| <= {bound:g} '
                            f'[{unit}])')
    if positive and as_float < MIN_LENGTH_M:
        raise GeometryError(f'{key}: must be > 0 [m] (at least {MIN_LENGTH_M:g}), '
                            f'got {as_float:.6g}')
    return as_float


def _looks_like_a_number(text):
    try:
        float(text)
        return True
    except ValueError:
        return False


def _angle(value, key):
    return _number(value, key, bound=MAX_ANGLE_RAD, unit='rad')


def _vector(value, key, n, number=_number):
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise GeometryError(f'{key}: expected a list of {n} numbers, got {describe(value)}')
    return tuple(number(v, f'{key}[{i}]') for i, v in enumerate(value))


def _interval(value, key):
    lo, hi = _vector(value, key, 2, number=_angle)
    if not lo < hi:
        raise GeometryError(f'{key}: min must be < max, got [{lo}, {hi}]')
    return lo, hi


def _rotation(value, key):
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise GeometryError(f'{key}: expected 3 rows of 3 numbers')
    rows = tuple(_vector(r, f'{key}[{i}]', 3, number=_unitless) for i, r in enumerate(value))
    for i in range(3):
        for j in range(3):
            dot = sum(rows[i][k] * rows[j][k] for k in range(3))
            if abs(dot - (1.0 if i == j else 0.0)) > 1e-6:
                raise GeometryError(f'{key}: not orthonormal (row {i} . row {j} = {dot:.6g})')
    (a, b, c), (d, e, f), (g, h, i) = rows
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if det < 0:
        raise GeometryError(f'{key}: determinant is {det:.6g}; a rotation needs +1')
    return rows


def _unitless(value, key):
    return _number(value, key, bound=MAX_RATIO, unit='1')


def _transmissions(table, joints, where):
    _check_keys(table, joints, where)
    out = {}
    for j in joints:
        key = f'{where}.{j}'
        _check_keys(table[j], ('ratio', 'sign', 'zero_offset_rad'), key)
        ratio = _unitless(table[j]['ratio'], f'{key}.ratio')
        if abs(ratio) < 1.0 / MAX_RATIO:
            raise GeometryError(f'{key}.ratio: must be non-zero (|ratio| >= {1 / MAX_RATIO:g})')
        sign = table[j]['sign']
        if isinstance(sign, bool) or not isinstance(sign, (int, float)) or sign not in (1, -1):
            raise GeometryError(f'{key}.sign: must be 1 or -1, got {describe(sign)}')
        out[j] = Transmission(ratio, int(sign), _angle(table[j]['zero_offset_rad'],
                                                       f'{key}.zero_offset_rad'))
    return out


def validate_geometry(data, source: Optional[str] = None) -> ConsoleGeometry:
    """Validate a geometry mapping (the YAML's layout) and return a :class:`ConsoleGeometry`."""
    _check_keys(data, ('format_version', 'links', 'mounting', 'joint_limits_rad',
                       'interference', 'transmissions', 'handles'), 'geometry')
    version = data['format_version']
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise GeometryError(f'format_version: expected {FORMAT_VERSION}, got {describe(version)}')
    links = data['links']
    _check_keys(links, ('shoulder_offset_m', 'upper_arm_length_m', 'forearm_length_m',
                        'rcm_offset_m', 'r_ee_m'), 'links')
    lengths = {k: _number(links[k], f'links.{k}', positive=True)
               for k in ('upper_arm_length_m', 'forearm_length_m', 'r_ee_m')}
    # The RCM may sit at the gimbal mount (0) or beyond it, never behind the elbow.
    rcm_offset = _number(links['rcm_offset_m'], 'links.rcm_offset_m')
    if lengths['forearm_length_m'] + rcm_offset <= 0.0:
        raise GeometryError('links.rcm_offset_m: forearm_length_m + rcm_offset_m must be > 0')
    _check_keys(data['mounting'], ('ee1_R_0g',), 'mounting')
    limits_in = data['joint_limits_rad']
    _check_keys(limits_in, ALL_JOINTS, 'joint_limits_rad')
    limits = {j: _interval(limits_in[j], f'joint_limits_rad.{j}') for j in ALL_JOINTS}
    _check_keys(data['interference'], ('theta2_minus_theta3_rad',), 'interference')
    interference = _interval(data['interference']['theta2_minus_theta3_rad'],
                             'interference.theta2_minus_theta3_rad')
    _check_keys(data['transmissions'], ('motor', 'encoder'), 'transmissions')
    handles = data['handles']
    if not isinstance(handles, dict) or not handles:
        raise GeometryError('handles: expected a mapping with at least one of left, right')
    _string_keys(handles, 'handles')
    unknown = sorted(set(handles) - set(HANDLE_NAMES))
    if unknown:
        raise GeometryError(f'handles: unknown handle(s) {_names(unknown)} '
                            f'(expected left and/or right)')
    mirrored = {}
    for h in HANDLE_NAMES:
        if h in handles:
            _check_keys(handles[h], ('mirrored',), f'handles.{h}')
            if not isinstance(handles[h]['mirrored'], bool):
                raise GeometryError(f'handles.{h}.mirrored: expected true or false')
            mirrored[h] = handles[h]['mirrored']
    return ConsoleGeometry(
        shoulder_offset_m=_vector(links['shoulder_offset_m'], 'links.shoulder_offset_m', 3),
        upper_arm_length_m=lengths['upper_arm_length_m'],
        forearm_length_m=lengths['forearm_length_m'],
        rcm_offset_m=rcm_offset,
        r_ee_m=lengths['r_ee_m'],
        ee1_R_0g=_rotation(data['mounting']['ee1_R_0g'], 'mounting.ee1_R_0g'),
        joint_limits_rad=limits,
        theta2_minus_theta3_rad=interference,
        motor_transmissions=_transmissions(data['transmissions']['motor'], MOTOR_JOINTS,
                                           'transmissions.motor'),
        encoder_transmissions=_transmissions(data['transmissions']['encoder'], ENCODER_JOINTS,
                                             'transmissions.encoder'),
        mirrored=mirrored,
        source=source,
    )


def set_value(geometry: ConsoleGeometry, dotted_key: str, value: float) -> ConsoleGeometry:
    """
    Return a validated copy with one numeric value changed, addressed as in the YAML.

    Examples: ``links.upper_arm_length_m``, ``joint_limits_rad.theta2.1``,
    ``links.shoulder_offset_m.2``. Used by design studies that vary one parameter.
    """
    data = geometry.to_dict()
    parts = dotted_key.split('.')
    node = data
    try:
        for p in parts[:-1]:
            node = node[int(p)] if isinstance(node, list) else node[p]
        last = int(parts[-1]) if isinstance(node, list) else parts[-1]
        if isinstance(node, dict) and last not in node:
            raise KeyError(last)
        node[last] = float(value)
    except (KeyError, IndexError, ValueError, TypeError) as exc:
        raise GeometryError(f'{dotted_key}: no such numeric geometry value') from exc
    return validate_geometry(data, source=geometry.source)
