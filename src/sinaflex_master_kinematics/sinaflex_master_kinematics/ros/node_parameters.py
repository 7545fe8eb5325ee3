"""
The kinematics node's parameters, in one table.

The table drives declaration, reading, validation and ``config/kinematics_node.yaml``
(``parameters_yaml()`` writes it; a test checks the file).

Every parameter has a name, a default (which fixes its type), a description, and a range
(numbers: (low, high)) or a tuple of choices (strings). Per handle H there are also
``H.joint_names.<joint>`` (string): the name the driver uses for each model joint.
Errors (wrong type, out of range, a bad choice, inconsistent values) raise
``ParameterError`` with one line naming the parameter.
"""

import textwrap
from typing import NamedTuple, Optional, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import InvalidTopicNameException, ParameterException
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.validate_topic_name import validate_topic_name

from sinaflex_master_kinematics.core.geometry import ALL_JOINTS, ENCODER_JOINTS, MOTOR_JOINTS
from sinaflex_master_kinematics.core.monitor import SINGULARITY_INDICES
from sinaflex_master_kinematics.core.pairing import POLICIES


class ParameterError(Exception):
    """A parameter value the node cannot start (or continue) with."""


class Param(NamedTuple):
    """One row of the table."""

    name: str
    default: object
    description: str
    range: Optional[tuple] = None    # (low, high) for numbers; the choices for strings
    dynamic: bool = False            # may change while the node runs


PARAMETERS: Tuple[Param, ...] = (
    Param('geometry_file', '', 'geometry YAML; empty = the installed config/geometry.yaml'),
    Param('handles', ['left', 'right'], 'handles to serve (names defined in the geometry)'),
    Param('topic_prefix_format', '{handle}', 'namespace of a handle\'s topics ({handle} is '
          'replaced by its name)'),
    Param('input_topics', 'separate', 'separate: H/motor/joint_states and '
          'H/encoder/joint_states; joint_states: one joint_states topic with every joint of '
          'every handle (ros2_control\'s joint_state_broadcaster)', ('separate', 'joint_states')),
    Param('base_frame', 'console_base', 'frame_id of every output (the base frame)'),
    Param('pairing_policy', 'cycle', 'cycle: one output per driver cycle; on_any new sample; '
          'on_motor; on_encoder; timer: at timer_rate_hz', POLICIES),
    Param('pairing_timeout_s', 0.005, 'cycle policy: a sample whose partner has not come '
          'within this time is paired with the other stream\'s latest [s]', (0.0005, 1.0)),
    Param('timer_rate_hz', 1000.0, 'output rate of the timer policy [Hz]', (1.0, 5000.0)),
    Param('max_skew_s', 0.02, 'largest motor/encoder stamp difference that is paired [s]',
          (0.0, 1.0), True),
    Param('stamp_reset_s', 1.0, 'a stamp this far behind its stream\'s last one is a driver '
          'restart: pairing restarts instead of rejecting every later sample [s]',
          (0.001, 3600.0), True),
    Param('input_qos', 'sensor_data', 'input QoS: sensor_data (best effort) or reliable',
          ('sensor_data', 'reliable')),
    # 100: 0.1 s of a 1 kHz stream, so a node held off for ~10 ms by a busy host (a
    # recorder, a compiler) does not drop inputs (docs/performance.md, node_bench --depth).
    Param('input_depth', 100, 'input queue depth', (1, 1000)),
    # 1000: a second of a 1 kHz output kept for a reliable reader that falls behind (a
    # recorder whose process stalls 150 ms lost ~50 cycles a topic with 100, none with
    # 1000: bench/recorder_stall_bench.py). The package's Fast DDS profile's 50-ms heartbeat
    # keeps the writer's lists of unacknowledged samples short at this depth.
    Param('output_depth', 1000, 'output queue depth (reliable, keep last)', (1, 10000)),
    Param('input_deadline_s', 0.1, 'a stream silent for longer marks its handle stale [s]',
          (0.005, 60.0), True),
    Param('singularity_index', 'translational', 'index watched for near_singular: '
          'manipulability (full J), translational or rotational', tuple(SINGULARITY_INDICES)),
    Param('singularity_enter_threshold', 0.10, 'near-singular when the index drops below',
          (0.0, 1.0), True),
    Param('singularity_leave_threshold', 0.15, 'no longer near-singular above (> enter)',
          (0.0, 1.0), True),
    Param('characteristic_length_m', 1.0, 'linear rows divided by this length for the '
          'full-J index [m]', (1e-6, 100.0)),
    Param('diagnostics_rate_hz', 1.0, '/diagnostics rate [Hz]; health is judged over each '
          'period', (0.1, 100.0)),
    Param('markers_rate_hz', 10.0, 'handles/markers rate [Hz]; 0 = off', (0.0, 100.0)),
    Param('joint_states_rate_hz', 50.0, 'joint_states (URDF joint names, for '
          'robot_state_publisher) rate [Hz]; 0 = off', (0.0, 1000.0)),
    Param('log_throttle_s', 2.0, 'minimum period of repeated warnings [s]', (0.0, 3600.0),
          True),
    Param('executor', 'events', 'events (rclpy EventsExecutor) or single '
          '(SingleThreadedExecutor)', ('events', 'single')),
    Param('realtime_priority', 0, 'SCHED_FIFO priority of the node\'s process; 0 = the normal '
          'scheduler', (0, 99)),
)
BY_NAME = {p.name: p for p in PARAMETERS}


