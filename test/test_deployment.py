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
          'tqdm': 'python3-tqdm', 'scipy': 'python3-scipy', 'numba': 'python3-numba',
          'plotly': 'python3-plotly'}
# No rosdep key: pip only, so they must be pinned in requirements/requirements.txt.
# lz4 and zstandard (chunk decompression) come with mcap.
PIP_ONLY = {'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support', 'rosbags': 'rosbags',
            'lz4': 'lz4', 'zstandard': 'zstandard', 'dask': 'dask', 'distributed': 'distributed',
            'optuna': 'optuna'}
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


LAUNCH = os.path.join(SRC, 'sinaflex_master_kinematics', 'launch', 'console_kinematics.launch.py')
KIN_SHARE_SRC = os.path.join(SRC, 'sinaflex_master_kinematics')


def _launch_nodes(tree):
    """(package, executable) of every Node(...) call in the launch file."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'Node':
            kw = {k.arg: k.value.value for k in node.keywords
                  if isinstance(k.value, ast.Constant)}
            found.append((kw['package'], kw['executable']))
    return found


def test_launch_file_parses_and_uses_installed_names():
    text = open(LAUNCH).read()
    tree = ast.parse(text)
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
               for n in tree.body)
    setup = open(os.path.join(SRC, 'sinaflex_master_kinematics', 'setup.py')).read()
    nodes = _launch_nodes(tree)
    assert ('robot_state_publisher', 'robot_state_publisher') in nodes
    for package, exe in nodes:
        if package == 'sinaflex_master_kinematics':
            assert f"'{exe} = " in setup, exe
        else:
            # Another package's executable: the image installs it through rosdep.
            assert package in _deps('sinaflex_master_kinematics'), package
    assert 'kinematics_node.yaml' in text
    assert os.path.exists(os.path.join(SRC, 'sinaflex_master_kinematics', 'config',
                                       'kinematics_node.yaml'))


class _Recorder:
    """Stand-in for a launch / launch_ros class: records its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorder):
    def perform(self, context):
        return context[self.args[0]]


