"""The node's parameter table: the YAML file, the checks, start-up errors (one line, exit 1)."""

import os
import subprocess

import pytest
import yaml

from sinaflex_master_kinematics.core.geometry import ALL_JOINTS
from sinaflex_master_kinematics.ros import node_parameters
from sinaflex_master_kinematics.ros.node_parameters import (PARAMETERS, ParameterError, check,
                                                            check_joint_names, parameters_yaml)

from ros_harness import random_domain_id, ros_env

YAML = os.path.join(os.path.dirname(__file__), '..', 'src', 'sinaflex_master_kinematics',
                    'config', 'kinematics_node.yaml')


def test_the_yaml_file_is_the_table():
    text = open(YAML).read()
    assert text == parameters_yaml(), 'regenerate config/kinematics_node.yaml from the table'
    params = yaml.safe_load(text)['sinaflex_kinematics']['ros__parameters']
    for p in PARAMETERS:
        assert params[p.name] == p.default and type(params[p.name]) is type(p.default), p.name
    for h in params['handles']:
        assert params[h]['joint_names'] == {j: j for j in ALL_JOINTS}


def defaults():
    return {p.name: p.default for p in PARAMETERS}


@pytest.mark.parametrize('change, words', [
    ({'handles': []}, 'handles'),
    ({'handles': ['left', 'left']}, 'twice'),
    ({'base_frame': ' '}, 'base_frame'),
    ({'topic_prefix_format': '{nope}'}, 'topic_prefix_format'),
    ({'topic_prefix_format': 'console'}, 'same topics'),
    ({'topic_prefix_format': '{handle} x'}, 'valid topic names'),
    ({'pairing_policy': 'sometimes'}, 'pairing_policy'),
    ({'singularity_leave_threshold': 0.05}, 'greater'),
])
def test_inconsistent_values_are_refused_naming_the_parameter(change, words):
    check(defaults())
    values = {**defaults(), **change}
    with pytest.raises(ParameterError, match=words):
        check(values)


def test_joint_names_must_differ_on_one_topic():
    values = {**defaults(), 'joint_names': {h: {j: j for j in ALL_JOINTS}
                                            for h in ('left', 'right')}}
    check_joint_names(values)                      # separate topics: the same names are fine
    with pytest.raises(ParameterError, match='right.joint_names.theta1'):
        check_joint_names({**values, 'input_topics': 'joint_states'})
    values['joint_names']['left']['pitch'] = 'yaw'      # both on the encoder topic
    with pytest.raises(ParameterError, match='left.joint_names'):
        check_joint_names(values)


@pytest.mark.ros
def test_start_up_errors_end_with_one_line_and_exit_1(tmp_path):
    bad_geometry = tmp_path / 'geometry.yaml'
    bad_geometry.write_text('a: &a [*a, *a]\n: [\n')
    cases = [
        ['-p', 'max_skew_s:=5'],                       # an integer for a double
        ['-p', 'max_skew_s:=7.0'],                     # out of range
        ['-p', "handles:=['left', 'left']"],
        ['-p', "handles:=['']"],
        ['-p', "base_frame:=''"],
        ['-p', 'topic_prefix_format:=x{handle'],
        ['-p', 'topic_prefix_format:={bad}'],          # rcl's own YAML error
        ['-p', f'geometry_file:={bad_geometry}'],
        ['-p', 'geometry_file:=/nonexistent/geometry.yaml'],
        ['-p', 'input_topics:=both'],
        ['-p', 'input_topics:=joint_states'],          # both handles' default names collide
    ]
    env = ros_env(random_domain_id())
    procs = [subprocess.Popen(['kinematics_node', '--ros-args', *args], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for args in cases]
    for args, proc in zip(cases, procs):
        out, err = proc.communicate(timeout=60)
        # rcl logs its own line when it cannot parse an argument; then ours.
        lines = [x for x in (out + err).splitlines() if x.strip() and '] [rcl]: ' not in x]
        assert proc.returncode == 1, (args, out, err)
        assert 'Traceback' not in out + err, (args, err)
        assert len(lines) == 1 and lines[0].startswith('kinematics_node'), (args, lines)
        assert len(lines[0]) < 400, lines[0]


def test_on_set_refuses_an_inconsistent_change():
    from rclpy.parameter import Parameter
    values = defaults()
    result, kept = node_parameters.on_set(values, [Parameter('singularity_enter_threshold',
                                                             value=0.5)])
    assert not result.successful and 'greater' in result.reason and kept is values
    result, new = node_parameters.on_set(values, [Parameter('max_skew_s', value=0.01)])
    assert result.successful and new['max_skew_s'] == 0.01
