"""Fleet replay on the cluster: one task per bag, each writing its own folder."""

import dataclasses
import os

from sinaflex_master_analysis.jobs.cluster import (client_description, progress_bar, run_tasks,
                                                   workers_that_computed)


def replay_task(replay_fn, bag, out_dir, options):
    """
    Replay one bag with ``replay_fn(bag, out_dir, options)`` (the single replay's function).

    Returns the session's row: ``status`` ok / damaged / error, the summary as written
    (without its in-memory extras) or the one-line error. A bag that cannot be replayed
    never stops the others.
    """
    try:
        summary = replay_fn(bag, out_dir, options)
    except Exception as exc:  # noqa: BLE001 - any failure of one bag is that bag's row
        return {'status': 'error', 'error': str(exc).splitlines()[0] if str(exc) else
                type(exc).__name__, 'summary': None}
    summary = {k: v for k, v in summary.items() if not k.startswith('_')}
    return {'status': 'damaged' if summary.get('damage') else 'ok', 'error': None,
            'summary': summary}


def run_fleet(client, replay_fn, sessions, out_root, options):
    """
    Replay every (name, bag) of ``sessions`` into ``out_root/name`` on ``client``.

    Returns (rows in the order of ``sessions``, run description: ``scheduler``,
    ``workers``). Each bag is replayed in its worker's own process (its handles one after
    the other): the cluster's workers are the parallelism, and a worker under a nanny is a
    daemonic process, which may not fork.
    """
    options = dataclasses.replace(options, handle_processes=1)
    tasks = [(f'replay-{k:05d}', (replay_fn, bag, os.path.join(out_root, name), options))
             for k, (name, bag) in enumerate(sessions)]
    with progress_bar(len(tasks), 'fleet replay', 'bag', client) as bar:
        results = run_tasks(client, replay_task, tasks, bar=bar)
    rows = []
    for (task, _), (name, bag) in zip(tasks, sessions):
        r = results[task]
        rows.append({'name': name, 'bag': os.path.abspath(bag),
                     'out_dir': os.path.join(out_root, name), **r.value, 'worker': r.worker})
    return rows, {'scheduler': client_description(client)['scheduler'],
                  'workers': workers_that_computed(results)}
