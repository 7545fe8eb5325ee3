"""The only module that touches message types: ROS messages <-> plain values and arrays.

Data flows one way: JointState -> (stamp, names, positions) -> core -> HandleState -> msgs.
"""

from functools import lru_cache
import struct

import numpy as np

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped
from sensor_msgs.msg import JointState
from sinaflex_master_msgs.msg import Dexterity, HandleKinematics
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension
from visualization_msgs.msg import Marker

from sinaflex_master_kinematics.core.evaluation import HandleState
from sinaflex_master_kinematics.wire.joint_state_cdr import AFTER_STAMP, CDR_LE_HEADER, CdrFields
from sinaflex_master_kinematics.core.kinematics import quaternion_from_rotation

JACOBIAN_ROWS = 'rows [vx vy vz wx wy wz]'
JACOBIAN_COLS = 'cols [theta1 theta2 theta3 yaw pitch roll]'


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time."""
    t = Time()
    t.sec, t.nanosec = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
    return t


def make_header(stamp_ns: int, frame_id: str) -> Header:
    """std_msgs/Header (attribute by attribute: the keyword constructors are slower)."""
    h = Header()
    h.stamp = ns_to_stamp(stamp_ns)
    h.frame_id = frame_id
    return h


def joint_state_values(msg: JointState):
    """(stamp [ns], names, positions) of a JointState, without interpretation."""
    return stamp_to_ns(msg.header.stamp), list(msg.name), list(msg.position)


def make_joint_state(stamp_ns: int, names, positions, frame_id: str = '') -> JointState:
    """A JointState with names and positions (the simulator's output)."""
    msg = JointState()
    msg.header = Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame_id)
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    return msg


def pose(R, p, quat_xyzw=None) -> Pose:
    """geometry_msgs/Pose from a rotation matrix (or its quaternion, if known) and p [m]."""
    x, y, z, w = (quaternion_from_rotation(R) if quat_xyzw is None else quat_xyzw).tolist()
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in p)
    q = msg.orientation
    q.x, q.y, q.z, q.w = x, y, z, w
    return msg


def pose_stamped(header: Header, R, p, quat_xyzw=None) -> PoseStamped:
    """geometry_msgs/PoseStamped."""
    msg = PoseStamped()
    msg.header = header
    msg.pose = pose(R, p, quat_xyzw)
    return msg


def jacobian_array(jacobian) -> Float64MultiArray:
    """A 6x6 Jacobian as a row-major Float64MultiArray with labelled dimensions."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=JACOBIAN_ROWS, size=6, stride=36),
                      MultiArrayDimension(label=JACOBIAN_COLS, size=6, stride=6)]
    msg.data = np.ascontiguousarray(jacobian, dtype=float).ravel().tolist()
    return msg


def jacobian_from_array(msg: Float64MultiArray) -> np.ndarray:
    """Inverse of :func:`jacobian_array` (checks the layout)."""
    dims = msg.layout.dim
    if len(dims) != 2 or dims[0].size != 6 or dims[1].size != 6 or len(msg.data) != 36:
        raise ValueError('not a 6x6 row-major Jacobian array')
    return np.array(msg.data, dtype=float).reshape(6, 6)


def _finite_or(value, fallback):
    value = float(value)
    return value if np.isfinite(value) else fallback


def handle_kinematics(header: Header, handle: str, state: HandleState, gripper_rad: float,
                      near_singular: bool, quat_xyzw=None) -> HandleKinematics:
    """sinaflex_master_msgs/HandleKinematics from one configuration's HandleState."""
    idx = state.indices
    msg = HandleKinematics()
    msg.header = header
    msg.handle = handle
    msg.joint_positions = np.asarray(state.q, dtype=float)
    msg.gripper_position = float(gripper_rad)
    if quat_xyzw is None:
        quat_xyzw = quaternion_from_rotation(state.R_base_ee)
    msg.rcm_pose = pose(state.R_base_ee, state.p_base_rcm_m, quat_xyzw)
    msg.ee_pose = pose(state.R_base_ee, state.p_base_ee_m, quat_xyzw)
    msg.jacobian = np.ascontiguousarray(state.jacobian_rcm_base).ravel()
    msg.jacobian_point = HandleKinematics.JACOBIAN_POINT_RCM
    msg.jacobian_frame = header.frame_id
    msg.jacobian_ee = np.ascontiguousarray(state.jacobian_ee_base).ravel()
    msg.characteristic_length_m = float(idx.characteristic_length_m)
    msg.sigma_min = float(idx.sigma_min)
    msg.sigma_max = float(idx.sigma_max)
    msg.condition_number = _finite_or(idx.condition_number, float('inf'))
    msg.manipulability = float(idx.manipulability)
    msg.yoshikawa = float(idx.yoshikawa)
    msg.translational_inverse_condition = float(idx.translational_inverse_condition)
    msg.rotational_inverse_condition = float(idx.rotational_inverse_condition)
    msg.within_limits = bool(state.within_limits)
    msg.interference_free = bool(state.interference_free)
    msg.near_singular = bool(near_singular)
    return msg


