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


# --- Hostile files: each is one GeometryError line naming the key, in bounded time and memory.

def _default_text():
    with open(default_geometry_path(), encoding='utf-8') as f:
        return f.read()


def _alias_bomb(levels):
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels + 1):
        prev, cur = chr(96 + i), chr(97 + i)
        lines.append(f'{cur}: &{cur} [' + ', '.join([f'*{prev}'] * 9) + ']')
    return '\n'.join(lines) + '\n'


def _replace_line(text, startswith, new):
    out = [new if line.startswith(startswith) else line for line in text.splitlines()]
    assert out != text.splitlines()
    return '\n'.join(out) + '\n'


def _hostile_cases():
    good = _default_text()
    big_int = '1' + '0' * 150
    return {
        'oversize': (good + '#' * (1 << 20), ['larger than', '1 MiB']),
        'duplicate_key': (good.replace('  r_ee_m: 0.1468', '  r_ee_m: 0.1468\n  r_ee_m: 0.2'),
                          ['links.r_ee_m', 'duplicate key']),
        'duplicate_top_key': (good + 'format_version: 1\n', ['format_version', 'duplicate']),
        'int_key': (good.replace('  gripper: [0.0, 0.60]', '  gripper: [0.0, 0.60]\n  7: [0, 1]'),
                    ['joint_limits_rad', 'non-string key 7']),
        'bool_key': (good.replace('handles:\n', 'handles:\n  yes: {mirrored: true}\n'),
                     ['handles', 'non-string key True']),
        'complex_key': (good + '? [a, b]\n: 1\n', ['non-string key', 'list']),
        'huge_integer': (_replace_line(good, '  upper_arm_length_m', '  upper_arm_length_m: '
                                       + big_int), ['links.upper_arm_length_m', 'integer of']),
        'big_integer': (_replace_line(good, '  r_ee_m', '  r_ee_m: ' + '9' * 39),
                        ['links.r_ee_m', 'out of range']),
        'overflowing_lengths': (_replace_line(
            _replace_line(good, '  forearm_length_m', '  forearm_length_m: 1.7e+308'),
            '  upper_arm_length_m', '  upper_arm_length_m: 1.7e+308'),
            ['links.upper_arm_length_m', 'out of range']),
        'infinite_length': (_replace_line(good, '  r_ee_m', '  r_ee_m: 1.0e+999'),
                            ['links.r_ee_m', 'finite']),
        'huge_angle': (_replace_line(good, '  pitch:', '  pitch: [-1.0e+300, 1.0]'),
                       ['joint_limits_rad.pitch[0]', 'out of range']),
        'alias_bomb_9': (_alias_bomb(8), ['alias bomb']),
        'recursive_alias': (good.replace('handles:\n', 'loop: &l [*l]\nhandles:\n'),
                            ['loop[0]', 'recursive alias']),
        'deep_nesting': (good + 'deep: ' + '[' * 100000 + ']' * 100000 + '\n', ['nest']),
        'nesting_40': (good + 'deep: ' + '[' * 40 + ']' * 40 + '\n', ['nested more than']),
        'binary_tag': (good.replace('r_ee_m: 0.1468', 'r_ee_m: !!binary aGVsbG8='),
                       ['links.r_ee_m', 'unsupported YAML tag']),
        'python_tag': (good.replace('r_ee_m: 0.1468', 'r_ee_m: !!python/object:os.system {}'),
                       ['links.r_ee_m', 'unsupported YAML tag']),
        'set_tag': (good.replace('handles:\n', 'x: !!set {a, b}\nhandles:\n'),
                    ['x', 'unsupported YAML tag']),
        'long_key': (good + 'k' * 100000 + ': 1\n', ['not valid YAML']),
        'long_value': (good.replace('r_ee_m: 0.1468', 'r_ee_m: "' + 'x' * 100000 + '"'),
                       ['links.r_ee_m', '100000 characters']),
        'exponent_without_sign': (_replace_line(good, '  r_ee_m', '  r_ee_m: 1e-1'),
                                  ['links.r_ee_m', 'YAML reads this as text']),
        'two_documents': (good + '---\nformat_version: 1\n', ['more than one YAML document']),
        'syntax_error': (good.replace('links:\n', 'links: [\n', 1), ['not valid YAML', 'line']),
        'not_utf8': (b'\xff\xfe\x00format_version: 1\n', ['not UTF-8']),
        'huge_value_repr': (good.replace('format_version: 1', 'format_version: ' +
                                         '[' + ', '.join(['"' + 'z' * 190 + '"'] * 40) + ']'),
                            ['format_version', 'a list of 40 item(s)']),
    }


HOSTILE = _hostile_cases()
# The alias bomb under a real key: the bomb's anchors first (as comments they would not
# count), then the key using it.
HOSTILE['alias_bomb_under_a_key'] = (
    _alias_bomb(8) + _default_text().replace('r_ee_m: 0.1468', 'r_ee_m: *i'), ['alias bomb'])


