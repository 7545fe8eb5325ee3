"""The workspace report: summary.json, points.npz, figures and a self-contained report.html."""

import html
import os
import time

import numpy as np
import yaml

from sinaflex_master_analysis.reports import plots
from sinaflex_master_analysis.workspace.ceiling import ANALYTIC_BOUND
from sinaflex_master_analysis.reports.html import (Markup, escape, img, page, table,
                                                   write_json_atomic, write_npz,
                                                   write_text_atomic)
from sinaflex_master_analysis.workspace.sweep import (READINGS, index_tables, valid_pairs,
                                                      envelope, index_statistics)

PAPER = {'points': 508_200, 'extent_mm': [574.0, 484.0, 560.0], 'gci': 0.44,
         'index_range': [0.1, 0.9], 'fraction_above_0_44': 0.5}
# Best inverse condition numbers found by tools/dexterity_ceiling.py (100 starts, seed 0):
# the superset of eq (8)'s structure, and the handle itself (which tops out at sqrt(2) - 1);
# see docs/workspace.md.
NUMERICAL_CEILING = {'superset': 0.4365, 'handle': 0.4142}

INDEX_LABELS = {
    'manipulability': 'I2 = 1/cond of the full 6x6 RCM Jacobian (paper eq 6)',
    'translational': 'I2 of J_v alone (3x3 linear block, unit-free)',
    'rotational': 'I2 of J_w alone (3x6 angular block, unit-free)',
    'yoshikawa': 'sqrt(det(J J^T)) of the full RCM Jacobian',
    'manipulability_ee': 'I2 = 1/cond of the full 6x6 Jacobian at the EE point',
}
UNIT_LENGTHS = (('m', 1.0), ('cm', 0.01), ('mm', 0.001))


def reading_statistics(model, grid, characteristic_length_m, sweep_readings=None):
    """
    Return statistics of every reading over the valid grid, and of the full-J index per unit.

    Every valid (theta2, theta3) pair appears with the same multiplicity (n_theta1 x n_roll),
    so statistics over the distinct (theta2, theta3, yaw, pitch) entries equal those over the
    grid points exactly.
    """
    valid = valid_pairs(model.geometry, grid)
    if sweep_readings is not None:
        out = {name: index_statistics(v) for name, v in sweep_readings.items()
               if name != 'yoshikawa'}
    else:
        out = {name: index_statistics(t[valid]) for name, t in
               index_tables(model, grid, characteristic_length_m).items()
               if name != 'yoshikawa'}
    by_unit = {}
    for unit, length in UNIT_LENGTHS:
        if length == characteristic_length_m and sweep_readings is not None:
            by_unit[unit] = {k: out[k] for k in ('manipulability', 'manipulability_ee')}
            continue
        t = index_tables(model, grid, length)
        by_unit[unit] = {'manipulability': index_statistics(t['manipulability'][valid]),
                         'manipulability_ee': index_statistics(t['manipulability_ee'][valid])}
    natural = model.geometry.upper_arm_length_m
    t = index_tables(model, grid, natural)
    by_unit[f'L1 = {natural:.4f} m'] = {
        'manipulability': index_statistics(t['manipulability'][valid]),
        'manipulability_ee': index_statistics(t['manipulability_ee'][valid])}
    return out, by_unit


def matching_reading(readings):
    """Return the reading whose statistics come closest to the paper's numbers."""
    def distance(s):
        return (abs(s['gci'] - PAPER['gci']) / 0.02
                + abs(s['max'] - 0.9) / 0.1 + max(0.0, 0.5 - s['fraction_above_0_44']) / 0.05)
    return min(readings, key=lambda k: distance(readings[k]))


def build_summary(model, grid, result, index, readings, by_unit, elapsed):
    """Return the summary.json content."""
    stats = index_statistics(result.readings[index])
    env = envelope(result.p_ee_m)
    g = model.geometry
    match = matching_reading(readings)
    return {
        'handle': model.name,
        'points': int(result.q.shape[0]),
        'removed_by_interference': result.removed_by_interference,
        'grid': grid.describe(),
        'grid_counts': list(grid.counts),
        'extent_mm': env['extent_mm'],
        'bounding_box_m': env['bounding_box_m'],
        'rcm_extent_mm': envelope(result.p_rcm_m)['extent_mm'],
        'index': index,
        'index_definition': INDEX_LABELS[index],
        'units': {'length': 'm', 'angle': 'rad',
                  'characteristic_length_m': result.characteristic_length_m},
        'gci': stats['gci'],
        'manipulability': stats,
        'fraction_above_0_44': stats['fraction_above_0_44'],
        'readings': readings,
        'full_jacobian_index_by_length_unit': by_unit,
        'reading_matching_the_paper': match,
        'paper': PAPER,
        'ceiling': {'analytic_bound': ANALYTIC_BOUND, 'numerical': NUMERICAL_CEILING,
                    'observed_max_full_jacobian': readings['manipulability']['max']},
        'geometry': g.to_dict(),
        'geometry_sha256': g.sha256(),
        'geometry_source': g.source,
        'elapsed_s': elapsed,
    }


