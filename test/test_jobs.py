"""The Dask layer against a real ``dask scheduler`` and two ``dask worker`` processes."""

import io
import json
import os
import signal

import pytest

from sinaflex_master_analysis.cli import main
from sinaflex_master_analysis.jobs.cluster import open_client, run_tasks
from sinaflex_master_analysis.jobs.study import run_study
from sinaflex_master_analysis.workspace.study import (evaluate_configuration, parse_vary,
                                                      study_configurations)
from sinaflex_master_kinematics.core.geometry import load_geometry

GRID = ['--grid', '3', '5', '5', '4', '4']
VARY = ['--vary', 'links.upper_arm_length_m=0.15:0.25:3', '--vary', 'links.r_ee_m=0.08:0.12:2']


def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def strip_worker(rows):
    return [{k: v for k, v in r.items() if k != 'worker'} for r in rows]


def direct_rows(grid_counts, varies, index='translational', length=1.0):
    """Compute the study in this process, one configuration after the other (no Dask)."""
    configs = study_configurations(load_geometry(), [parse_vary(v) for v in varies])
    keys = [parse_vary(v)[0] for v in varies]
    return [{**dict(zip(keys, values)),
             **evaluate_configuration(g.to_dict(), 'right', grid_counts, index, 0, length)}
            for values, g in configs]


def test_study_on_the_cluster_equals_the_local_run_and_the_direct_one(cluster, tmp_path):
    workers = set(cluster.worker_addresses().values())
    code, text = run(['study', *VARY, *GRID, '--scheduler', cluster.address,
                      '--out', str(tmp_path / 'remote')])
    assert code == 0, text
    remote = json.loads((tmp_path / 'remote' / 'study.json').read_text())
    assert remote['scheduler'] == cluster.address
    assert set(remote['workers']) <= workers and remote['workers']
    assert all(r['worker'] in workers for r in remote['rows'])
    code, _ = run(['study', *VARY, *GRID, '--workers', '1', '--out', str(tmp_path / 'local')])
    assert code == 0
    local = json.loads((tmp_path / 'local' / 'study.json').read_text())
    assert local['scheduler'] != cluster.address and len(local['workers']) == 1
    assert strip_worker(remote['rows']) == strip_worker(local['rows'])
    direct = json.loads(json.dumps(direct_rows([3, 5, 5, 4, 4], [VARY[1], VARY[3]])))
    assert strip_worker(remote['rows']) == direct
    # Table order is the configurations' order (first key slowest), whoever finished first.
    assert [(r['links.upper_arm_length_m'], r['links.r_ee_m']) for r in remote['rows']] == \
        [(a, b) for a in (0.15, 0.2, 0.25) for b in (0.08, 0.12)]


def test_environment_variable_selects_the_scheduler(cluster, tmp_path, monkeypatch):
    monkeypatch.setenv('DASK_SCHEDULER_ADDRESS', cluster.address)
    code, _ = run(['study', '--vary', 'links.r_ee_m=0.08:0.12:2', *GRID,
                   '--out', str(tmp_path)])
    assert code == 0
    assert json.loads((tmp_path / 'study.json').read_text())['scheduler'] == cluster.address


def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    import dask
    with dask.config.set({'distributed.comm.timeouts.connect': '1s'}):
        code, _ = run(['study', '--vary', 'links.r_ee_m=0.08:0.12:2', *GRID,
                       '--scheduler', 'tcp://127.0.0.1:9', '--out', str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 3 and 'cannot reach the Dask scheduler' in err
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err


def test_a_worker_killed_mid_run_loses_and_duplicates_nothing(cluster, tmp_path):
    varies = ['links.upper_arm_length_m=0.14:0.26:10']
    configs = study_configurations(load_geometry(), [parse_vary(v) for v in varies])
    grid = (5, 7, 7, 6, 6)
    by_name = cluster.worker_addresses()
    victim = cluster.workers[1]
    victim_address = by_name['w1']
    finished = []

    def kill_after_the_first(name, result):
        finished.append((name, result.worker))
        if len(finished) == 2:
            os.killpg(victim.pid, signal.SIGKILL)
    with open_client(cluster.address) as client:
        rows, info = run_study(client, configs, ['links.upper_arm_length_m'], 'right', grid,
                               'translational', on_result=kill_after_the_first)
    assert victim.wait(10) == -signal.SIGKILL
    names = [n for n, _ in finished]
    assert len(names) == len(set(names)) == len(configs) == len(rows)
    expected = json.loads(json.dumps(direct_rows(list(grid), varies)))
    assert json.loads(json.dumps(strip_worker(rows))) == expected
    # After the kill (one result may have been on its way), the survivor computed the rest.
    after = [w for _, w in finished[3:]]
    assert after and victim_address not in after
    assert sum(r['worker'] == victim_address for r in rows) <= 3
    cluster.start_worker()       # restore two workers for the tests after this one
    cluster.wait_for_workers(2)


def test_run_tasks_keys_results_by_name_and_reraises_errors(cluster):
    with open_client(cluster.address) as client:
        results = run_tasks(client, pow, [(f'p{k}', (2, k)) for k in range(8)])
        assert {n: r.value for n, r in results.items()} == {f'p{k}': 2 ** k for k in range(8)}
        with pytest.raises(ValueError, match='unique'):
            run_tasks(client, pow, [('a', (1, 1)), ('a', (1, 2))])
        with pytest.raises(ZeroDivisionError):
            run_tasks(client, divmod, [('bad', (1, 0))])
