"""
URDF of the Sinaflex master console, generated from the same geometry as the kinematics.

Pure Python (no rclpy): the node publishes the text on ``robot_description`` and the joint
values of :func:`urdf_joint_positions` on ``joint_states``; ``sinaflex-kinematics urdf`` writes
the text to a file.

The URDF (docs/viewers.md draws the mapping) has one base link ``console_base`` (the
kinematics' base frame: z up, y towards the surgeon) and, per handle H, a serial chain whose
links and joints are all prefixed ``H_``. Lengths are in metres, angles in radians.

=====================  ==========  ==========================  ============================
URDF joint             type        value for q = [t1 t2 t3     parent -> child link
                                   yaw pitch roll]
=====================  ==========  ==========================  ============================
``H_theta1``           revolute    t1                          console_base -> H_turntable
``H_theta2``           revolute    t2                          H_turntable -> H_upper_arm
``H_parallelogram``    revolute,   -t2 (mimics H_theta2,       H_upper_arm -> H_elbow
                       mimic       multiplier -1)
``H_theta3``           revolute    t3                          H_elbow -> H_forearm
``H_yaw``              revolute    yaw                         H_gimbal_base -> H_yaw_ring
``H_pitch``            revolute    pitch                       H_yaw_ring -> H_pitch_ring
``H_roll``             revolute    roll                        H_pitch_ring -> H_rcm
=====================  ==========  ==========================  ============================

Fixed joints: ``H_ee1_fixed`` (H_forearm -> H_ee1, the gimbal mount L2 along the last link),
``H_gimbal_base_fixed`` (H_ee1 -> H_gimbal_base: the RCM, ``rcm_offset_m`` further, rotated by
``ee1_R_0g``) and ``H_ee_fixed`` (H_rcm -> H_ee, ``r_ee_m`` along the handle axis z).

Why a mimic joint: the parallelogram keeps the last link's orientation independent of theta2
(eq 1 has no theta2), i.e. the elbow turns by ``theta3 - theta2`` relative to the upper arm.
URDF cannot express one joint following two, so the elbow is two coincident joints: the mimic
``H_parallelogram`` (-theta2) undoes the upper arm's tilt, then ``H_theta3`` applies the last
link's absolute angle. The frames ``H_rcm`` (at the RCM, axes of ``R_base_ee``) and ``H_ee``
(at the EE point, same axes) equal the core's poses for every configuration.

A mirrored handle is the image of the right-handed chain through the base y-z plane
(``S = diag(-1, 1, 1)``). URDF has no reflections, so every joint of it is mirrored instead:
origin ``p -> S p``, origin rotation ``R -> S R S``, axis ``a -> -S a`` (an axial vector); since
``S Rot(a, q) S = Rot(-S a, q)``, the product along the chain is ``S T S`` for the same joint
values, as in the core.

The gripper moves no frame of the model and is not a URDF joint. Effort and velocity limits are
not part of the geometry; they are written as 0 (unknown), the position limits are the
geometry's.
"""

import math
from typing import Dict, Iterable, List, NamedTuple, Optional, Sequence, Tuple
import xml.etree.ElementTree as ET

from sinaflex_master_kinematics.core.geometry import ConsoleGeometry, HANDLE_NAMES

BASE_LINK = 'console_base'
ROBOT_NAME = 'sinaflex_master_console'

# Movable URDF joints of one handle (suffixes after 'H_'), in chain order, and how each follows
# the six kinematic joints: (index into q, multiplier). The mimic joint's row says whom it
# mimics; every URDF value is ``multiplier * q[index]``.
MOVABLE_JOINTS = (('theta1', 0, 1.0), ('theta2', 1, 1.0), ('parallelogram', 1, -1.0),
                  ('theta3', 2, 1.0), ('yaw', 3, 1.0), ('pitch', 4, 1.0), ('roll', 5, 1.0))
MIMIC_JOINTS = {'parallelogram': 'theta2'}

# Drawing sizes [m] for the viewers only (the geometry has no link cross-sections).
_LINK_RADIUS_M = 0.008
_JOINT_RADIUS_M = 0.014

# (x, y, z) -> (z, x, y): the gimbal's roll axis is the pitch frame's y axis (core.kinematics).
_M_GIMBAL = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
_ROT_X_90 = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))  # cylinder z -> link y


