"""
The fleet form of ``replay``: several bags, one task each on a Dask cluster.

``replay BAG [BAG ...]`` with more than one bag (files, rosbag2 folders, folders holding bags,
globs) replays each into ``--out/<bag name>/`` exactly as a single replay writes it (the same
function, ``replay_bag``), then compares the sessions in ``--out/fleet.json`` and
``--out/report.html``.
"""

import glob
import os
import sys

from sinaflex_master_analysis.cli.cluster import open_cluster
from sinaflex_master_analysis.cli.common import EXIT_DAMAGED, InputError, output_folder

BAG_SUFFIXES = ('.mcap', '.db3')
MAX_BAGS = 100_000


def _is_bag(path):
    # A folder with any metadata.yaml entry is one bag (a bad metadata.yaml is then that bag's
    # error, exit 3), never a folder of bags. A lone .db3 needs its metadata.yaml: inside a
    # folder it is that folder's error, not a fleet of one.
    return (os.path.isfile(path) and path.endswith('.mcap')) or (
        os.path.isdir(path) and os.path.lexists(os.path.join(path, 'metadata.yaml')))


def expand_bags(items):
    """
    Return the bags the arguments name, in order, and whether they make a fleet.

    An argument is a bag (file or rosbag2 folder), a folder of bags, or a glob. One plain bag
    is a single replay; anything else is a fleet.
    """
    bags, fleet = [], len(items) > 1
    for item in items:
        if any(c in item for c in '*?['):
            matches = sorted(m for m in glob.glob(item) if _is_bag(m))
            if not matches:
                raise InputError(f'{item}: no bag matches')
            bags.extend(matches)
            fleet = True
        elif os.path.isdir(item) and not _is_bag(item):
            inside = sorted(os.path.join(item, n) for n in os.listdir(item)
                            if _is_bag(os.path.join(item, n)))
            if inside:
                bags.extend(inside)
                fleet = True
            else:
                # Not a folder of bags: one bag, whose reader says what is wrong with it.
                bags.append(item)
        else:
            bags.append(item)
        if len(bags) > MAX_BAGS:
            raise InputError(f'more than {MAX_BAGS:,} bags')
    seen = set()
    unique = []
    for b in bags:
        key = os.path.realpath(b)
        if key not in seen:
            seen.add(key)
            unique.append(b)
    return unique, fleet


def session_names(bags):
    """Return a folder name per bag: its file or folder name without the suffix, made unique."""
    names, used = [], set()
    for b in bags:
        base = os.path.basename(os.path.normpath(b))
        for suffix in BAG_SUFFIXES:
            if base.endswith(suffix):
                base = base[:-len(suffix)]
        name, k = base or 'bag', 2
        while name in used:
            name, k = f'{base}-{k}', k + 1
        used.add(name)
        names.append(name)
    return names


def run_fleet(args, bags, options, out):
    """Replay ``bags`` on the cluster; exit 4 when any bag is damaged or failed."""
    from sinaflex_master_analysis.cli.replay import replay_bag
    from sinaflex_master_analysis.jobs.cluster import ClusterError
    from sinaflex_master_analysis.jobs.fleet import run_fleet as run_on_cluster
    from sinaflex_master_analysis.replay.options import OptionsError
    from sinaflex_master_analysis.reports.fleet import write_fleet
    from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry
    from sinaflex_master_kinematics.core.kinematics import HandleModel
    if options.write_bag:
        raise InputError('--write-bag takes one bag; replay the fleet without it')
    try:
        options = options.checked()
        geometry = load_geometry(options.geometry)
        models = {h: HandleModel.from_geometry(geometry, h) for h in options.handles}
    except (OptionsError, GeometryError, ValueError) as exc:
        raise InputError(str(exc)) from None
    options.progress = False       # one bar for the fleet, not one per bag
    out_root = output_folder(args.out)
    sessions = list(zip(session_names(bags), bags))
    try:
        with open_cluster(args) as client:
            rows, run = run_on_cluster(client, replay_bag, sessions, out_root, options)
    except ClusterError as exc:
        raise InputError(str(exc)) from None
    record = write_fleet(out_root, rows, models, run, options)
    for r in rows:
        if r['status'] == 'error':
            out.write(f"{r['name']}: failed: {r['error']}\n")
            continue
        parts = []
        for h, d in r['summary']['handles'].items():
            tr = d.get('translational') or {}
            mean = f"{tr['mean']:.3f}" if tr else '-'
            parts.append(f"{h} {d['paired_samples']:,} samples, mean translational {mean}")
        extra = ' (damaged: partial)' if r['status'] == 'damaged' else ''
        out.write(f"{r['name']}{extra}: {'; '.join(parts)}\n")
    c = record['counts']
    out.write(f"{len(rows)} sessions on {len(run['workers'])} workers ({run['scheduler']}): "
              f"{c['ok']} ok, {c['damaged']} damaged, {c['error']} failed\n"
              f"fleet: {os.path.join(out_root, 'fleet.json')}, report: "
              f"{os.path.join(out_root, 'report.html')}\n")
    if c['damaged'] or c['error']:
        print(f"sinaflex-workspace: {c['damaged']} damaged and {c['error']} failed of "
              f"{len(rows)} bags (see their rows in fleet.json)", file=sys.stderr)
        return EXIT_DAMAGED
    return 0
