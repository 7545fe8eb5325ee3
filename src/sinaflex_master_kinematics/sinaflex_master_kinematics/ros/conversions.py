"""
ROS message objects <-> plain values, for what is not hand-serialized (wire/encoders.py).

Data flows one way: JointState -> (stamp, names, positions) -> core -> HandleState -> msgs.
"""

import numpy as np

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseStamped
from sensor_msgs.msg import JointState
from sinaflex_master_msgs.msg import Dexterity, HandleKinematics
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

from sinaflex_master_kinematics.core.evaluation import HandleState
from sinaflex_master_kinematics.core.monitor import NS_PER_S, stamp_ns
from sinaflex_master_kinematics.core.kinematics import quaternion_from_rotation


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp_ns(int(stamp.sec), int(stamp.nanosec))


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time."""
    t = Time()
    t.sec, t.nanosec = divmod(int(ns), NS_PER_S)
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
    """Make a JointState with names and positions (the simulator's output)."""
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


def _finite_or(value, fallback):
    value = float(value)
    return value if np.isfinite(value) else fallback


def handle_kinematics(header: Header, handle: str, state: HandleState, gripper_rad: float,
                      near_singular: bool) -> HandleKinematics:
    """sinaflex_master_msgs/HandleKinematics from one configuration's HandleState."""
    idx = state.indices
    msg = HandleKinematics()
    msg.header = header
    msg.handle = handle
    msg.joint_positions = np.asarray(state.q, dtype=float)
    msg.gripper_position = float(gripper_rad)
    quat_xyzw = state.pose_base_ee[3:]       # computed with the pose (core.evaluation)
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


def gripper_joint_state(header: Header, handle: str, gripper_rad: float) -> JointState:
    """Return the gripper as a one-joint JointState (CRTK measured_js)."""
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
