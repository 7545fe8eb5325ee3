"""
Hand CDR serializers of the node's fixed-layout outputs (pure: struct, numpy; no rclpy).

Little-endian plain CDR as rosidl lays the messages out. Each encoder prepares the bytes that
never change (frame id, handle name, labels, joint names, and the padding between fields)
once, so a message is one ``struct.pack`` or one copy of a float array (~1 us) where building
the message object and letting rclpy convert and serialize it costs 10-20 us; the node
publishes several per driver cycle and handle. The publishers take the bytes as they are
(``Publisher.publish(bytes)``).
Tests compare every encoder's output with rclpy's ``serialize_message`` of the same message.
"""

import struct

import numpy as np

from sinaflex_master_kinematics.core.monitor import NS_PER_S
from sinaflex_master_kinematics.wire.joint_state_cdr import AFTER_STAMP, CDR_LE_HEADER, CdrFields

# The encapsulation header and a builtin_interfaces/Time: how every stamped payload starts.
_STAMPED = struct.Struct('<4siI')
JACOBIAN_ROWS = 'rows [vx vy vz wx wy wz]'
JACOBIAN_COLS = 'cols [theta1 theta2 theta3 yaw pitch roll]'


def _header_fields(frame_id: str, align_next: int) -> CdrFields:
    fields = CdrFields(AFTER_STAMP)
    fields.string(frame_id, align_next)
    return fields


def _stamped_floats(stamp_ns: int, middle: bytes, values, count: int, what: str) -> bytes:
    """Return header, stamp, the prepared ``middle`` and ``count`` float64 of a message."""
    # A float64 array (the core's pose_base_ee) is copied once, without Python floats.
    raw = np.asarray(values, dtype='<f8').tobytes()
    if len(raw) != 8 * count:
        raise ValueError(f'a {what} has {count} values, got {len(raw) // 8}')
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    return b''.join((_STAMPED.pack(CDR_LE_HEADER, sec, nanosec), middle, raw))


class PoseStampedEncoder:
    """geometry_msgs/PoseStamped of one frame: (stamp, position [m], quaternion xyzw)."""

    def __init__(self, frame_id: str):
        self._middle = _header_fields(frame_id, 8).data

    def encode(self, stamp_ns: int, pose) -> bytes:
        """Return the serialized message of 7 floats: position [m], quaternion xyzw."""
        return _stamped_floats(stamp_ns, self._middle, pose, 7, 'pose')


class TwistStampedEncoder:
    """geometry_msgs/TwistStamped of one frame: (stamp, twist [vx vy vz wx wy wz])."""

    def __init__(self, frame_id: str):
        self._middle = _header_fields(frame_id, 8).data

    def encode(self, stamp_ns: int, twist) -> bytes:
        """Return the serialized message of 6 floats: linear [m/s], then angular [rad/s]."""
        return _stamped_floats(stamp_ns, self._middle, twist, 6, 'twist')


class JacobianEncoder:
    """
    A 6x6 Jacobian as std_msgs/Float64MultiArray, row-major, with labelled dimensions.

    dim[0]: rows [vx vy vz wx wy wz], size 6, stride 36; dim[1]: the six joints, size 6,
    stride 6; data_offset 0; data: 36 float64.
    """

    def __init__(self, rows_label: str = JACOBIAN_ROWS, cols_label: str = JACOBIAN_COLS):
        fields = CdrFields(4)
        fields.count(2)
        for label, size, stride in ((rows_label, 6, 36), (cols_label, 6, 6)):
            fields.string(label)
            fields.count(size)
            fields.count(stride)
        fields.count(0)                  # data_offset
        fields.count(36, 8)
        self._prefix = CDR_LE_HEADER + fields.data

    def encode(self, jacobian) -> bytes:
        """Return the serialized message of a 6x6 Jacobian (or its 36 entries, row-major)."""
        values = np.asarray(jacobian, dtype='<f8').tobytes()     # row-major, one copy
        if len(values) != 288:
            raise ValueError(f'a Jacobian has 36 entries, got {len(values) // 8}')
        return self._prefix + values


class JointStateEncoder:
    """
    sensor_msgs/JointState of fixed joint names and frame id.

    Positions always; velocities and efforts when given (one per name) or empty. One
    prepared layout per combination.
    """

    def __init__(self, names, frame_id: str = ''):
        self.names = tuple(names)
        self._layouts = {}
        n = len(self.names)
        fields = _header_fields(frame_id, 4)
        fields.count(n)
        for name in self.names:
            fields.string(name)
        self._head, self._offset = fields.data, fields.offset

    def _layout(self, with_velocity: bool, with_effort: bool):
        n = len(self.names)
        fmt, o = [], self._offset
        for present in (True, with_velocity, with_effort):
            k = n if present else 0
            pad = (-(o - 4)) % 4
            fmt.append(f'{pad}xI')
            o += pad + 4
            if k:
                pad = (-(o - 4)) % 8
                fmt.append(f'{pad}x{k}d')
                o += pad + 8 * k
        s = struct.Struct(f'<4siI{len(self._head)}s' + ''.join(fmt))
        self._layouts[(with_velocity, with_effort)] = s
        return s

    def encode(self, stamp_ns: int, positions, velocities=(), efforts=()) -> bytes:
        """Return the serialized message (values in the order of ``names``)."""
        n = len(self.names)
        if len(positions) != n or len(velocities) not in (0, n) or len(efforts) not in (0, n):
            raise ValueError(f'{len(positions)} positions, {len(velocities)} velocities, '
                             f'{len(efforts)} efforts for {n} names')
        key = (bool(velocities), bool(efforts))
        s = self._layouts.get(key) or self._layout(*key)
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        return s.pack(CDR_LE_HEADER, sec, nanosec, self._head, n, *positions,
                      len(velocities), *velocities, len(efforts), *efforts)


class DexterityEncoder:
    """
    sinaflex_master_msgs/Dexterity of one handle and frame.

    The stamp, the frame id and the handle name (both fixed, prepared once), the four
    float64 (aligned to 8 bytes) and the two bools.
    """

    def __init__(self, frame_id: str, handle: str):
        fields = _header_fields(frame_id, 4)
        fields.string(handle, 8)
        self._struct = struct.Struct(f'<4siI{len(fields.data)}s4d??')
        self._middle = fields.data

    def encode(self, stamp_ns: int, manipulability: float, translational: float,
               rotational: float, sigma_min: float, near_singular: bool,
               within_limits: bool) -> bytes:
        """Return the serialized message (stamp [ns]; indices as in Dexterity.msg)."""
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        return self._struct.pack(CDR_LE_HEADER, sec, nanosec, self._middle,
                                 manipulability, translational, rotational, sigma_min,
                                 near_singular, within_limits)