def dexterity(header: Header, handle: str, state: HandleState, near_singular: bool,
              within_limits: bool) -> Dexterity:
    """sinaflex_master_msgs/Dexterity (the compact live topic)."""
    idx = state.indices
    msg = Dexterity()       # attribute by attribute: the keyword constructor is 2x slower
    msg.header = header
    msg.handle = handle
    msg.manipulability = float(idx.manipulability)
    msg.translational_inverse_condition = float(idx.translational_inverse_condition)
    msg.rotational_inverse_condition = float(idx.rotational_inverse_condition)
    msg.sigma_min = float(idx.sigma_min)
    msg.near_singular = bool(near_singular)
    msg.within_limits = bool(within_limits)
    return msg


class DexterityEncoder:
    """sinaflex_master_msgs/Dexterity of one handle and frame, serialized by hand.

    CDR, little-endian, as rosidl lays it out: the stamp, then the frame id and the handle
    name (both fixed here, so their bytes are prepared once), the four float64 (aligned to 8
    bytes) and the two bools. One struct.pack (~1 us) where building the message object and
    letting rclpy convert and serialize it costs ~15 us, 4,000 times a second at 1 kHz per
    stream. Tests check the bytes against rclpy's serialize_message; the publisher takes them
    as they are (Publisher.publish(bytes)).
    """

    def __init__(self, frame_id: str, handle: str):
        fields = CdrFields(AFTER_STAMP)
        fields.string(frame_id)
        fields.string(handle, 8)         # the float64 that follow
        self._struct = struct.Struct(f'<4siI{len(fields.data)}s4d??')
        self._middle = fields.data

    def encode(self, stamp_ns: int, manipulability: float, translational: float,
               rotational: float, sigma_min: float, near_singular: bool,
               within_limits: bool) -> bytes:
        """The serialized message (stamp [ns]; indices as in Dexterity.msg)."""
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        return self._struct.pack(CDR_LE_HEADER, sec, nanosec, self._middle,
                                 manipulability, translational, rotational, sigma_min,
                                 near_singular, within_limits)


@lru_cache(maxsize=16)
def dexterity_encoder(frame_id: str, handle: str) -> DexterityEncoder:
    """The (cached) :class:`DexterityEncoder` of a frame and handle."""
    return DexterityEncoder(frame_id, handle)


def gripper_joint_state(header: Header, handle: str, gripper_rad: float) -> JointState:
    """The gripper as a one-joint JointState (CRTK measured_js)."""
    msg = JointState(header=header)
    msg.name = [f'{handle}_gripper']
    msg.position = [float(gripper_rad)]
    return msg


def handle_markers(header: Header, handle: str, link_points_m, marker_id: int):
    """Two markers of one handle: its links as a line strip and its EE point as a sphere."""
    colour = (0.2, 0.6, 1.0) if handle == 'right' else (1.0, 0.5, 0.2)
    links = Marker(header=header, ns=f'{handle}_handle', id=marker_id, type=Marker.LINE_STRIP,
                   action=Marker.ADD)
    links.scale.x = 0.01
    links.color.r, links.color.g, links.color.b, links.color.a = (*colour, 1.0)
    links.pose.orientation.w = 1.0
    links.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in link_points_m]
    ee = Marker(header=header, ns=f'{handle}_handle', id=marker_id + 1, type=Marker.SPHERE,
                action=Marker.ADD)
    ee.scale.x = ee.scale.y = ee.scale.z = 0.025
    ee.color.r, ee.color.g, ee.color.b, ee.color.a = (*colour, 1.0)
    ee.pose.position = links.points[-1]
    ee.pose.orientation.w = 1.0
    return [links, ee]


def diagnostic_status(name: str, level: int, message: str, values: dict,
                      hardware_id: str = 'sinaflex_master_console') -> DiagnosticStatus:
    """diagnostic_msgs/DiagnosticStatus; level is one of OK/WARN/ERROR/STALE (bytes)."""
    return DiagnosticStatus(level=bytes([level]), name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=str(v))
                                    for k, v in values.items()])
