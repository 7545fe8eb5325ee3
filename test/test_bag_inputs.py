"""
Bad input to replay and synthetic-bag: exit 3, one line, no traceback (issue #11 s3).

A replay killed by SIGINT, SIGTERM or SIGKILL leaves no worker and nothing in /dev/shm.
"""

import io
import os
import signal
import subprocess
import sys
import time

import pytest

from bag_factory import write_session
from sinaflex_master_analysis.cli import EXIT_INPUT, EXIT_INTERRUPTED, main
from sinaflex_master_kinematics.core.geometry import load_geometry


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('inputs') / 'session'
    write_session(str(path), load_geometry(), seconds=0.5, rate_hz=100.0)
    return path


def _one_line_error(argv, capsys):
    out = io.StringIO()
    code = main(argv, out=out)
    err = capsys.readouterr().err
    assert code == EXIT_INPUT, (code, err)
    assert err.count('\n') == 1 and err.startswith('sinaflex-workspace: error: '), err
    assert 'Traceback' not in err
    return err


@pytest.mark.parametrize('flags, message', [
    (['--start', '30', '--end', '10'], 'the end must come after the start'),
    (['--start', '-1'], '--start'), (['--end', 'nan'], '--end'), (['--start', 'inf'], '--start'),
    (['--max-skew', '-0.1'], '--max-skew'), (['--max-skew', 'inf'], '--max-skew'),
    (['--motor-topic', 'left=/a//b'], 'not a valid ROS name'),
    (['--base-frame', ''], '--base-frame'),
])
def test_bad_replay_options(bag, tmp_path, capsys, flags, message):
    err = _one_line_error(['replay', str(bag), '--out', str(tmp_path / 'r')] + flags, capsys)
    assert message in err
    assert not (tmp_path / 'r' / 'summary.json').exists()


def _folder_with_metadata(tmp_path, bag, content):
    folder = tmp_path / 'b'
    folder.mkdir()
    os.link(bag / 'session_0.mcap', folder / 'session_0.mcap')
    meta = folder / 'metadata.yaml'
    if content == 'directory':
        meta.mkdir()
    else:
        meta.write_bytes(content)
    return folder


@pytest.mark.parametrize('content, message', [
    (b'- 1\n- 2\n', 'no rosbag2_bagfile_information'),
    (b'\xff\xfe\x00bad', 'not UTF-8'),
    ('directory', 'a directory'),
    (b'rosbag2_bagfile_information: {version: 9, storage_identifier: mcap, '
     b'relative_file_paths: [session_0.mcap, session_1.mcap]}\n', 'missing file'),
    (b'rosbag2_bagfile_information: {version: 9, storage_identifier: sqlite3, '
     b'relative_file_paths: [session_0.mcap]}\n', "storage_identifier is 'sqlite3'"),
    (b'rosbag2_bagfile_information: {version: 9, storage_identifier: mcap, '
     b'relative_file_paths: [../../etc/passwd]}\n', 'outside the bag folder'),
    (b'rosbag2_bagfile_information: [1, 2\n', 'not valid YAML'),
])
def test_bad_metadata(bag, tmp_path, capsys, content, message):
    folder = _folder_with_metadata(tmp_path, bag, content)
    err = _one_line_error(['replay', str(folder), '--out', str(tmp_path / 'r')], capsys)
    assert message in err


def test_a_db3_without_metadata(tmp_path, capsys):
    import sqlite3
    db = tmp_path / 'lonely.db3'
    sqlite3.connect(str(db)).execute('create table t (x)').connection.close()
    err = _one_line_error(['replay', str(db), '--out', str(tmp_path / 'r')], capsys)
    assert 'without metadata.yaml' in err
    err = _one_line_error(['replay', str(tmp_path), '--out', str(tmp_path / 'r')], capsys)
    assert 'without metadata.yaml' in err


