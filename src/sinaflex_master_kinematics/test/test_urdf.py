"""
The console URDF against an independent party: Pinocchio loads it and computes the poses.

Pinocchio 4 reads the URDF's mimic tags when ``mimic=True`` (a mimic joint then has no
configuration of its own and its motion is folded into the joint it follows); with
``mimic=False`` every mimic joint is an independent joint. Both are checked: in the second case
the URDF joint values come from the mimic tags as parsed here, and the Jacobian is chained to
the six kinematic joints through them.
"""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from sinaflex_master_kinematics.core.geometry import KINEMATIC_JOINTS, validate_geometry
from sinaflex_master_kinematics.core.jacobian import (jacobian_ee_base, jacobian_in_ee_frame,
                                                      jacobian_rcm_base)
from sinaflex_master_kinematics.core.kinematics import HandleModel, forward_kinematics
from sinaflex_master_kinematics.core.urdf import (console_urdf, rpy_from_rotation,
                                                  urdf_joint_names, urdf_joint_positions)

pin = pytest.importorskip('pinocchio')

N_CONFIGURATIONS = 10_000
TOL = 1e-9


def _random_within_limits(geometry, rng, n):
    lower, upper = geometry.limits_array(KINEMATIC_JOINTS)
    return rng.uniform(lower, upper, size=(n, 6))


def _movable_from_text(text, handle):
    """{URDF joint: (kinematic joint index, multiplier)} read from the URDF's own tags."""
    root = ET.fromstring(text)
    joints = {j.get('name'): j for j in root.findall('joint') if j.get('type') != 'fixed'}
    out = {}
    for name, j in joints.items():
        if not name.startswith(handle + '_'):
            continue
        mimic = j.find('mimic')
        if mimic is None:
            out[name] = (KINEMATIC_JOINTS.index(name[len(handle) + 1:]), 1.0)
        else:
            assert float(mimic.get('offset', '0')) == 0.0
            index, mult = out[mimic.get('joint')]
            out[name] = (index, mult * float(mimic.get('multiplier', '1')))
    return out


def _check_against_pinocchio(geometry, handles, q_by_handle, mimic):
    text = console_urdf(geometry, handles)
    pmodel = pin.buildModelFromXML(text, mimic=mimic)
    pdata = pmodel.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    independent = {}
    for jid in range(1, pmodel.njoints):
        joint = pmodel.joints[jid]
        if joint.nq:
            assert joint.nq == 1 and joint.nv == 1
            independent[pmodel.names[jid]] = (joint.idx_q, joint.idx_v)
    n_expected = sum(len(urdf_joint_names(h)) for h in handles)
    assert len(independent) == (6 * len(handles) if mimic else n_expected)
    worst = {}
    for h in handles:
        model = HandleModel.from_geometry(geometry, h)
        coupling = _movable_from_text(text, h)
        # C: d q_pinocchio / d q_six, from the URDF's tags (not from the core's table).
        chain = np.zeros((pmodel.nv, 6))
        for name, (idx_q, idx_v) in independent.items():
            if name in coupling:
                chain[idx_v, coupling[name][0]] = coupling[name][1]
        q6 = q_by_handle[h]
        fk = forward_kinematics(model, q6)
        j_rcm, j_ee = jacobian_rcm_base(model, q6), jacobian_ee_base(model, q6)
        j_ee_body = jacobian_in_ee_frame(j_ee, fk.R_base_ee)
        f_rcm, f_ee = pmodel.getFrameId(f'{h}_rcm'), pmodel.getFrameId(f'{h}_ee')
        # q of Pinocchio's model, all rows at once: the URDF values from the mimic tags.
        to_q = np.zeros((6, pmodel.nq))
        for name, (idx_q, _) in independent.items():
            if name in coupling:
                to_q[coupling[name][0], idx_q] = coupling[name][1]
        configs = pin.neutral(pmodel) + q6 @ to_q
        n = q6.shape[0]
        got = {'R': np.empty((n, 3, 3)), 'R_ee': np.empty((n, 3, 3)), 'p_rcm': np.empty((n, 3)),
               'p_ee': np.empty((n, 3)), 'j_rcm': np.empty((n, 6, pmodel.nv)),
               'j_ee': np.empty((n, 6, pmodel.nv)), 'j_body': np.empty((n, 6, pmodel.nv))}
        local = pin.ReferenceFrame.LOCAL
        for i in range(n):
            pin.computeJointJacobians(pmodel, pdata, configs[i])
            pin.updateFramePlacements(pmodel, pdata)
            rcm, ee = pdata.oMf[f_rcm], pdata.oMf[f_ee]
            got['R'][i], got['p_rcm'][i] = rcm.rotation, rcm.translation
            got['R_ee'][i], got['p_ee'][i] = ee.rotation, ee.translation
            got['j_rcm'][i] = pin.getFrameJacobian(pmodel, pdata, f_rcm, lwa)
            got['j_ee'][i] = pin.getFrameJacobian(pmodel, pdata, f_ee, lwa)
            # LOCAL: the EE point's twist in the EE frame's axes (the node's H/body/jacobian).
            got['j_body'][i] = pin.getFrameJacobian(pmodel, pdata, f_ee, local)
        # The EE frame has the RCM frame's axes (eq 5).
        assert np.array_equal(got['R_ee'], got['R'])
        errs = np.array([np.abs(got['R'] - fk.R_base_ee).max(),
                         np.abs(got['p_rcm'] - fk.p_base_rcm_m).max(),
                         np.abs(got['p_ee'] - fk.p_base_ee_m).max(),
                         np.abs(got['j_rcm'] @ chain - j_rcm).max(),
                         np.abs(got['j_ee'] @ chain - j_ee).max(),
                         np.abs(got['j_body'] @ chain - j_ee_body).max()])
        worst[h] = errs
        assert errs.max() < TOL, (h, mimic, errs)
    return worst