class _Joint(NamedTuple):
    """One URDF joint of the right-handed chain (suffix names, before prefix and mirror)."""

    name: str
    kind: str                 # 'revolute' or 'fixed'
    parent: str
    child: str
    xyz: Tuple[float, float, float]
    rotation: Tuple[Tuple[float, float, float], ...]
    axis: Optional[Tuple[float, float, float]] = None
    limits: Optional[Tuple[float, float]] = None
    mimic: Optional[Tuple[str, float]] = None   # (mimicked joint suffix, multiplier)


class _Visual(NamedTuple):
    """A drawing of one link: a cylinder (length > 0) along the axis given, or a sphere."""

    link: str
    xyz: Tuple[float, float, float]
    rotation: Tuple[Tuple[float, float, float], ...]
    length_m: float
    radius_m: float
    material: str


def _chain(geometry: ConsoleGeometry) -> List[_Joint]:
    """Return the right-handed chain of one handle (docs/kinematics.md: frames and signs)."""
    lim = geometry.joint_limits_rad
    l1, l2 = geometry.upper_arm_length_m, geometry.forearm_length_m
    lo2, hi2 = lim['theta2']
    minus_x, plus_x, plus_z = (-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    return [
        _Joint('theta1', 'revolute', None, 'turntable', tuple(geometry.shoulder_offset_m),
               _IDENTITY, plus_z, lim['theta1']),
        # Upper arm: Rx(-theta2) tips its +z towards +y1.
        _Joint('theta2', 'revolute', 'turntable', 'upper_arm', (0.0, 0.0, 0.0), _IDENTITY,
               minus_x, lim['theta2']),
        # Rx(+theta2) at the elbow: the forearm frame is parallel to the turntable again.
        _Joint('parallelogram', 'revolute', 'upper_arm', 'elbow', (0.0, 0.0, l1), _IDENTITY,
               minus_x, (-hi2, -lo2), ('theta2', -1.0)),
        # eq (1): R_base_ee1 = Rz(theta1) Rx(-theta3); the last link points along +y.
        _Joint('theta3', 'revolute', 'elbow', 'forearm', (0.0, 0.0, 0.0), _IDENTITY, minus_x,
               lim['theta3']),
        _Joint('ee1_fixed', 'fixed', 'forearm', 'ee1', (0.0, l2, 0.0), _IDENTITY),
        # The gimbal axes meet at the RCM, rcm_offset_m beyond ee1 on the last link's line.
        _Joint('gimbal_base_fixed', 'fixed', 'ee1', 'gimbal_base',
               (0.0, geometry.rcm_offset_m, 0.0), tuple(map(tuple, geometry.ee1_R_0g))),
        # Corrected eq (2): R_0g_ee = Rz(yaw) Rx(pitch) M Rz(roll).
        _Joint('yaw', 'revolute', 'gimbal_base', 'yaw_ring', (0.0, 0.0, 0.0), _IDENTITY,
               plus_z, lim['yaw']),
        _Joint('pitch', 'revolute', 'yaw_ring', 'pitch_ring', (0.0, 0.0, 0.0), _IDENTITY,
               plus_x, lim['pitch']),
        _Joint('roll', 'revolute', 'pitch_ring', 'rcm', (0.0, 0.0, 0.0), _M_GIMBAL, plus_z,
               lim['roll']),
        # eq (5): the EE point is r_ee along the handle axis.
        _Joint('ee_fixed', 'fixed', 'rcm', 'ee', (0.0, 0.0, geometry.r_ee_m), _IDENTITY),
    ]


def _visuals(geometry: ConsoleGeometry) -> List[_Visual]:
    l1, l2 = geometry.upper_arm_length_m, geometry.forearm_length_m
    d, r_ee = geometry.rcm_offset_m, geometry.r_ee_m
    return [
        _Visual('turntable', (0.0, 0.0, 0.0), _IDENTITY, 0.0, _JOINT_RADIUS_M, 'joint'),
        _Visual('upper_arm', (0.0, 0.0, l1 / 2.0), _IDENTITY, l1, _LINK_RADIUS_M, 'link'),
        _Visual('elbow', (0.0, 0.0, 0.0), _IDENTITY, 0.0, _JOINT_RADIUS_M, 'joint'),
        _Visual('forearm', (0.0, l2 / 2.0, 0.0), _ROT_X_90, l2, _LINK_RADIUS_M, 'link'),
        # The extension of the last link from the gimbal mount to the RCM.
        _Visual('ee1', (0.0, d / 2.0, 0.0), _ROT_X_90, abs(d), _LINK_RADIUS_M / 2.0, 'link'),
        _Visual('rcm', (0.0, 0.0, 0.0), _IDENTITY, 0.0, _JOINT_RADIUS_M, 'joint'),
        _Visual('rcm', (0.0, 0.0, r_ee / 2.0), _IDENTITY, r_ee, _LINK_RADIUS_M, 'handle'),
        _Visual('ee', (0.0, 0.0, 0.0), _IDENTITY, 0.0, _JOINT_RADIUS_M * 0.7, 'ee'),
    ]


_MATERIALS = {'link': '0.55 0.58 0.62 1', 'joint': '0.15 0.35 0.75 1',
              'handle': '0.85 0.55 0.15 1', 'ee': '0.85 0.15 0.15 1'}


def _mirror_vector(v):
    return (-v[0], v[1], v[2])


def _mirror_rotation(r):
    # S R S for S = diag(-1, 1, 1): entries (i, j) change sign where exactly one of i, j is 0.
    return tuple(tuple(r[i][j] * (-1.0 if (i == 0) != (j == 0) else 1.0) for j in range(3))
                 for i in range(3))


def _mirror_axis(a):
    # Axial vector: -S a.
    return (a[0], -a[1], -a[2])


def rpy_from_rotation(r) -> Tuple[float, float, float]:
    """
    Return URDF's (roll, pitch, yaw) [rad] of a rotation: ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Yaw is read first and taken out (``Rz(-yaw) R = Ry(pitch) Rx(roll)``), so the result is
    exact to rounding also at pitch = +-pi/2, where yaw and roll share one angle.
    """
    yaw = math.atan2(r[1][0], r[0][0])
    c, s = math.cos(yaw), math.sin(yaw)
    pitch = math.atan2(-r[2][0], c * r[0][0] + s * r[1][0])
    roll = math.atan2(s * r[0][2] - c * r[1][2], c * r[1][1] - s * r[0][1])
    return roll, pitch, yaw


def _fmt(values: Iterable[float]) -> str:
    # repr: the shortest text that reads back as the same double.
    return ' '.join(repr(float(v) + 0.0) for v in values)


def _origin(parent: ET.Element, xyz, rotation):
    ET.SubElement(parent, 'origin', xyz=_fmt(xyz), rpy=_fmt(rpy_from_rotation(rotation)))


def urdf_joint_names(handle: str) -> Tuple[str, ...]:
    """Every movable URDF joint of ``handle`` (mimic ones included), in chain order."""
    _check_handle_name(handle)
    return _names(handle)


_NAME_CACHE: Dict[str, Tuple[str, ...]] = {}


def _names(handle):
    names = _NAME_CACHE.get(handle)
    if names is None:
        names = tuple(f'{handle}_{suffix}' for suffix, _, _ in MOVABLE_JOINTS)
        _NAME_CACHE[handle] = names
    return names


def _check_handle_name(handle):
    if handle not in HANDLE_NAMES:
        raise ValueError(f'unknown handle {handle!r} (expected one of {", ".join(HANDLE_NAMES)})')


def console_urdf(geometry: ConsoleGeometry, handles: Sequence[str] = ('left', 'right')) -> str:
    """
    Return the URDF text of the console for ``handles`` (default both), from ``geometry``.

    Base link ``console_base`` (the kinematics' base frame); per handle H the links and joints
    are prefixed ``H_``; the frames ``H_rcm`` (at the RCM) and ``H_ee`` (at the EE point) have
    the axes of the core's ``R_base_ee``. Lengths in metres, angles in radians. The module
    docstring lists every joint and its value for the six kinematic joints; a mirrored handle
    (``mirrored: true``) is generated as the mirror image through the base y-z plane.
    Raises ValueError for a handle the geometry does not define or one listed twice.
    """
    handles = tuple(handles)
    if not handles:
        raise ValueError('handles: expected at least one handle')
    if len(set(handles)) != len(handles):
        raise ValueError(f'handles: {", ".join(handles)} lists a handle twice')
    for h in handles:
        if h not in geometry.mirrored:
            raise ValueError(f'unknown handle {h!r} (geometry defines: '
                             f'{", ".join(geometry.handles)})')
    robot = ET.Element('robot', name=ROBOT_NAME)
    robot.append(ET.Comment(
        ' Generated by sinaflex_master_kinematics.core.urdf from the kinematics geometry'
        f' (sha256 {geometry.sha256()[:16]}); lengths [m], angles [rad]. '))
    for name, rgba in _MATERIALS.items():
        mat = ET.SubElement(robot, 'material', name=f'sinaflex_{name}')
        ET.SubElement(mat, 'color', rgba=rgba)
    ET.SubElement(robot, 'link', name=BASE_LINK)
    chain, visuals = _chain(geometry), _visuals(geometry)
    for h in handles:
        mirrored = geometry.mirrored[h]
        links = {}
        for joint in chain:
            links[joint.child] = ET.SubElement(robot, 'link', name=f'{h}_{joint.child}')
        for vis in visuals:
            _add_visual(links[vis.link], vis, mirrored)
        for joint in chain:
            _add_joint(robot, h, joint, mirrored)
    ET.indent(robot, space='  ')
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding='unicode') + '\n'