def _run_launch_file(monkeypatch, arguments):
    """
    Run generate_launch_description() with stand-ins for the launch packages.

    There is no launch / launch_ros here (the deployment image has them): the stand-ins record
    what the file asks for, and the OpaqueFunction runs on the given launch arguments.
    """
    import importlib.util
    import sys
    import types
    modules = {
        'launch': {'LaunchDescription': lambda actions: actions},
        'launch.actions': {'DeclareLaunchArgument': _Recorder, 'OpaqueFunction': _Recorder},
        'launch.conditions': {'IfCondition': _Recorder},
        'launch.substitutions': {'LaunchConfiguration': _LaunchConfiguration},
        'launch_ros': {},
        'launch_ros.actions': {'Node': _Recorder},
        'launch_ros.parameter_descriptions': {'ParameterValue': _Recorder},
    }
    for name, attrs in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('console_kinematics_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    actions = module.generate_launch_description()
    declared = {a.args[0]: a.kwargs.get('default_value') for a in actions
                if a.args and isinstance(a.args[0], str)}
    context = {**declared, **arguments}
    nodes = [a for a in actions if 'package' in a.kwargs]
    for a in actions:
        if 'function' in a.kwargs:
            nodes += a.kwargs['function'](context)
    return declared, {n.kwargs['executable']: n for n in nodes}, context


def test_launch_file_starts_robot_state_publisher_with_the_geometry_urdf(monkeypatch, tmp_path):
    import json
    import yaml
    from sinaflex_master_kinematics.core.geometry import default_geometry_path, load_geometry
    from sinaflex_master_kinematics.core.urdf import console_urdf
    declared, nodes, context = _run_launch_file(monkeypatch, {})
    assert declared['robot_state_publisher'] == 'true'
    assert set(nodes) == {'kinematics_node', 'console_simulator', 'robot_state_publisher'}
    rsp = nodes['robot_state_publisher']
    description = rsp.kwargs['parameters'][0]['robot_description']
    assert description.kwargs['value_type'] is str      # XML, not YAML to be parsed
    assert description.args[0] == console_urdf(load_geometry())
    assert rsp.kwargs['condition'].args[0].perform(context) == 'true'
    (remap_from, remap_to), = rsp.kwargs['remappings']
    assert remap_from == 'joint_states' and remap_to.perform(context) == 'joint_states'
    # The node and robot_state_publisher read the same geometry file.
    data = yaml.safe_load(open(default_geometry_path()))
    data['links']['forearm_length_m'] = 0.2
    del data['handles']['left']
    custom = tmp_path / 'geometry.yaml'
    custom.write_text(json.dumps(data))
    _, nodes, context = _run_launch_file(monkeypatch, {'geometry_file': str(custom)})
    urdf = nodes['robot_state_publisher'].kwargs['parameters'][0]['robot_description'].args[0]
    assert urdf == console_urdf(load_geometry(str(custom)), ('right',))
    assert 'left_' not in urdf
    node_params = nodes['kinematics_node'].kwargs['parameters'][1]
    assert node_params['geometry_file'].perform(context) == str(custom)


def test_params_file_matches_the_declared_parameters():
    import yaml
    params = yaml.safe_load(open(os.path.join(SRC, 'sinaflex_master_kinematics', 'config',
                                              'kinematics_node.yaml')))
    declared = params['sinaflex_kinematics']['ros__parameters']
    # The node declares its parameters from one table (ros/node_parameters.py), plus the
    # handles' joint names.
    from sinaflex_master_kinematics.ros.node_parameters import PARAMETERS
    table = {p.name for p in PARAMETERS}
    assert set(declared) == table | set(declared['handles'])


def test_dockerfile_is_jazzy_and_runs_the_launch_file():
    text = open(os.path.join(ROOT, 'docker', 'Dockerfile')).read()
    assert re.search(r'^FROM ros:jazzy', text, re.M)
    assert 'rosdep install' in text and 'colcon build' in text
    # The image deploys the node; the offline analysis (pip-only bag libraries) is not built.
    assert 'sinaflex_master_analysis' not in text.split('colcon build')[1].split('\n')[0]
    assert 'console_kinematics.launch.py' in text


# --- The URDF and the viewers' files: valid, installed, and naming what the node publishes.

# Topic -> type the viewers read: the node's outputs (docs/node.md), robot_state_publisher's TF.
VIEWER_TOPICS = {
    **{f'/{h}/{t}': k for h in ('left', 'right') for t, k in (
        ('measured_cp', 'geometry_msgs/msg/PoseStamped'),
        ('rcm/measured_cp', 'geometry_msgs/msg/PoseStamped'),
        ('dexterity', 'sinaflex_master_msgs/msg/Dexterity'))},
    '/handles/markers': 'visualization_msgs/msg/MarkerArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/robot_description': 'std_msgs/msg/String',
}
URDF_FILE = os.path.join('urdf', 'sinaflex_master_console.urdf')
FOXGLOVE_FILE = os.path.join('viewers', 'sinaflex_console.foxglove.json')
RVIZ_FILE = os.path.join('viewers', 'sinaflex_console.rviz')


def foxglove_topics(layout):
    """Every topic a Foxglove layout reads."""
    topics = set()
    for panel_id, config in layout['configById'].items():
        topics.update(config.get('topics', {}))
        for layer in config.get('layers', {}).values():
            if layer.get('sourceType') == 'topic':
                topics.add(layer['topic'])
        for path in config.get('paths', []):
            topics.add(path['value'].split('.', 1)[0])
        if 'topicToRender' in config:
            topics.add(config['topicToRender'])
    return topics


def rviz_topics(config):
    """Every topic an RViz config reads (each display's Topic / Description Topic)."""
    topics = set()
    for display in config['Visualization Manager']['Displays']:
        for key in ('Topic', 'Description Topic'):
            if key in display:
                topics.add(display[key]['Value'])
    return topics


def _share(relative):
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('sinaflex_master_kinematics'), relative)


