"""sinaflex-kinematics: success and failure paths (in-process; test/ runs the real script)."""

import io
import json

import numpy as np
import pytest

from sinaflex_master_kinematics.cli import EXIT_INPUT, NAMED_POSES, main
from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.kinematics import HandleModel


@pytest.fixture
def raw_geometry():
    import yaml
    from sinaflex_master_kinematics.core.geometry import default_geometry_path
    with open(default_geometry_path(), encoding='utf-8') as f:
        return yaml.safe_load(f)


def run(argv):
    out = io.StringIO()
    code = main(argv, out=out)
    return code, out.getvalue()


def test_fk_json_has_the_documented_fields_at_full_precision(geometry):
    q = [0.2, 0.3, 0.4, 0.1, 0.3, 0.5]
    code, text = run(['fk', '--handle', 'right', '--joints', *map(str, q), '--json'])
    assert code == 0
    d = json.loads(text)
    for key in ('rotation_base_ee', 'position_rcm_m', 'position_ee_m', 'jacobian',
                'jacobian_ee_base', 'condition_number', 'manipulability', 'within_limits'):
        assert key in d
    st = evaluate(HandleModel.from_geometry(geometry, 'right'), np.array(q))
    # Bit-for-bit: JSON keeps every digit of a double.
    assert np.array_equal(np.array(d['jacobian']), st.jacobian_rcm_base)
    assert np.array_equal(np.array(d['jacobian_ee_base']), st.jacobian_ee_base)
    assert np.array_equal(np.array(d['position_ee_m']), st.p_base_ee_m)
    assert np.array_equal(np.array(d['rotation_base_ee']), st.R_base_ee)
    assert d['manipulability'] == float(st.indices.manipulability)
    assert d['within_limits'] is True


def test_fk_text_output_and_out_of_limit_flag(capsys):
    code, text = run(['fk', '--handle', 'left', '--joints', '3', '0', '0', '0', '0', '0'])
    assert code == 0
    assert 'position_ee_m' in text and 'OUT OF JOINT LIMITS' in text
    assert 'outside the joint limits' in capsys.readouterr().err


def test_fk_batch_csv_with_header(tmp_path, geometry):
    q = np.array([[0.0] * 6, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [-0.1, 0.0, 0.2, 0.3, -0.4, 1.0]])
    f = tmp_path / 'poses.csv'
    f.write_text('theta1,theta2,theta3,yaw,pitch,roll\n'
                 + '\n'.join(','.join(repr(v) for v in row) for row in q.tolist()) + '\n')
    code, text = run(['fk', '--handle', 'left', '--batch', str(f), '--json'])
    assert code == 0
    rows = json.loads(text)
    assert len(rows) == 3
    st = evaluate(HandleModel.from_geometry(geometry, 'left'), q)
    for i, d in enumerate(rows):
        assert np.array_equal(np.array(d['position_rcm_m']), st.p_base_rcm_m[i])
        assert list(d['joints_rad'].values()) == q[i].tolist()
    f2 = tmp_path / 'plain.txt'
    f2.write_text('0 0 0 0 0 0\n# comment\n\n0.1 0.2 0.3 0.4 0.5 0.6\n')
    code, text = run(['fk', '--handle', 'left', '--batch', str(f2), '--json'])
    assert code == 0 and len(json.loads(text)) == 2


@pytest.mark.parametrize('argv, message', [
    (['fk', '--handle', 'right', '--joints', '0', '0', '0'], 'expected 6 values, got 3'),
    (['fk', '--handle', 'right', '--joints', '0', '0', '0', '0', 'nan', '0'],
     'pitch = \'nan\' is not finite'),
    (['fk', '--handle', 'right', '--joints', '0', '0', '0', '0', 'inf', '0'], 'not finite'),
    (['fk', '--handle', 'right', '--joints', '0', '0', 'x', '0', '0', '0'],
     "theta3 = 'x' is not a number"),
    (['fk', '--handle', 'right', '--batch', '/nonexistent.csv'], 'cannot read'),
    (['fk', '--handle', 'right', '--joints', *['0'] * 6, '--geometry', '/nonexistent.yaml'],
     'geometry: cannot read'),
    (['fk', '--handle', 'right', '--joints', *['0'] * 6, '--characteristic-length', '0'],
     'characteristic-length'),
])
def test_fk_errors(argv, message, capsys):
    code, _ = run(argv)
    assert code == EXIT_INPUT
    assert message in capsys.readouterr().err