def _add_visual(link: ET.Element, vis: _Visual, mirrored: bool):
    xyz, rot = vis.xyz, vis.rotation
    if mirrored:
        xyz, rot = _mirror_vector(xyz), _mirror_rotation(rot)
    if vis.length_m == 0.0 and vis.material != 'joint' and vis.material != 'ee':
        return  # a zero-length link (rcm_offset_m = 0): nothing to draw
    visual = ET.SubElement(link, 'visual')
    _origin(visual, xyz, rot)
    shape = ET.SubElement(visual, 'geometry')
    if vis.length_m > 0.0:
        ET.SubElement(shape, 'cylinder', radius=_fmt([vis.radius_m]), length=_fmt([vis.length_m]))
    else:
        ET.SubElement(shape, 'sphere', radius=_fmt([vis.radius_m]))
    ET.SubElement(visual, 'material', name=f'sinaflex_{vis.material}')


def _add_joint(robot: ET.Element, h: str, joint: _Joint, mirrored: bool):
    xyz, rot, axis = joint.xyz, joint.rotation, joint.axis
    if mirrored:
        xyz, rot = _mirror_vector(xyz), _mirror_rotation(rot)
        axis = None if axis is None else _mirror_axis(axis)
    el = ET.SubElement(robot, 'joint', name=f'{h}_{joint.name}', type=joint.kind)
    ET.SubElement(el, 'parent', link=BASE_LINK if joint.parent is None
                  else f'{h}_{joint.parent}')
    ET.SubElement(el, 'child', link=f'{h}_{joint.child}')
    _origin(el, xyz, rot)
    if joint.kind == 'fixed':
        return
    ET.SubElement(el, 'axis', xyz=_fmt(axis))
    lo, hi = joint.limits
    ET.SubElement(el, 'limit', lower=_fmt([lo]), upper=_fmt([hi]), effort='0', velocity='0')
    if joint.mimic is not None:
        ET.SubElement(el, 'mimic', joint=f'{h}_{joint.mimic[0]}',
                      multiplier=_fmt([joint.mimic[1]]), offset='0.0')