def joint_name_parameter(handle: str, joint: str) -> str:
    """Return the name of the parameter holding a handle's driver name of a model joint."""
    return f'{handle}.joint_names.{joint}'


def _descriptor(p: Param) -> ParameterDescriptor:
    d = ParameterDescriptor(description=p.description, read_only=not p.dynamic)
    if isinstance(p.default, list):
        d.type = ParameterType.PARAMETER_STRING_ARRAY
    if p.range and isinstance(p.default, float):
        d.floating_point_range = [FloatingPointRange(from_value=float(p.range[0]),
                                                     to_value=float(p.range[1]), step=0.0)]
    elif p.range and isinstance(p.default, int):
        d.integer_range = [IntegerRange(from_value=p.range[0], to_value=p.range[1], step=1)]
    return d


def declare_and_read(node) -> dict:
    """
    Declare the table's parameters and the handles' joint names; return the checked values.

    ``values['joint_names'][H]`` maps each model joint to the driver's name.
    """
    values = {}
    for p in PARAMETERS:
        values[p.name] = _declare(node, p.name, p.default, _descriptor(p))
    check(values)
    values['joint_names'] = {
        h: {j: _declare(node, joint_name_parameter(h, j), j, ParameterDescriptor(
            description=f'the driver\'s name of {h}\'s {j} joint', read_only=True))
            for j in ALL_JOINTS} for h in values['handles']}
    check_joint_names(values)
    return values


def _declare(node, name, default, descriptor):
    try:
        return node.declare_parameter(name, default, descriptor).value
    except ParameterException as exc:
        raise ParameterError(f'parameter {name}: {_first_line(exc)}') from None


def _first_line(exc) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]


def check(values: dict):
    """Raise ParameterError unless the values are consistent (ranges are rclpy's to check)."""
    for p in PARAMETERS:
        v = values[p.name]
        if isinstance(p.default, str) and p.range and v not in p.range:
            raise ParameterError(f'parameter {p.name}: {v!r} is not one of '
                                 f'{", ".join(p.range)}')
    handles = values['handles']
    if not handles or any(not h for h in handles):
        raise ParameterError('parameter handles: needs at least one non-empty handle name')
    if len(set(handles)) != len(handles):
        raise ParameterError(f'parameter handles: {handles} names a handle twice')
    if not values['base_frame'].strip():
        raise ParameterError('parameter base_frame: must not be empty')
    fmt = values['topic_prefix_format']
    try:
        prefixes = [fmt.format(handle=h) for h in handles]
        for prefix in prefixes:
            validate_topic_name(f'{prefix}/measured_cp')
    except (KeyError, IndexError, ValueError, InvalidTopicNameException) as exc:
        raise ParameterError(f'parameter topic_prefix_format: {fmt!r} does not give valid '
                             f'topic names ({_first_line(exc)})') from None
    if len(set(prefixes)) != len(prefixes):
        raise ParameterError(f'parameter topic_prefix_format: {fmt!r} gives the same '
                             f'topics to several handles (use {{handle}})')
    if not values['singularity_leave_threshold'] > values['singularity_enter_threshold']:
        raise ParameterError('parameter singularity_leave_threshold: must be greater than '
                             'singularity_enter_threshold')