def _status(ok):
    return Markup('<span class="ok">yes</span>' if ok else '<span class="bad">no</span>')


def interactive_views(result, index, label, handle):
    """
    Build the interactive workspace views; return (FigureSet, [(heading, markup)]).

    The EE and RCM clouds (rotatable, coloured by a selectable index, hover: joints and
    indices) and the iso-index planes with a slider for the plane offset.
    """
    from sinaflex_master_analysis.reports import interactive
    figs = interactive.FigureSet('ws')
    readings = {k: result.readings[k] for k in interactive.INDEX_NAMES if k in result.readings}
    colour_by = index if index in readings else 'translational'
    fig, how = interactive.workspace_clouds(
        result.q, [('EE', result.p_ee_m), ('RCM', result.p_rcm_m)], readings,
        f'EE and RCM workspace, {handle} handle', paper_extent_mm=PAPER['extent_mm'],
        colour_by=colour_by)
    sections = [('Interactive: the workspace in 3-D', figs.figure(fig, 660) + Markup(
        '<p class="note">Drag to turn, scroll to zoom, hover a point for its joints and '
        'indices; the menu picks the colouring index; click "RCM points" in the legend for '
        f'the RCM cloud. {escape(how)}</p>'))]
    fig, how = interactive.iso_planes(result.p_ee_m, result.readings[index], label)
    sections.append(('Interactive: iso-index planes (Fig 5)',
                     figs.figure(fig, 520)
                     + Markup(f'<p class="note">{escape(how)}</p>')))
    return figs, sections


# Files write_report writes with figures (each reported to ``step`` once written).
REPORT_STEPS = 8


def write_report(out_dir, model, grid, result, index, readings, by_unit, t_start,
                 make_figures=True, step=None, interactive=True):
    """
    Write points.npz, figures and report.html, then summary.json last (atomically).

    ``step(name)`` is called after each file (REPORT_STEPS with figures, 3 without), and
    once more after the interactive views (``interactive``: the plotly views on the page).
    """
    step = step or (lambda name: None)
    t_compute = result.elapsed_s
    values = result.readings[index]
    write_npz(os.path.join(out_dir, 'points.npz'), q=result.q,
              joint_names=np.array(['theta1', 'theta2', 'theta3', 'yaw', 'pitch', 'roll']
                                   [:result.q.shape[1]]),
              p_ee_m=result.p_ee_m, p_rcm_m=result.p_rcm_m,
              **{f'index_{k}': v for k, v in result.readings.items()})
    step('points.npz')
    stats = index_statistics(values)
    figures = {}
    if make_figures:
        label = index if index != 'manipulability' else 'manipulability (full J)'
        figures['fig3_workspace.png'] = plots.workspace_cloud(
            result.p_ee_m, f'EE workspace, {model.name} handle ({len(values):,} points)',
            os.path.join(out_dir, 'fig3_workspace.png'))
        step('fig3_workspace.png')
        figures['fig4_index_cloud.png'] = plots.index_cloud(
            result.p_ee_m, values, label, f'{label} over the workspace',
            os.path.join(out_dir, 'fig4_index_cloud.png'))
        step('fig4_index_cloud.png')
        figures['fig5_iso_planes.png'] = plots.iso_planes(
            result.p_ee_m, values, label, os.path.join(out_dir, 'fig5_iso_planes.png'))
        step('fig5_iso_planes.png')
        figures['histogram.png'] = plots.histogram(
            values, label, stats['gci'], os.path.join(out_dir, 'histogram.png'))
        step('histogram.png')
        full = result.readings['manipulability']
        figures['histogram_full_jacobian.png'] = plots.histogram(
            full, 'manipulability of the full 6x6 J (metres)', float(full.mean()),
            os.path.join(out_dir, 'histogram_full_jacobian.png'))
        step('histogram_full_jacobian.png')
    elapsed = {'compute': t_compute, 'total': time.perf_counter() - t_start}
    summary = build_summary(model, grid, result, index, readings, by_unit, elapsed)
    figs, views = None, []
    if interactive:
        label = index if index != 'manipulability' else 'manipulability (full J)'
        figs, views = interactive_views(result, index, label, model.name)
        step('interactive views')
    write_text_atomic(os.path.join(out_dir, 'report.html'),
                      render_html(summary, figures, views, figs.head() if figs else '',
                                  figs.tail() if figs else ''))
    step('report.html')
    summary['elapsed_s']['total'] = time.perf_counter() - t_start
    write_json_atomic(os.path.join(out_dir, 'summary.json'), summary)
    step('summary.json')
    return summary


