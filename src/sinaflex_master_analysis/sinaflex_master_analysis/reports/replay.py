"""The replay report: summary.json, samples.csv/npz, figures, report.html, optional MCAP."""

import os

import numpy as np

from sinaflex_master_kinematics.core.kinematics import HandleModel

from sinaflex_master_analysis.reports.html import (escape, img, page, table, write_json_atomic,
                                                   write_npz, write_text_atomic)
from sinaflex_master_analysis.workspace.sweep import grid_positions, index_statistics, make_grid

VOXEL_M = 0.02


def time_below(t_ns, values, threshold, max_gap_s=0.1):
    """
    Return the seconds spent with ``values`` below ``threshold``.

    Each sample holds until the next; gaps longer than max_gap_s count as max_gap_s.
    """
    if len(t_ns) < 2:
        return 0.0
    dt = np.minimum(np.diff(t_ns) / 1e9, max_gap_s)
    return float(np.sum(dt[values[:-1] < threshold]))


def voxel_ids(points_m, size=VOXEL_M):
    """Integer voxel keys of points [m]."""
    v = np.floor(points_m / size).astype(np.int64)
    return (v[:, 0] * 1_000_003 + v[:, 1]) * 1_000_003 + v[:, 2]


def coverage(model: HandleModel, p_ee_m):
    """Fraction of the reachable workspace (voxels of the default sweep) visited."""
    reachable_pts, _ = grid_positions(model, make_grid(model.geometry))
    reachable = np.unique(voxel_ids(reachable_pts))
    visited = np.unique(voxel_ids(p_ee_m)) if len(p_ee_m) else np.zeros(0, np.int64)
    inside = np.intersect1d(visited, reachable)
    return {'voxel_m': VOXEL_M, 'reachable_voxels': int(reachable.size),
            'visited_voxels': int(visited.size), 'visited_reachable_voxels': int(inside.size),
            'fraction': float(inside.size / max(reachable.size, 1))}, reachable_pts


def stats(v):
    """min/mean/max/quantiles of an index (the sweep's statistics, named for a session)."""
    if len(v) == 0:
        return None
    s = index_statistics(v)
    return {'min': s['min'], 'mean': s['gci'], 'max': s['max'], 'quantiles': s['quantiles']}


SAMPLE_COLUMNS = ('t_s', 'theta1', 'theta2', 'theta3', 'yaw', 'pitch', 'roll', 'gripper',
                  'ee_x_m', 'ee_y_m', 'ee_z_m', 'manipulability', 'translational',
                  'rotational', 'sigma_min', 'within_limits')


def sample_table(hr):
    """(N, 16) float table of one handle's samples, in SAMPLE_COLUMNS order."""
    return np.column_stack([hr.t_ns / 1e9, hr.q, hr.gripper, hr.p_ee_m,
                            hr.indices['manipulability'], hr.indices['translational'],
                            hr.indices['rotational'], hr.indices['sigma_min'],
                            hr.within_limits.astype(float)])


CSV_ROW_FORMAT = '%.6f' + ',%.9g' * 14 + ',%d'    # t_s to 1 us; full precision: samples.npz


class SamplesCsv:
    """
    Write samples.csv from one part per handle, each formatted by a forked process.

    :func:`write_csv_part` runs while the parent writes the NPZ, the figures and the report;
    ``finish()`` waits and assembles the parts under one header. ``fork=False`` writes each
    part in this process (a fleet task: the cluster's worker, a daemonic process).
    """

    def __init__(self, out_dir, fork=True):
        self.path = os.path.join(out_dir, 'samples.csv')
        self.fork = fork
        self._procs = []

    def part_path(self, k):
        """Where the k-th handle's rows go."""
        return f'{self.path}.part{k}'

    def start(self, k, handle, hr):
        """Fork the writer of the k-th handle's rows (sequentially where there is no fork)."""
        import multiprocessing
        if len(hr.t_ns) == 0:
            return
        if not self.fork or 'fork' not in multiprocessing.get_all_start_methods():
            write_csv_part(self.part_path(k), handle, hr)
            return
        proc = multiprocessing.get_context('fork').Process(
            target=_write_csv_part_child, args=(os.getpid(), self.part_path(k), handle, hr),
            daemon=True)
        proc.start()
        self._procs.append(proc)

    def finish(self, parts):
        """
        Wait for the writers; concatenate the parts under the header; remove them.

        Parts 0..parts-1 are taken, those that were written.
        """
        import shutil
        for proc in self._procs:
            proc.join()
        if any(p.exitcode != 0 for p in self._procs):
            for k in range(parts):
                if os.path.exists(self.part_path(k)):
                    os.remove(self.part_path(k))
            raise OSError(f'writing {self.path} failed')
        with open(self.path + '.tmp', 'w', encoding='utf-8') as out:
            out.write('handle,' + ','.join(SAMPLE_COLUMNS) + '\n')
            out.flush()
            for k in range(parts):
                if not os.path.exists(self.part_path(k)):
                    continue
                with open(self.part_path(k), 'r', encoding='utf-8') as part:
                    shutil.copyfileobj(part, out, 1 << 20)
                os.remove(self.part_path(k))
        os.replace(self.path + '.tmp', self.path)


