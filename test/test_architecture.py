"""
Who may import whom: the rooms of both Python packages (docs/architecture.md).

Data flows one way: bytes (wire, bag) -> plain values -> core -> values -> messages (ros) or
files (reports). Every import in every module, at any depth (function-level imports too), is
checked against the table below, so a room that reaches into another shows up here.
"""

import ast
import os

import pytest

SRC = os.path.join(os.path.dirname(__file__), '..', 'src')
KIN, ANA = 'sinaflex_master_kinematics', 'sinaflex_master_analysis'
# Anything that needs a ROS 2 installation (rclpy, message and interface packages).
ROS_ROOTS = ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'sensor_msgs',
             'geometry_msgs', 'diagnostic_msgs', 'sinaflex_master_msgs', 'launch', 'launch_ros')

# room -> (rooms of this project it may import, may it import ROS)
ALLOWED = {
    (KIN, 'core'): ({'kin.core'}, False),
    (KIN, 'wire'): ({'kin.core', 'kin.wire'}, False),
    (KIN, 'sim'): ({'kin.core', 'kin.sim'}, False),
    (KIN, 'ros'): ({'kin.core', 'kin.wire', 'kin.sim', 'kin.ros'}, True),
    (KIN, 'cli'): ({'kin.core', 'kin.wire', 'kin.sim'}, False),
    (KIN, '__init__'): (set(), False),
    (ANA, 'bag'): ({'kin.core', 'kin.wire', 'ana.bag'}, False),
    (ANA, 'replay'): ({'kin.core', 'kin.wire', 'kin.sim', 'ana.bag', 'ana.replay'}, False),
    (ANA, 'workspace'): ({'kin.core', 'ana.workspace'}, False),
    (ANA, 'reports'): ({'kin.core', 'ana.workspace', 'ana.replay', 'ana.bag', 'ana.jobs',
                        'ana.reports'}, False),
    # Many-task jobs on Dask (study, optimize, fleet replay): they run workspace and replay
    # tasks, and nothing below them knows about the cluster.
    (ANA, 'jobs'): ({'kin.core', 'ana.bag', 'ana.replay', 'ana.workspace', 'ana.jobs'}, False),
    (ANA, 'cli'): ({'kin.core', 'kin.wire', 'kin.sim', 'ana.bag', 'ana.replay',
                    'ana.workspace', 'ana.reports', 'ana.jobs', 'ana.cli'}, False),
    (ANA, '__init__'): (set(), False),
}

# Imports that break the rules today, each with the issue that removes it. The test fails when
# one of them is gone (then delete its line) as well as when a new one appears.
KNOWN_VIOLATIONS = set()


def _modules():
    for pkg in (KIN, ANA):
        base = os.path.join(SRC, pkg, pkg)
        for root, _, files in os.walk(base):
            for name in sorted(files):
                if name.endswith('.py'):
                    path = os.path.join(root, name)
                    rel = os.path.relpath(path, base)
                    room = rel.split(os.sep)[0]
                    room = room[:-3] if room.endswith('.py') else room
                    yield pkg, room, path, os.path.join(pkg, rel)


def _imports(path):
    tree = ast.parse(open(path).read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            raise AssertionError(f'{path}:{node.lineno}: relative import; write the room out')
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split('.')
            if parts[0] in (KIN, ANA):
                short = 'kin' if parts[0] == KIN else 'ana'
                yield f'{short}.{parts[1] if len(parts) > 1 else "__init__"}'
            elif parts[0] in ROS_ROOTS:
                yield f'ROS:{parts[0]}'


def _violations():
    found = set()
    for pkg, room, path, rel in _modules():
        assert (pkg, room) in ALLOWED, f'{rel}: room {room!r} is not in the table'
        rooms, ros_ok = ALLOWED[(pkg, room)]
        for dep in _imports(path):
            if dep.startswith('ROS:'):
                if not ros_ok:
                    found.add((rel, dep))
            elif dep not in rooms:
                found.add((rel, dep))
    return found


def test_every_room_imports_only_what_the_table_allows():
    found = _violations()
    new = sorted(found - KNOWN_VIOLATIONS)
    assert not new, 'imports across rooms that the table forbids:\n' + '\n'.join(
        f'  {rel} imports {dep}' for rel, dep in new)


def test_known_violations_are_still_there():
    gone = sorted(KNOWN_VIOLATIONS - _violations())
    assert not gone, 'fixed (remove from KNOWN_VIOLATIONS):\n' + '\n'.join(
        f'  {rel} -> {dep}' for rel, dep in gone)


def test_the_table_catches_a_forbidden_import(tmp_path):
    # The checker itself: a core module importing rclpy, and one reaching into ros/.
    bad = tmp_path / 'bad.py'
    bad.write_text('import rclpy\nfrom sinaflex_master_kinematics.ros import conversions\n')
    assert set(_imports(str(bad))) == {'ROS:rclpy', 'kin.ros'}
    rel = tmp_path / 'rel.py'
    rel.write_text('from .geometry import load_geometry\n')
    with pytest.raises(AssertionError, match='relative import'):
        list(_imports(str(rel)))


# Issue #12 removed the generated kinematics (tracing.py): nothing may come back here.
KNOWN_GENERATED = set()


def test_no_runtime_generated_source():
    # The formulas run as written (issue #12): no exec/compile/eval of source in src.
    offenders = set()
    for _, _, path, rel in _modules():
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                    and node.func.id in ('exec', 'eval', 'compile'):
                offenders.add(f'{rel}:{node.lineno} {node.func.id}()')
    assert offenders == KNOWN_GENERATED, sorted(offenders ^ KNOWN_GENERATED)