def check_joint_names(values: dict):
    """Raise ParameterError if two joints that arrive on one topic share a driver name."""
    groups = []
    for h, names in values['joint_names'].items():
        for joints in (MOTOR_JOINTS, ENCODER_JOINTS):
            groups.append([(h, j, names[j]) for j in joints])
    if values['input_topics'] == 'joint_states':
        groups = [[x for g in groups for x in g]]      # everything on one topic
    for group in groups:
        seen = {}
        for h, j, wire in group:
            if not wire:
                raise ParameterError(f'parameter {joint_name_parameter(h, j)}: empty')
            if wire in seen:
                raise ParameterError(f'parameter {joint_name_parameter(h, j)}: {wire!r} is '
                                     f'also the name of {seen[wire]} on the same topic')
            seen[wire] = joint_name_parameter(h, j)


def on_set(values: dict, params) -> Tuple[SetParametersResult, dict]:
    """Return (result, new values) of a parameter change while running."""
    new = dict(values)
    for prm in params:
        new[prm.name] = prm.value
    try:
        check(new)
    except ParameterError as exc:
        return SetParametersResult(successful=False, reason=str(exc)), values
    return SetParametersResult(successful=True), new


def parameters_yaml(node_name: str = 'sinaflex_kinematics',
                    handles=('left', 'right')) -> str:
    """Return the text of config/kinematics_node.yaml: every default, described."""
    def scalar(v):
        if isinstance(v, list):
            return '[' + ', '.join(v) + ']'
        if isinstance(v, str):
            return '""' if v == '' else f'"{v}"' if '{' in v else v
        return repr(v)
    lines = ['# Default parameters of kinematics_node, generated from its parameter table',
             '# (sinaflex_master_kinematics.ros.node_parameters.parameters_yaml; a test checks',
             '# this file). Use: --ros-args --params-file FILE, or the launch file.',
             f'{node_name}:', '  ros__parameters:']
    for p in PARAMETERS:
        extra = ''
        if p.range:
            extra = f' ({" | ".join(p.range)})' if isinstance(p.default, str) else \
                f' (range {p.range[0]} .. {p.range[1]})'
        lines.extend(textwrap.wrap(p.description + extra, 95, initial_indent='    # ',
                                   subsequent_indent='    #   '))
        lines.append(f'    {p.name}: {scalar(p.default)}')
    for h in handles:
        lines.append(f'    {h}:')
        lines.append('      joint_names:       # the driver\'s name of each model joint')
        lines.extend(f'        {j}: {j}' for j in ALL_JOINTS)
    return '\n'.join(lines) + '\n'


def input_qos(p: dict) -> QoSProfile:
    """Return the QoS of the driver inputs (sensor data, i.e. best effort, by default)."""
    # A late joint sample is worth less than the next one. No deadline QoS: a finite
    # requested deadline is incompatible with a driver offering the default (infinite) one;
    # the node measures the silence itself (input_deadline_s).
    qos = QoSProfile(depth=p['input_depth'], history=HistoryPolicy.KEEP_LAST)
    qos.reliability = ReliabilityPolicy.RELIABLE if p['input_qos'] == 'reliable' else \
        qos_profile_sensor_data.reliability
    return qos


def output_qos(p: dict) -> QoSProfile:
    """Return the QoS of the per-cycle outputs: reliable, keep last output_depth, volatile."""
    return QoSProfile(depth=p['output_depth'], reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