def _write_csv_part_child(parent_pid, path, handle, hr):
    # A forked writer dies with the replay (SIGKILL included): no orphan keeps writing.
    from sinaflex_master_analysis.replay.workers import die_with_parent
    die_with_parent(parent_pid)
    write_csv_part(path, handle, hr)


def write_csv_part(path, handle, hr, block=4096):
    """
    Write one handle's rows of samples.csv.

    Formatting floats is the slowest part of a long replay (~0.2 us a value at 9 digits, 0.4
    at 17): one ``%`` per block of rows.
    """
    table_ = sample_table(hr)
    row = handle + ',' + CSV_ROW_FORMAT + '\n'
    with open(path, 'w', encoding='utf-8') as f:
        for i in range(0, len(table_), block):
            rows = table_[i:i + block]
            f.write((row * len(rows)) % tuple(rows.ravel().tolist()))


def write_samples_npz(out_dir, handles):
    """samples.npz: every per-sample array of every handle (full precision)."""
    arrays = {}
    for h, hr in handles.items():
        arrays.update({f'{h}_t_ns': hr.t_ns, f'{h}_q': hr.q, f'{h}_gripper': hr.gripper,
                       f'{h}_p_ee_m': hr.p_ee_m, f'{h}_p_rcm_m': hr.p_rcm_m,
                       f'{h}_within_limits': hr.within_limits})
        arrays.update({f'{h}_{k}': v for k, v in hr.indices.items()})
    write_npz(os.path.join(out_dir, 'samples.npz'), compressed=False, **arrays)


def interactive_views(handles, warning_index, threshold, prefix='rp'):
    """
    Build the replay's interactive views; return (FigureSet, [(heading, markup)]).

    The dexterity timeline (zoomable, the spans below the threshold shaded) and the hand
    paths in 3-D, linked: the cursor on each path follows the time under the mouse.
    """
    from sinaflex_master_analysis.reports import interactive
    figs = interactive.FigureSet(prefix)
    live = {h: hr for h, hr in handles.items() if len(hr.t_ns)}
    if not live:
        return figs, []
    t0 = min(int(hr.t_ns[0]) for hr in live.values())
    series = {h: {'t_s': (hr.t_ns - t0) / 1e9, 'p_ee_m': hr.p_ee_m,
                  'manipulability': hr.indices['manipulability'],
                  'warning': hr.indices[warning_index]} for h, hr in live.items()}
    body = interactive.replay_views(series, warning_index, threshold, figs)
    return figs, [('Interactive: dexterity over time and the hand paths', body)]


def _clouds(summary, handles):
    """Each handle's reachable positions: ``_clouds`` (handle -> array) or one ``_cloud``."""
    clouds = summary.pop('_clouds', None)
    cloud = summary.pop('_cloud', None)
    if clouds is None and cloud is not None:
        clouds = {h: cloud for h in handles}
    return clouds