@pytest.mark.parametrize('flags, message', [
    (['--seconds', 'inf'], '--seconds'), (['--seconds', '0'], '--seconds'),
    (['--rate-hz', '1e9'], '--rate-hz'), (['--rate-hz', 'nan'], '--rate-hz'),
    (['--seconds', '1e6', '--rate-hz', '10000'], 'samples per stream'),
])
def test_bad_synthetic_bag_options(tmp_path, capsys, flags, message):
    err = _one_line_error(['synthetic-bag', str(tmp_path / 'x')] + flags, capsys)
    assert message in err and not (tmp_path / 'x').exists()


def test_synthetic_bag_onto_an_existing_path(tmp_path, capsys):
    err = _one_line_error(['synthetic-bag', str(tmp_path)], capsys)
    assert 'already exists (a directory)' in err
    err = _one_line_error(['synthetic-bag', str(tmp_path / 'no' / 'x.mcap')], capsys)
    assert 'no such directory' in err


def test_an_interrupted_synthetic_bag_leaves_nothing(tmp_path, monkeypatch, capsys):
    from sinaflex_master_analysis.bag import mcap_write
    calls = []

    def interrupt_late(self):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return original(self)
    original = mcap_write.BagWriter._flush_chunk
    monkeypatch.setattr(mcap_write.BagWriter, '_flush_chunk', interrupt_late)
    for name in ('folder', 'one.mcap'):
        calls.clear()
        code = main(['synthetic-bag', str(tmp_path / name), '--seconds', '20',
                     '--rate-hz', '500'], out=io.StringIO())
        assert code == EXIT_INTERRUPTED
        assert os.listdir(tmp_path) == []           # neither the bag nor its temporary
    capsys.readouterr()


def test_a_failing_csv_writer_leaves_no_parts(bag, tmp_path, monkeypatch, capsys):
    from sinaflex_master_analysis.reports import replay as report

    def fail(*args, **kwargs):
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr(report, 'write_csv_part', fail)
    err = _one_line_error(['replay', str(bag), '--out', str(tmp_path / 'r'), '--no-figures'],
                          capsys)
    assert 'samples.csv' in err
    assert not [f for f in os.listdir(tmp_path / 'r') if '.part' in f]
    assert not (tmp_path / 'r' / 'summary.json').exists()


# --- a killed replay ----------------------------------------------------------------------

def _children(pid):
    try:
        out = subprocess.run(['ps', '-o', 'pid=', '--ppid', str(pid)], capture_output=True,
                             text=True).stdout
    except OSError:
        return []
    return [int(p) for p in out.split()]


def _open_files(pids):
    out = []
    for pid in pids:
        try:
            for fd in os.listdir(f'/proc/{pid}/fd'):
                try:
                    out.append(os.readlink(f'/proc/{pid}/fd/{fd}'))
                except OSError:
                    pass
        except OSError:
            pass
    return out


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().split(')')[-1].split()[0] != 'Z'
    except OSError:
        return False


@pytest.fixture(scope='module')
def long_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('long') / 'long'
    write_session(str(path), load_geometry(), seconds=30.0, rate_hz=1000.0,
                  extra_topics=False, keep_written=False)
    return path


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_killed_replay_leaves_no_worker_and_nothing_in_shm(long_bag, tmp_path, sig):
    proc = subprocess.Popen([sys.executable, '-c', 'import sys; from sinaflex_master_analysis.'
                             'cli import main; sys.exit(main())', 'replay', str(long_bag),
                             '--out', str(tmp_path / 'r'), '--no-figures'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    workers, deadline = [], time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        workers = _children(proc.pid)
        if len(workers) >= 2:
            break
        time.sleep(0.005)
    assert len(workers) >= 2, 'the replay never forked its workers'
    # Nothing of the replay lives in /dev/shm: the results come back through anonymous
    # memory files. (Other users' files there are none of this test's business.)
    opened = _open_files([proc.pid] + workers)
    assert not [f for f in opened if f.startswith('/dev/shm')], opened
    proc.send_signal(sig)
    proc.wait(timeout=30)
    err = proc.stderr.read().decode()
    assert 'Traceback' not in err
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not [w for w in workers if _alive(w)]
    assert not (tmp_path / 'r' / 'summary.json').exists()