@pytest.mark.parametrize('mimic', [True, False], ids=['mimic', 'no_mimic'])
def test_pinocchio_frames_and_jacobians_equal_the_core(geometry, rng, mimic):
    q = {h: _random_within_limits(geometry, rng, N_CONFIGURATIONS) for h in geometry.handles}
    _check_against_pinocchio(geometry, ('left', 'right'), q, mimic)


def _unusual_geometry(geometry, rng):
    """Non-identity mount, shoulder off every axis, RCM before the gimbal mount."""
    data = geometry.to_dict()
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    rot = np.eye(3) + math.sin(1.1) * k + (1 - math.cos(1.1)) * k @ k
    data['mounting']['ee1_R_0g'] = rot.tolist()
    data['links']['shoulder_offset_m'] = [-0.21, 0.034, -0.052]
    data['links']['rcm_offset_m'] = -0.03
    return validate_geometry(data)


@pytest.mark.parametrize('mimic', [True, False], ids=['mimic', 'no_mimic'])
def test_pinocchio_agrees_on_an_unusual_geometry(geometry, rng, mimic):
    g = _unusual_geometry(geometry, rng)
    q = {h: _random_within_limits(g, rng, 500) for h in g.handles}
    _check_against_pinocchio(g, ('left', 'right'), q, mimic)


def test_one_handle_only(geometry, rng):
    q = {'left': _random_within_limits(geometry, rng, 200)}
    _check_against_pinocchio(geometry, ('left',), q, True)
    root = ET.fromstring(console_urdf(geometry, ('left',)))
    assert not any(e.get('name').startswith('right_') for e in root.iter() if e.get('name'))


def test_urdf_structure(geometry):
    root = ET.fromstring(console_urdf(geometry))
    links = [e.get('name') for e in root.findall('link')]
    joints = root.findall('joint')
    assert len(links) == len(set(links))
    assert 'console_base' in links
    for h in ('left', 'right'):
        assert f'{h}_rcm' in links and f'{h}_ee' in links
    # A tree: every link but the base is the child of exactly one joint.
    children = [j.find('child').get('link') for j in joints]
    assert sorted(children) == sorted(set(links) - {'console_base'})
    for j in joints:
        assert j.get('name').split('_')[0] in ('left', 'right')
        assert j.find('parent').get('link') in links
        if j.get('type') == 'revolute':
            lim = j.find('limit')
            assert float(lim.get('lower')) < float(lim.get('upper'))
            axis = [float(v) for v in j.find('axis').get('xyz').split()]
            assert math.isclose(np.linalg.norm(axis), 1.0)
    # The limits are the geometry's.
    t2 = next(j for j in joints if j.get('name') == 'right_theta2').find('limit')
    assert (float(t2.get('lower')), float(t2.get('upper'))) == \
        geometry.joint_limits_rad['theta2']


def test_urdf_joint_positions_follow_the_mimic_tags(geometry, rng):
    text = console_urdf(geometry)
    root = ET.fromstring(text)
    movable = {j.get('name') for j in root.findall('joint') if j.get('type') != 'fixed'}
    seen = set()
    for h in geometry.handles:
        model = HandleModel.from_geometry(geometry, h)
        coupling = _movable_from_text(text, h)
        q = rng.uniform(-1, 1, 6)
        pos = urdf_joint_positions(model, q)
        assert list(pos) == list(urdf_joint_names(h))
        assert set(pos) == set(coupling)
        for name, (index, mult) in coupling.items():
            assert pos[name] == mult * q[index]
            assert type(pos[name]) is float
        seen |= set(pos)
    assert seen == movable


@pytest.mark.parametrize('q', [[0.0] * 5, [0.0] * 7, [0.0, math.nan, 0, 0, 0, 0],
                               [math.inf] + [0.0] * 5, 'abcdef', None])
def test_urdf_joint_positions_reject_bad_input(model, q):
    with pytest.raises(ValueError):
        urdf_joint_positions(model, q)


def test_console_urdf_rejects_bad_handles(geometry):
    for handles in ((), ('left', 'left'), ('middle',)):
        with pytest.raises(ValueError):
            console_urdf(geometry, handles)


def test_rpy_round_trips_including_gimbal_lock(rng):
    def rot(r, p, y):
        cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                                  math.cos(y), math.sin(y))
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        return rz @ ry @ rx
    cases = [rng.uniform(-3, 3, 3) for _ in range(200)]
    cases += [(0.3, math.pi / 2, -0.2), (0.3, -math.pi / 2, 1.0), (0.0, math.pi / 2 - 1e-9, 2)]
    for r, p, y in cases:
        target = rot(r, p, y)
        back = rot(*rpy_from_rotation(target.tolist()))
        assert np.abs(back - target).max() < 1e-14
