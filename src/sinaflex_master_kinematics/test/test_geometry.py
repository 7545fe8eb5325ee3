"""Geometry loading and validation: every error names its key."""

import copy

import pytest
import yaml

from sinaflex_master_kinematics.core.geometry import (ALL_JOINTS, GeometryError,
                                                      default_geometry_path, load_geometry,
                                                      set_value, validate_geometry)


@pytest.fixture
def raw():
    with open(default_geometry_path(), encoding='utf-8') as f:
        return yaml.safe_load(f)


def test_default_geometry_loads_and_round_trips(geometry):
    assert set(geometry.handles) == {'left', 'right'}
    assert geometry.mirrored == {'right': False, 'left': True}
    assert set(geometry.joint_limits_rad) == set(ALL_JOINTS)
    again = validate_geometry(geometry.to_dict())
    assert again == geometry
    assert again.sha256() == geometry.sha256()


def _expect(raw, mutate, *fragments):
    data = copy.deepcopy(raw)
    mutate(data)
    with pytest.raises(GeometryError) as info:
        validate_geometry(data)
    for frag in fragments:
        assert frag in str(info.value)


def test_unknown_and_missing_keys_are_named(raw):
    _expect(raw, lambda d: d['links'].update(elbow_spring=1.0), 'links', 'elbow_spring')
    _expect(raw, lambda d: d['links'].pop('r_ee_m'), 'links', 'missing', 'r_ee_m')
    _expect(raw, lambda d: d.pop('interference'), 'missing', 'interference')
    _expect(raw, lambda d: d['joint_limits_rad'].pop('gripper'), 'gripper')
    _expect(raw, lambda d: d['transmissions']['motor']['theta2'].pop('sign'),
            'transmissions.motor.theta2', 'sign')
    _expect(raw, lambda d: d['handles'].update(middle={'mirrored': False}), 'middle')


@pytest.mark.parametrize('key', ['upper_arm_length_m', 'forearm_length_m', 'r_ee_m'])
@pytest.mark.parametrize('value', [0.0, -0.1])
def test_non_positive_lengths_are_rejected(raw, key, value):
    _expect(raw, lambda d: d['links'].__setitem__(key, value), f'links.{key}', '> 0')


def test_min_not_below_max_is_rejected(raw):
    _expect(raw, lambda d: d['joint_limits_rad'].__setitem__('pitch', [0.5, 0.5]),
            'joint_limits_rad.pitch', 'min must be < max')
    _expect(raw, lambda d: d['interference'].__setitem__('theta2_minus_theta3_rad', [1, -1]),
            'interference.theta2_minus_theta3_rad')


def test_bad_values_are_rejected(raw):
    _expect(raw, lambda d: d['links'].__setitem__('r_ee_m', 'long'), 'links.r_ee_m', 'number')
    _expect(raw, lambda d: d['links'].__setitem__('r_ee_m', float('nan')), 'finite')
    _expect(raw, lambda d: d['links'].__setitem__('shoulder_offset_m', [0, 0]),
            'links.shoulder_offset_m', '3 numbers')
    _expect(raw, lambda d: d['mounting'].__setitem__('ee1_R_0g', [[1, 0, 0], [0, 1, 0],
                                                                  [0, 0, -1]]),
            'mounting.ee1_R_0g', 'determinant')
    _expect(raw, lambda d: d['mounting'].__setitem__('ee1_R_0g', [[1, 0, 0], [0, 2, 0],
                                                                  [0, 0, 1]]),
            'mounting.ee1_R_0g', 'orthonormal')
    _expect(raw, lambda d: d['transmissions']['encoder']['yaw'].__setitem__('sign', 2),
            'transmissions.encoder.yaw.sign')
    _expect(raw, lambda d: d['transmissions']['encoder']['yaw'].__setitem__('ratio', 0),
            'transmissions.encoder.yaw.ratio')
    _expect(raw, lambda d: d.__setitem__('format_version', 7), 'format_version')
    _expect(raw, lambda d: d['links'].__setitem__('rcm_offset_m', -1.0), 'rcm_offset_m')


def test_file_errors_are_reported(tmp_path):
    with pytest.raises(GeometryError, match='cannot read'):
        load_geometry(str(tmp_path / 'missing.yaml'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('links: [unclosed\n')
    with pytest.raises(GeometryError, match='not valid YAML'):
        load_geometry(str(bad))
    empty = tmp_path / 'empty.yaml'
    empty.write_text('')
    with pytest.raises(GeometryError, match='mapping'):
        load_geometry(str(empty))


def test_set_value_changes_exactly_one_value(geometry):
    g2 = set_value(geometry, 'links.upper_arm_length_m', 0.123)
    assert g2.upper_arm_length_m == 0.123
    assert g2.forearm_length_m == geometry.forearm_length_m
    g3 = set_value(geometry, 'joint_limits_rad.theta2.1', 0.55)
    assert g3.joint_limits_rad['theta2'] == (geometry.joint_limits_rad['theta2'][0], 0.55)
    with pytest.raises(GeometryError, match='no such'):
        set_value(geometry, 'links.nothing', 1.0)
    with pytest.raises(GeometryError, match='links.r_ee_m'):
        set_value(geometry, 'links.r_ee_m', -1.0)


def test_transmission_round_trip(geometry):
    from sinaflex_master_kinematics.core.geometry import Transmission
    t = Transmission(ratio=6.5, sign=-1, zero_offset_rad=0.3)
    assert t.to_joint(t.to_raw(0.42)) == pytest.approx(0.42, abs=1e-15)
    # Hand-checked: raw 1.6 -> -(1.6 - 0.3) / 6.5 = -0.2.
    assert t.to_joint(1.6) == pytest.approx(-0.2, abs=1e-15)
