"""The design study on the cluster: one task per configuration, rows in table order."""

from sinaflex_master_analysis.jobs.cluster import (client_description, progress_bar, run_tasks,
                                                   workers_that_computed)
from sinaflex_master_analysis.workspace.study import evaluate_configuration


def run_study(client, configs, keys, handle, counts, index, roll_count=0,
              characteristic_length_m=1.0, on_result=None):
    """
    Sweep every configuration ((values, geometry) from study_configurations) on ``client``.

    Returns (rows in the order of ``configs``, each with its ``worker``; run description
    with ``scheduler`` and ``workers``).
    """
    tasks = [(f'study-config-{k:05d}',
              (g.to_dict(), handle, tuple(counts), index, roll_count, characteristic_length_m))
             for k, (_, g) in enumerate(configs)]
    with progress_bar(len(tasks), 'study', 'config', client) as bar:
        results = run_tasks(client, evaluate_configuration, tasks, bar=bar,
                            on_result=on_result)
    rows = []
    for (name, _), (values, _) in zip(tasks, configs):
        r = results[name]
        rows.append({**dict(zip(keys, values)), **r.value, 'worker': r.worker})
    run = {'scheduler': client_description(client)['scheduler'],
           'workers': workers_that_computed(results)}
    return rows, run
