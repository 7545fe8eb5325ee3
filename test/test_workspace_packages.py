"""Cross-package checks: the built workspace as a user gets it from scripts/setup."""

import json
import os
import re
import subprocess
import xml.etree.ElementTree as ET

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, 'src')


def test_message_package_imports_and_documents_units():
    from sinaflex_master_msgs.msg import Dexterity, HandleKinematics
    from sinaflex_master_msgs.srv import ComputeKinematics
    m = HandleKinematics()
    assert len(m.jacobian) == 36 and len(m.jacobian_ee) == 36 and len(m.joint_positions) == 6
    assert HandleKinematics.JACOBIAN_POINT_RCM == 'rcm'
    for field in ('condition_number', 'manipulability', 'yoshikawa', 'sigma_min', 'sigma_max',
                  'translational_inverse_condition', 'rotational_inverse_condition',
                  'within_limits', 'rcm_pose', 'ee_pose', 'header', 'handle'):
        assert hasattr(m, field)
    d = Dexterity()
    assert hasattr(d, 'manipulability') and hasattr(d, 'near_singular')
    req = ComputeKinematics.Request()
    assert len(req.joint_positions) == 6
    assert hasattr(ComputeKinematics.Response(), 'kinematics')
    text = open(os.path.join(SRC, 'sinaflex_master_msgs', 'msg', 'HandleKinematics.msg')).read()
    assert '[rad]' in text and '[m]' in text and 'row-major' in text


def test_messages_serialise_over_the_real_typesupport():
    from rclpy.serialization import deserialize_message, serialize_message
    from sinaflex_master_msgs.msg import HandleKinematics
    m = HandleKinematics()
    m.handle = 'left'
    m.jacobian[7] = 1.25
    back = deserialize_message(serialize_message(m), HandleKinematics)
    assert back.handle == 'left' and back.jacobian[7] == 1.25


def test_console_script_runs_from_path():
    out = subprocess.run(['sinaflex-kinematics', 'fk', '--handle', 'right', '--joints',
                          '0', '0.1', '0.2', '0', '0', '0', '--json'],
                         capture_output=True, text=True, timeout=60, check=True)
    assert 'position_ee_m' in json.loads(out.stdout)
    bad = subprocess.run(['sinaflex-kinematics', 'fk', '--handle', 'right', '--joints', '0'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 3 and 'expected 6 values' in bad.stderr
    helped = subprocess.run(['sinaflex-kinematics', '--help'], capture_output=True, text=True,
                            timeout=60)
    assert helped.returncode == 0 and 'fk' in helped.stdout


def test_default_geometry_is_installed_in_share():
    from sinaflex_master_kinematics.core.geometry import default_geometry_path
    path = default_geometry_path()
    assert os.path.join('share', 'sinaflex_master_kinematics', 'config') in path


@pytest.mark.parametrize('pkg', ['sinaflex_master_msgs', 'sinaflex_master_kinematics',
                                 'sinaflex_master_analysis'])
def test_package_xml_is_format_3(pkg):
    root = ET.parse(os.path.join(SRC, pkg, 'package.xml')).getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == pkg
    assert re.match(r'[^@\s]+@[^@\s]+\.[a-z]+$', root.find('maintainer').get('email'))