def write_report(out_dir, summary, handles, warning_index, threshold, figures=True,
                 before_summary=None, t_start=None, interactive=True):
    """
    Write the figures and report.html, then ``before_summary()``, then summary.json last.

    ``before_summary`` is the CSV writer's finish.

    ``summary['_clouds']``: handle -> its reachable positions [m] (the coverage figure's grey
    cells; removed from the summary).
    """
    pngs = {}
    clouds = _clouds(summary, handles)
    if figures and any(len(hr.t_ns) for hr in handles.values()):
        # matplotlib: half a second of start-up, only for figures.
        from sinaflex_master_analysis.reports import plots
        t0 = min(int(hr.t_ns[0]) for hr in handles.values() if len(hr.t_ns))
        pngs['timeline.png'] = plots.replay_timeline(
            {h: ((hr.t_ns - t0) / 1e9, hr.indices['manipulability'], hr.indices[warning_index])
             for h, hr in handles.items()},
            warning_index, threshold, os.path.join(out_dir, 'timeline.png'))
        pngs['paths.png'] = plots.replay_paths(
            {h: hr.p_ee_m for h, hr in handles.items()}, clouds,
            os.path.join(out_dir, 'paths.png'))
        pngs['coverage.png'] = plots.replay_coverage(
            clouds, {h: hr.p_ee_m for h, hr in handles.items()}, VOXEL_M,
            os.path.join(out_dir, 'coverage.png'))
        pngs['histograms.png'] = plots.replay_histograms(
            {h: hr.indices for h, hr in handles.items()}, os.path.join(out_dir,
                                                                       'histograms.png'))
    figs, views = (interactive_views(handles, warning_index, threshold) if interactive
                   else (None, []))
    write_text_atomic(os.path.join(out_dir, 'report.html'),
                      render_html(summary, pngs, views, figs.head() if figs else '',
                                  figs.tail() if figs else ''))
    if before_summary is not None:
        before_summary()
    if t_start is not None:
        import time
        summary['elapsed_s'] = time.perf_counter() - t_start
    write_json_atomic(os.path.join(out_dir, 'summary.json'), summary)


def render_html(s, pngs, views=(), head='', tail=''):
    """Build the replay page: tables, interactive ``views``, images as data URIs."""
    rows = []
    for h, d in s['handles'].items():
        m = d['manipulability'] or {}
        t = d['translational'] or {}
        rows.append((h, d['paired_samples'], f"{m.get('mean', float('nan')):.4f}",
                     f"{t.get('mean', float('nan')):.4f}", f"{t.get('min', float('nan')):.4f}",
                     f"{d['time_below_warning_s']:.2f}",
                     f"{100 * d['coverage']['fraction']:.1f} %",
                     ', '.join(f'{k} {v}' for k, v in d['rejected'].items()) or 'none'))
    topics = [(t, n) for t, n in s['messages_read_per_topic'].items()]
    sections = [
        ('Bag', f"<p>{escape(s['bag'])}: {s['duration_s']:.2f} s, "
                f"{sum(s['messages_read_per_topic'].values()):,} messages read; replay "
                f"{s['elapsed_s']:.2f} s.</p>"
         + (f"<p class='bad'>Damaged at byte {s['damage']['offset']:,} "
            f"({escape(s['damage']['reason'])}); everything before it was read "
            f"({s['damage']['messages_recovered']:,} messages).</p>" if s.get('damage')
            else '')
         + table(('topic', 'messages'), topics)),
        ('Dexterity per handle', table(
            ('handle', 'paired samples', 'mean manipulability (full J)', 'mean translational',
             'min translational', f"time below {s['warning']['threshold']} "
             f"({s['warning']['index']}) [s]", 'workspace visited', 'rejected'), rows)),
    ]
    if s.get('recorded_comparison'):
        crow = [(h, c['recorded_messages'], c['matched_by_stamp'],
                 f"{max(c['max_abs_difference'].values()):.3g}",
                 'yes' if c['same_numbers'] else 'NO')
                for h, c in s['recorded_comparison'].items()]
        sections.append(('Recorded vs recomputed kinematics', table(
            ('handle', 'recorded', 'matched', 'max |difference|', 'same numbers'), crow)))
    sections.extend(views)
    for name, title in (('timeline.png', 'Manipulability over time (warnings shaded)'),
                        ('paths.png', 'Hand paths over the workspace'),
                        ('coverage.png', 'Workspace coverage'),
                        ('histograms.png', 'Histograms')):
        if name in pngs:
            sections.append((title, img(pngs[name], title)))
    return page('Sinaflex master console: session replay', sections, head, tail)