@pytest.mark.parametrize('case', sorted(HOSTILE))
def test_hostile_geometry_files_give_one_line(tmp_path, case):
    import time
    import tracemalloc
    content, fragments = HOSTILE[case]
    path = tmp_path / 'hostile.yaml'
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(GeometryError) as info:
            load_geometry(str(path))
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(info.value)
    assert '\n' not in message and len(message) < 400, message[:1000]
    for frag in fragments:
        assert frag in message, message
    # Generous bounds (a shared, traced machine); the unbounded loader took > 40 s and 3 GB.
    assert elapsed < 5.0, (case, elapsed)
    assert peak < 64 * 2 ** 20, (case, peak)


CLI_VERBS = [['check-geometry'], ['urdf', '--geometry'], ['poses', '--geometry'],
             ['fk', '--handle', 'left', '--joints', '0', '0', '0', '0', '0', '0', '--geometry']]


@pytest.mark.parametrize('case, verb', [(c, CLI_VERBS[0]) for c in sorted(HOSTILE)]
                         + [(c, v) for c in ('duplicate_key', 'alias_bomb_9', 'huge_integer',
                                             'int_key', 'deep_nesting', 'oversize')
                            for v in CLI_VERBS[1:]])
def test_hostile_geometry_through_the_cli_exits_3_with_one_line(tmp_path, capsys, case, verb):
    from sinaflex_master_kinematics.cli import EXIT_INPUT, main
    content, fragments = HOSTILE[case]
    path = tmp_path / 'hostile.yaml'
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    assert main([*verb, str(path)]) == EXIT_INPUT
    captured = capsys.readouterr()
    assert captured.out == ''
    assert captured.err.count('\n') == 1 and len(captured.err) < 500, captured.err[:1000]
    assert 'Traceback' not in captured.err and fragments[0] in captured.err


def test_aliases_and_merge_keys_still_work(geometry):
    from sinaflex_master_kinematics.core.geometry import validate_geometry as validate
    text = _default_text()
    text = text.replace('    theta1: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}',
                        '    theta1: &unit {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}')
    text = text.replace('    theta2: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}',
                        '    theta2: *unit')
    text = text.replace('    theta3: {ratio: 1.0, sign: 1, zero_offset_rad: 0.0}',
                        '    theta3: {<<: *unit, zero_offset_rad: 0.25}')
    from sinaflex_master_kinematics.core.bounded_yaml import load_bounded_yaml
    data = load_bounded_yaml(text)
    assert data['transmissions']['motor']['theta3'] == {'ratio': 1.0, 'sign': 1,
                                                        'zero_offset_rad': 0.25}
    g = validate(data)
    assert g.motor_transmissions['theta3'].zero_offset_rad == 0.25
    assert g.motor_transmissions['theta2'] == geometry.motor_transmissions['theta2']
    # The bounded reader reads the default file exactly as PyYAML does.
    assert load_bounded_yaml(_default_text()) == yaml.safe_load(_default_text())


def test_validate_never_reprs_a_whole_value(raw):
    big = ['x' * 100] * 10
    for _ in range(5):
        big = [big] * 10                       # 10^6 leaves, shared: cheap to build
    for mutate in (lambda d: d.__setitem__('format_version', big),
                   lambda d: d['links'].__setitem__('r_ee_m', big),
                   lambda d: d['links'].__setitem__('shoulder_offset_m', big),
                   lambda d: d['transmissions']['motor']['theta1'].__setitem__('sign', big),
                   lambda d: d['links'].__setitem__('r_ee_m', 10 ** 5000),
                   lambda d: d['links'].__setitem__('r_ee_m', 10 ** 400),
                   lambda d: d['joint_limits_rad'].__setitem__(3, [0, 1]),
                   lambda d: d['handles'].__setitem__(('a',) * 1000, {'mirrored': True}),
                   lambda d: d['links'].update({f'k{i}' * 50: 1 for i in range(1000)})):
        data = copy.deepcopy(raw)
        mutate(data)
        with pytest.raises(GeometryError) as info:
            validate_geometry(data)
        assert len(str(info.value)) < 400 and '\n' not in str(info.value), str(info.value)[:500]


def test_the_bounded_cli_is_bounded_as_a_process(tmp_path):
    """The real script under a hard 1 GiB address-space limit, on the 8-level bomb."""
    import resource
    import subprocess
    import sys
    path = tmp_path / 'bomb.yaml'
    path.write_text(HOSTILE['alias_bomb_under_a_key'][0])

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
    proc = subprocess.run([sys.executable, '-m', 'sinaflex_master_kinematics.cli',
                           'check-geometry', str(path)], capture_output=True, text=True,
                          timeout=60, preexec_fn=limit)
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert proc.stderr.count('\n') == 1 and 'alias bomb' in proc.stderr