def render_html(s, figures, views=(), head='', tail=''):
    """Build the report page: tables, interactive ``views``, images as data URIs."""
    ext = s['extent_mm']
    paper = s['paper']
    r = s['readings']
    m = s['reading_matching_the_paper']
    rows = [
        ('points', f"{paper['points']:,}", f"{s['points']:,}",
         _status(abs(s['points'] / paper['points'] - 1) <= 0.01)),
    ]
    for k, axis in enumerate('xyz'):
        rows.append((f'envelope {axis} [mm]', paper['extent_mm'][k], round(ext[k], 1),
                     _status(abs(ext[k] / paper['extent_mm'][k] - 1) <= 0.05)))
    rows += [
        (f'GCI ({s["index"]})', paper['gci'], round(s['gci'], 4),
         _status(abs(s['gci'] - paper['gci']) <= 0.02)),
        ('index range', '0.1 to 0.9', f"{s['manipulability']['min']:.3f} to "
         f"{s['manipulability']['max']:.3f} (p05 {s['manipulability']['quantiles']['p05']:.3f},"
         f" p95 {s['manipulability']['quantiles']['p95']:.3f})", ''),
        ('fraction above 0.44', '> 50 %', f"{100 * s['fraction_above_0_44']:.1f} %",
         _status(s['fraction_above_0_44'] > 0.5)),
    ]
    readings_rows = [(name, INDEX_LABELS[name], round(v['gci'], 4), round(v['min'], 4),
                      round(v['max'], 4), f"{100 * v['fraction_above_0_44']:.1f} %")
                     for name, v in r.items()]
    unit_rows = []
    for unit, v in s['full_jacobian_index_by_length_unit'].items():
        for name, st in v.items():
            unit_rows.append((unit, name, round(st['gci'], 4), round(st['min'], 4),
                              round(st['max'], 4), f"{100 * st['fraction_above_0_44']:.1f} %"))
    ceiling = s['ceiling']
    sections = [
        ('Paper vs this sweep', table(('quantity', 'paper', 'ours', 'within tolerance'), rows)
         + f"<p>Handle <b>{escape(s['handle'])}</b>, index <b>{html.escape(s['index'])}</b>: "
           f"{html.escape(s['index_definition'])}. Points removed by the interference rule: "
           f"{s['removed_by_interference']:,}. Compute {s['elapsed_s']['compute']:.2f} s.</p>"),
        ('Which reading reproduces the paper', (
            f"<p>The reading closest to the paper's numbers is <b>{html.escape(m)}</b>.</p>"
            + table(('reading', 'definition', 'GCI', 'min', 'max', 'above 0.44'),
                    readings_rows)
            + '<p>The paper\'s own definition, I2 = 1/cond of the 6x6 Jacobian of eq (8), '
              'cannot give its numbers: every angular column of that Jacobian is a unit '
              'vector (or zero), which caps I2 for <i>any</i> link lengths, length unit and '
              f'mounting. An analytic bound gives I2 &le; {ceiling["analytic_bound"]:.4f}; a '
              'multi-start optimisation over a superset of such Jacobians and over the handle '
              f'itself finds at most {ceiling["numerical"]["superset"]:.4f} '
              '(docs/workspace.md). A maximum of 0.9 is therefore impossible, and a GCI '
              '(a mean over the whole workspace) of 0.44 would need every point at the '
              'ceiling. This sweep\'s full-J maximum is '
              f'{ceiling["observed_max_full_jacobian"]:.4f}. The translational index (cond '
              'of J_v, which is also free of the unit problem) spans 0.1 to 0.9 and, with '
              'this geometry, has the paper\'s GCI and fraction: the paper\'s numbers must '
              'come from J_v (or an equivalent position-only Jacobian).</p>')),
        ('The full-J index depends on the length unit', (
            '<p>Dividing the linear rows by a length changes the full-J index; the block '
            'indices do not change. The paper names no unit.</p>'
            + table(('length unit', 'reading', 'GCI', 'min', 'max', 'above 0.44'),
                    unit_rows))),
    ]
    sections.extend(views)
    for name, alt in (('fig3_workspace.png', 'Fig 3: workspace point cloud'),
                      ('fig4_index_cloud.png', 'Fig 4: index over the workspace'),
                      ('fig5_iso_planes.png', 'Fig 5: iso-index points in three planes'),
                      ('histogram.png', 'Histogram of the index with the GCI'),
                      ('histogram_full_jacobian.png', 'Histogram of the full-J index')):
        if name in figures:
            sections.append((alt, img(figures[name], alt)))
    grid_rows = [(j, d['count'], round(d['min_rad'], 4), round(d['max_rad'], 4))
                 for j, d in s['grid'].items()]
    sections.append(('Grid', table(('joint', 'values', 'min [rad]', 'max [rad]'), grid_rows)))
    sections.append(('Geometry', f"<p>sha256 {s['geometry_sha256'][:16]}, from "
                                 f"{html.escape(str(s['geometry_source']))}</p><pre>"
                     + html.escape(yaml.safe_dump(s['geometry'], sort_keys=False))
                     + '</pre>'))
    return page('Sinaflex master handle: workspace and dexterity', sections, head, tail)


__all__ = ['reading_statistics', 'write_report', 'build_summary', 'PAPER', 'READINGS']