def test_batch_errors_name_the_line(tmp_path, capsys):
    f = tmp_path / 'bad.csv'
    f.write_text('a,b,c,d,e,f\n0,0,0,0,0,0\n0,0,0,0,0\n')
    assert run(['fk', '--handle', 'right', '--batch', str(f)])[0] == EXIT_INPUT
    assert 'bad.csv:3: expected 6 values, got 5' in capsys.readouterr().err
    f.write_text('0,0,0,0,0,0\n0,0,nan,0,0,0\n')
    assert run(['fk', '--handle', 'right', '--batch', str(f)])[0] == EXIT_INPUT
    assert 'bad.csv:2: theta3' in capsys.readouterr().err
    f.write_text('# only a comment\n')
    assert run(['fk', '--handle', 'right', '--batch', str(f)])[0] == EXIT_INPUT
    assert 'no configurations' in capsys.readouterr().err
    f.write_bytes(b'\xff\xfe\x00\x01binary')
    assert run(['fk', '--handle', 'right', '--batch', str(f)])[0] == EXIT_INPUT
    assert 'not a text file' in capsys.readouterr().err


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(['fk', '--handle', 'middle', '--joints', *['0'] * 6])
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(['fk', '--handle', 'left'])
    assert info.value.code == 2


def test_poses_table_lists_every_named_pose_for_both_handles(geometry):
    code, text = run(['poses'])
    assert code == 0
    for name in NAMED_POSES:
        assert f'{name:<14}left' in text and f'{name:<14}right' in text
    # Named poses are meant to be valid ones.
    assert 'LIMITS' not in text.split('\n', 2)[2] and 'INTERFERENCE' not in text


def test_check_geometry(tmp_path, capsys):
    from sinaflex_master_kinematics.core.geometry import default_geometry_path
    code, text = run(['check-geometry', default_geometry_path()])
    assert code == 0 and 'valid' in text
    bad = tmp_path / 'g.yaml'
    bad.write_text('format_version: 1\n')
    assert run(['check-geometry', str(bad)])[0] == EXIT_INPUT
    assert 'missing key(s)' in capsys.readouterr().err


def test_fk_json_maps_every_movable_urdf_joint(geometry, tmp_path):
    import xml.etree.ElementTree as ET
    from sinaflex_master_kinematics.core.urdf import urdf_joint_positions
    code, text = run(['urdf'])
    assert code == 0
    root = ET.fromstring(text)
    q = [0.2, 0.3, 0.4, 0.1, 0.3, 0.5]
    for handle in ('left', 'right'):
        movable = [j.get('name') for j in root.findall('joint')
                   if j.get('type') != 'fixed' and j.get('name').startswith(handle + '_')]
        code, text = run(['fk', '--handle', handle, '--joints', *map(str, q), '--json'])
        d = json.loads(text)['urdf_joint_positions']
        assert sorted(d) == sorted(movable)
        assert d == urdf_joint_positions(HandleModel.from_geometry(geometry, handle), q)
        assert d[f'{handle}_theta2'] == 0.3 and d[f'{handle}_parallelogram'] == -0.3
    f = tmp_path / 'q.csv'
    f.write_text('0 0.1 0.2 0.3 0.4 0.5\n0.5 0.4 0.3 0.2 0.1 0\n')
    rows = json.loads(run(['fk', '--handle', 'left', '--batch', str(f), '--json'])[1])
    assert [r['urdf_joint_positions']['left_roll'] for r in rows] == [0.5, 0.0]


def test_urdf_verb_writes_both_handles(tmp_path, capsys, geometry):
    import xml.etree.ElementTree as ET
    from sinaflex_master_kinematics.core.urdf import console_urdf
    out = tmp_path / 'console.urdf'
    code, text = run(['urdf', '--out', str(out)])
    assert code == 0 and text == ''
    assert out.read_text() == console_urdf(geometry)
    assert str(out) in capsys.readouterr().err
    root = ET.parse(out).getroot()
    links = {e.get('name') for e in root.findall('link')}
    assert {'console_base', 'left_rcm', 'left_ee', 'right_rcm', 'right_ee'} <= links
    assert all(n == 'console_base' or n.startswith(('left_', 'right_')) for n in links)
    assert all(j.get('name').startswith(('left_', 'right_')) for j in root.findall('joint'))


def test_urdf_verb_follows_the_geometry_file(tmp_path, raw_geometry):
    import xml.etree.ElementTree as ET
    raw_geometry['links']['upper_arm_length_m'] = 0.2
    del raw_geometry['handles']['left']
    g = tmp_path / 'g.yaml'
    g.write_text(json.dumps(raw_geometry))      # JSON is YAML
    code, text = run(['urdf', '--geometry', str(g)])
    assert code == 0
    root = ET.fromstring(text)
    assert not any(e.get('name', '').startswith('left_') for e in root.iter())
    elbow = next(j for j in root.findall('joint') if j.get('name') == 'right_parallelogram')
    assert elbow.find('origin').get('xyz') == '0.0 0.0 0.2'


def test_urdf_verb_errors_exit_3_with_one_line(tmp_path, capsys):
    bad = tmp_path / 'g.yaml'
    bad.write_text('format_version: 1\n')
    assert run(['urdf', '--geometry', str(bad)])[0] == EXIT_INPUT
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'missing key(s)' in err
    assert run(['urdf', '--out', str(tmp_path / 'no' / 'such' / 'dir.urdf')])[0] == EXIT_INPUT
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'cannot write' in err