@pytest.mark.parametrize('relative', [URDF_FILE, FOXGLOVE_FILE, RVIZ_FILE])
def test_viewer_files_are_installed_by_colcon(relative):
    installed = _share(relative)
    assert os.path.isfile(installed), installed
    assert os.path.join('install', 'sinaflex_master_kinematics', 'share') in installed
    assert open(installed, 'rb').read() == open(os.path.join(KIN_SHARE_SRC, relative),
                                                'rb').read()


def test_shipped_urdf_is_the_default_geometry_s():
    """The shipped file is what ``sinaflex-kinematics urdf`` writes today (not stale)."""
    from sinaflex_master_kinematics.core.geometry import load_geometry
    from sinaflex_master_kinematics.core.urdf import console_urdf
    geometry = load_geometry(os.path.join(KIN_SHARE_SRC, 'config', 'geometry.yaml'))
    assert open(os.path.join(KIN_SHARE_SRC, URDF_FILE)).read() == console_urdf(geometry), \
        'regenerate: sinaflex-kinematics urdf --out src/sinaflex_master_kinematics/' + URDF_FILE


def test_foxglove_layout_is_valid_and_names_the_node_topics():
    import json
    import xml.etree.ElementTree as ET
    layout = json.load(open(os.path.join(KIN_SHARE_SRC, FOXGLOVE_FILE)))
    panels = layout['configById']

    def leaves(node):
        if isinstance(node, str):
            return [node]
        assert node['direction'] in ('row', 'column') and 0 < node['splitPercentage'] < 100
        return leaves(node['first']) + leaves(node['second'])
    assert sorted(leaves(layout['layout'])) == sorted(panels)
    kinds = {p.split('!')[0] for p in panels}
    assert {'3D', 'Plot', 'DiagnosticSummary'} <= kinds
    topics = foxglove_topics(layout)
    assert topics <= set(VIEWER_TOPICS), topics - set(VIEWER_TOPICS)
    assert {'/robot_description', '/diagnostics', '/left/dexterity', '/right/dexterity',
            '/left/measured_cp', '/right/measured_cp'} <= topics
    # The plotted fields exist in Dexterity.msg.
    msg = open(os.path.join(SRC, 'sinaflex_master_msgs', 'msg', 'Dexterity.msg')).read()
    fields = set(re.findall(r'^float64 (\w+)', msg, re.M))
    for config in panels.values():
        for path in config.get('paths', []):
            assert path['value'].split('.', 1)[1] in fields, path
    three_d = panels['3D!sinaflex']
    links = {e.get('name') for e in ET.parse(os.path.join(KIN_SHARE_SRC, URDF_FILE))
             .getroot().findall('link')}
    assert three_d['followTf'] in links


def test_rviz_config_is_valid_and_names_the_node_topics():
    import xml.etree.ElementTree as ET
    import yaml
    config = yaml.safe_load(open(os.path.join(KIN_SHARE_SRC, RVIZ_FILE)))
    manager = config['Visualization Manager']
    classes = {d['Class'] for d in manager['Displays']}
    assert {'rviz_default_plugins/RobotModel', 'rviz_default_plugins/TF',
            'rviz_default_plugins/Pose'} <= classes
    topics = rviz_topics(config)
    assert topics <= set(VIEWER_TOPICS), topics - set(VIEWER_TOPICS)
    robot = next(d for d in manager['Displays'] if d['Class'].endswith('RobotModel'))
    assert robot['Description Source'] == 'Topic'
    # robot_description is latched: a volatile subscriber would miss it.
    assert robot['Description Topic']['Durability Policy'] == 'Transient Local'
    links = {e.get('name') for e in ET.parse(os.path.join(KIN_SHARE_SRC, URDF_FILE))
             .getroot().findall('link')}
    assert manager['Global Options']['Fixed Frame'] in links
    tf = next(d for d in manager['Displays'] if d['Class'].endswith('/TF'))
    assert set(tf['Frames']) - {'All Enabled'} <= links
