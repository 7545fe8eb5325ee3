"""The design optimisation on the cluster: each batch of candidates as parallel tasks."""

from sinaflex_master_analysis.jobs.cluster import (client_description, progress_bar, run_tasks,
                                                   workers_that_computed)
from sinaflex_master_analysis.workspace.optimize import evaluate_candidate, optimize


def run_optimize(client, space, base_geometry, budget, seed, batch_size, handle, counts,
                 previous=(), previous_default=None, on_batch=None):
    """
    Search ``space`` on ``client``; evaluate the base design once beside it.

    Returns (evaluations in trial order, the base design's evaluation, run description:
    ``scheduler``, ``workers``, ``evaluated`` in this call, and the optuna study).
    ``on_batch(evaluations, default, n_new)`` after every batch (to record the state).
    """
    base = base_geometry.to_dict()
    constraints = space.constraints
    computed = {}
    default = dict(previous_default) if previous_default else None
    bar = progress_bar(budget, 'optimize', 'design', client)
    bar.update(len([e for e in previous if e['number'] < budget]))

    def evaluate_batch(todo):
        nonlocal default
        tasks = [(f'candidate-{n:06d}', (base, params, constraints, handle, tuple(counts)))
                 for n, params in todo]
        if default is None:
            tasks.append(('candidate-default', (base, {}, constraints, handle, tuple(counts))))
        results = run_tasks(client, evaluate_candidate, tasks,
                            on_result=lambda name, r: bar.update(name != 'candidate-default'))
        computed.update(results)
        if default is None:
            r = results.pop('candidate-default')
            default = {**r.value, 'worker': r.worker}
        return {n: {**results[f'candidate-{n:06d}'].value,
                    'worker': results[f'candidate-{n:06d}'].worker} for n, _ in todo}

    def batch_done(evaluations, n_new):
        if on_batch is not None:
            on_batch(evaluations, default, n_new)
    try:
        evaluations, n_new, study = optimize(space, budget, seed, batch_size, evaluate_batch,
                                             previous, batch_done)
    finally:
        bar.close()
    if default is None:     # a resumed run that needed no batch
        r = run_tasks(client, evaluate_candidate,
                      [('candidate-default', (base, {}, constraints, handle, tuple(counts)))])
        default = {**r['candidate-default'].value, 'worker': r['candidate-default'].worker}
    run = {'scheduler': client_description(client)['scheduler'],
           'workers': workers_that_computed(computed), 'evaluated': n_new, 'study': study}
    return evaluations, default, run