def urdf_joint_positions(model, q) -> Dict[str, float]:
    """
    Map every movable URDF joint of ``model``'s handle to its value [rad] for q.

    ``model`` is the handle's HandleModel (only its ``name`` is used); ``q`` the six
    kinematic joints [theta1 theta2 theta3 yaw pitch roll] [rad]. The mimic joint
    ``H_parallelogram`` is included (its value is -theta2), so the map can be published as
    ``joint_states`` as it is (robot_state_publisher recomputes mimic joints anyway).
    Raises ValueError unless q is six finite numbers.
    """
    try:
        values = [float(v) for v in q]
    except (TypeError, ValueError):
        raise ValueError('joint positions: expected 6 numbers [theta1 theta2 theta3 yaw '
                         'pitch roll] [rad]') from None
    if len(values) != 6:
        raise ValueError(f'joint positions: expected 6 values [theta1 theta2 theta3 yaw pitch '
                         f'roll] [rad], got {len(values)}')
    if not all(map(math.isfinite, values)):
        raise ValueError('joint positions: non-finite value')
    handle = model.name
    names = _NAME_CACHE.get(handle)
    if names is None:
        _check_handle_name(handle)
        names = _names(handle)
    t1, t2, t3, yaw, pitch, roll = values
    return dict(zip(names, (t1, t2, -t2, t3, yaw, pitch, roll)))


__all__ = ['BASE_LINK', 'ROBOT_NAME', 'MOVABLE_JOINTS', 'MIMIC_JOINTS', 'console_urdf',
           'urdf_joint_names', 'urdf_joint_positions', 'rpy_from_rotation']
