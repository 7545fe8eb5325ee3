"""Deployment files that can be checked without Docker or the launch wheel."""

import ast
import os
import re
import xml.etree.ElementTree as ET

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, 'src')
# Python import name -> rosdep key.
ROSDEP = {'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib',
          'tqdm': 'python3-tqdm', 'scipy': 'python3-scipy'}
# No rosdep key: pip only, so they must be pinned in requirements/requirements.txt.
# lz4 and zstandard (chunk decompression) come with mcap.
PIP_ONLY = {'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support', 'rosbags': 'rosbags',
            'lz4': 'lz4', 'zstandard': 'zstandard'}
STDLIB_OR_SELF = {'sinaflex_master_kinematics', 'sinaflex_master_analysis'}


def _imports(package_dir):
    found = set()
    for dirpath, _, files in os.walk(package_dir):
        for f in files:
            if f.endswith('.py'):
                tree = ast.parse(open(os.path.join(dirpath, f)).read())
                for node in ast.walk(tree):
                    if isinstance(node, ast.Import):
                        found.update(a.name.split('.')[0] for a in node.names)
                    elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                        found.add(node.module.split('.')[0])
    return found


def _deps(pkg):
    root = ET.parse(os.path.join(SRC, pkg, 'package.xml')).getroot()
    return {e.text for tag in ('depend', 'exec_depend') for e in root.findall(tag)}


@pytest.mark.parametrize('pkg', ['sinaflex_master_kinematics', 'sinaflex_master_analysis'])
def test_package_xml_declares_every_import(pkg):
    import sys
    deps = _deps(pkg)
    stdlib = set(sys.stdlib_module_names)
    for name in sorted(_imports(os.path.join(SRC, pkg, pkg))):
        if name in stdlib or name in STDLIB_OR_SELF:
            continue
        if name in PIP_ONLY:
            req = open(os.path.join(ROOT, 'requirements', 'constraints.txt')).read()
            assert re.search(rf'^{PIP_ONLY[name]}==', req, re.M), name
            continue
        key = ROSDEP.get(name, name)
        assert key in deps, f'{pkg} imports {name} but package.xml lacks <exec_depend>{key}<'


def test_launch_file_parses_and_uses_installed_names():
    path = os.path.join(SRC, 'sinaflex_master_kinematics', 'launch',
                        'console_kinematics.launch.py')
    text = open(path).read()
    tree = ast.parse(text)
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
               for n in tree.body)
    setup = open(os.path.join(SRC, 'sinaflex_master_kinematics', 'setup.py')).read()
    for exe in re.findall(r"executable='([^']+)'", text):
        assert f"'{exe} = " in setup, exe
    assert 'kinematics_node.yaml' in text
    assert os.path.exists(os.path.join(SRC, 'sinaflex_master_kinematics', 'config',
                                       'kinematics_node.yaml'))


def test_params_file_matches_the_declared_parameters():
    import yaml
    params = yaml.safe_load(open(os.path.join(SRC, 'sinaflex_master_kinematics', 'config',
                                              'kinematics_node.yaml')))
    declared = params['sinaflex_kinematics']['ros__parameters']
    node_src = open(os.path.join(SRC, 'sinaflex_master_kinematics',
                                 'sinaflex_master_kinematics', 'ros', 'kinematics_node.py')).read()
    in_code = set(re.findall(r"^\s+d\('([a-z_0-9]+)'", node_src, re.M))
    assert set(declared) == in_code


def test_dockerfile_is_jazzy_and_runs_the_launch_file():
    text = open(os.path.join(ROOT, 'docker', 'Dockerfile')).read()
    assert re.search(r'^FROM ros:jazzy', text, re.M)
    assert 'rosdep install' in text and 'colcon build' in text
    # The image deploys the node; the offline analysis (pip-only bag libraries) is not built.
    assert 'sinaflex_master_analysis' not in text.split('colcon build')[1].split('\n')[0]
    assert 'console_kinematics.launch.py' in text
