"""
The ``replay`` verb: dexterity over a recorded session.

``replay_bag(bag, out_dir, options)`` replays one bag into one output folder exactly as the
command does (a fleet task calls it once per bag); ``run`` is the command around it.
"""

import os
import sys
import time

from sinaflex_master_analysis.cli.cluster import add_cluster_options
from sinaflex_master_analysis.cli.common import (EXIT_DAMAGED, InputError, output_folder, progress,
                                                 sigterm_as_interrupt)
from sinaflex_master_analysis.cli.fleet import expand_bags, run_fleet
from sinaflex_master_analysis.replay.options import (DEFAULT_BASE_FRAME, DEFAULT_MAX_SKEW_S,
                                                     DEFAULT_PAIRING_POLICY,
                                                     DEFAULT_PAIRING_TIMEOUT_S, INDEX_CHOICES,
                                                     REPLAY_POLICIES, OptionsError,
                                                     ReplayOptions)
from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry
from sinaflex_master_kinematics.core.kinematics import HandleModel


def register(sub):
    """Add the verb's parser to ``sub``."""
    rp = sub.add_parser('replay', help='dexterity over a recorded session (rosbag2)',
                        description='Pair motor and encoder samples as the live node does, '
                                    'compute pose and indices of every pair, write '
                                    'summary.json, samples.csv/npz, figures and report.html. '
                                    'Exit 4 when the bag is damaged (the report covers '
                                    'everything that could be read).')
    rp.add_argument('bag', nargs='+',
                    help='a rosbag2 folder (metadata.yaml), an .mcap file or a .db3; several '
                         'bags, a folder of bags or a glob: a fleet replay, one task per bag '
                         'on a Dask cluster, each into --out/<bag name>/, compared in '
                         '--out/fleet.json and report.html')
    rp.add_argument('--handle', default='left,right', help='handles (default left,right)')
    rp.add_argument('--motor-topic', action='append', metavar='H=TOPIC',
                    help='motor JointState topic of handle H (default /H/motor/joint_states;'
                         ' a name without a leading slash is relative to /)')
    rp.add_argument('--encoder-topic', action='append', metavar='H=TOPIC',
                    help='encoder JointState topic of handle H (default '
                         '/H/encoder/joint_states)')
    rp.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    rp.add_argument('--out', default='reports/replay', metavar='DIR')
    rp.add_argument('--write-bag', metavar='DIR',
                    help='also write the recomputed outputs, as the node publishes them, as a '
                         'rosbag2 folder DIR (metadata.yaml + DIR_0.mcap)')
    rp.add_argument('--base-frame', default=DEFAULT_BASE_FRAME, metavar='FRAME',
                    help='frame_id of the written outputs, as the node\'s base_frame '
                         '(default %(default)s)')
    rp.add_argument('--start', type=float, metavar='S', help='from S seconds into the bag')
    rp.add_argument('--end', type=float, metavar='S', help='up to S seconds into the bag')
    rp.add_argument('--pairing-policy', default=DEFAULT_PAIRING_POLICY, choices=REPLAY_POLICIES,
                    help='as the node\'s pairing_policy (default %(default)s, the node\'s)')
    rp.add_argument('--max-skew', type=float, default=DEFAULT_MAX_SKEW_S, metavar='S',
                    help='as the node\'s max_skew_s (default %(default)s)')
    rp.add_argument('--warning-index', default='translational', choices=INDEX_CHOICES)
    rp.add_argument('--warning-threshold', type=float, default=0.10)
    rp.add_argument('--no-figures', action='store_true')
    rp.add_argument('--no-interactive', action='store_true',
                    help='report.html without the interactive (plotly) views')
    add_cluster_options(rp)
    rp.set_defaults(func=run)


def options_from_args(args):
    """Return the ReplayOptions of the command's flags (InputError for malformed ones)."""
    return ReplayOptions(
        handles=tuple(h for h in args.handle.split(',') if h),
        motor_topics=_topic_overrides(args.motor_topic, '--motor-topic'),
        encoder_topics=_topic_overrides(args.encoder_topic, '--encoder-topic'),
        geometry=args.geometry, start_s=args.start, end_s=args.end,
        pairing_policy=args.pairing_policy, max_skew_s=args.max_skew,
        warning_index=args.warning_index, warning_threshold=args.warning_threshold,
        figures=not args.no_figures, write_bag=args.write_bag, base_frame=args.base_frame,
        interactive=not args.no_interactive)


def run(args, out):
    """Run the ``replay`` subcommand."""
    bags, fleet = expand_bags(args.bag)
    if fleet:
        return run_fleet(args, bags, options_from_args(args), out)
    with sigterm_as_interrupt():
        summary = replay_bag(bags[0], args.out, options_from_args(args), out=out)
    damage = summary.get('damage')
    if damage:
        print(f"sinaflex-workspace: the bag is damaged: {len(damage['ranges'])} damaged "
              f"range(s), first at byte {damage['offset']:,} of {damage['file']} "
              f"({damage['reason']}); {damage['messages_recovered']:,} messages recovered "
              f"and reported", file=sys.stderr)
        return EXIT_DAMAGED
    return 0


def replay_bag(bag, out_dir, options=None, out=None):
    """
    Replay one bag into one output folder, exactly as ``sinaflex-workspace replay`` does.

    Writes summary.json (last), samples.csv/npz, figures and report.html into ``out_dir``
    (and the output bag when ``options.write_bag`` is set) and returns the summary as
    written. Raises InputError (one line) for anything the command exits 3 on; a damaged bag
    is not an error: ``summary['damage']`` lists what was lost (the command exits 4).
    ``out`` receives the human-readable lines (nothing when None). No process-global state
    is left changed.
    """
    from sinaflex_master_analysis.bag.mcap_read import BagError
    from sinaflex_master_analysis.replay.pipeline import (ReplayError, compare_recorded,
                                                          compute_handle, gc_paused, pair_handle,
                                                          read_bag, run_per_handle)
    from sinaflex_master_analysis.reports.replay import (SamplesCsv, coverage, stats, time_below,
                                                         write_report, write_samples_npz)
    t_start = time.perf_counter()
    try:
        opts = (options or ReplayOptions()).checked()
    except OptionsError as exc:
        raise InputError(str(exc)) from None
    try:
        geometry = load_geometry(opts.geometry)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    handles = list(opts.handles)
    for h in handles:
        if h not in geometry.handles:
            raise InputError(f'--handle {h!r}: not in the geometry '
                             f'({", ".join(geometry.handles)})')
    motor, encoder = opts.motor_topics, opts.encoder_topics
    policy = opts.pairing_policy
    wanted = [t for h in handles for t in (motor[h], encoder[h])]
    kin_topics = {h: f'/{h}/kinematics' for h in handles}
    if opts.write_bag:
        _check_output_bag(opts.write_bag, bag)
    out_dir = output_folder(out_dir)
    try:
        with progress(_bag_size(bag), 'read', opts.progress, unit='B') as bar, gc_paused():
            collector, counts, topics, damage, files, meta = read_bag(
                bag, wanted, list(kin_topics.values()), progress=bar.update)
    except (BagError, ReplayError) as exc:
        raise InputError(str(exc)) from None
    by_key = collector.counts_by_key(counts)
    found = [t for t in wanted if by_key.get(t)]
    if not found:
        listing = '\n'.join(f'  {t} ({ty}): {counts.get(t, 0)} messages'
                            for t, ty in sorted(topics.items())) or '  (no topics)'
        if damage and not topics:
            raise InputError(f'{bag}: damaged at byte {damage["offset"]} before any '
                             f'message ({damage["reason"]})')
        raise InputError(f'no messages on the expected topics {wanted}; the bag has:\n'
                         f'{listing}\n(choose them with --motor-topic / --encoder-topic)')
    start_ns = end_ns = None
    spans = [sp for sp in (td.log_time_span() for td in collector.data.values()) if sp]
    t0 = min(sp[0] for sp in spans) if spans else 0
    if opts.start_s is not None:
        start_ns = t0 + int(round(opts.start_s * 1e9))
    if opts.end_s is not None:
        end_ns = t0 + int(round(opts.end_s * 1e9))
    summary_handles = {}
    models = {h: HandleModel.from_geometry(geometry, h) for h in handles}
    csv = SamplesCsv(out_dir, fork=opts.handle_processes != 1)
    max_skew_ns = int(round(opts.max_skew_s * 1e9))

    def replay_one(k):
        # Runs in a worker process per handle (see run_per_handle): everything that needs the
        # compiled core happens here, so the main process never loads it.
        h = handles[k]
        paired, rejected, noted = pair_handle(models[h], collector.data[motor[h]],
                                              collector.data[encoder[h]], policy,
                                              max_skew_ns, start_ns, end_ns,
                                              int(round(DEFAULT_PAIRING_TIMEOUT_S * 1e9)))
        hr = compute_handle(models[h], paired, rejected, noted)
        if collector.kinematics.get(kin_topics[h]):
            hr.recorded_comparison = compare_recorded(
                models[h], hr, collector.kinematics[kin_topics[h]],
                collector.kinematics_schema[kin_topics[h]])
        return hr, coverage(models[h], hr.p_ee_m)
    with gc_paused():
        computed = run_per_handle(replay_one, len(handles), opts.handle_processes)
    results = {h: hr for h, (hr, _) in zip(handles, computed)}
    # The CSV parts are formatted by forked writers while this process goes on (NPZ,
    # figures, report); summary.json waits for them.
    for k, (h, hr) in enumerate(results.items()):
        csv.start(k, h, hr)
    clouds = {}
    for h, (hr, (cov, clouds[h])) in zip(handles, computed):
        summary_handles[h] = {
            'motor_topic': motor[h], 'encoder_topic': encoder[h],
            'paired_samples': int(len(hr.t_ns)),
            'rejected': dict(sorted(hr.rejected.items())),
            'noted': dict(sorted(hr.noted.items())),
            'manipulability': stats(hr.indices['manipulability']),
            'translational': stats(hr.indices['translational']),
            'rotational': stats(hr.indices['rotational']),
            'time_below_warning_s': time_below(hr.t_ns, hr.indices[opts.warning_index],
                                               opts.warning_threshold),
            'out_of_limits_samples': int((~hr.within_limits).sum()),
            'coverage': cov,
            'decoded_by': {t: dict(collector.data[t].decoded_by)
                           for t in (motor[h], encoder[h])},
        }
    duration = float((max(sp[2] for sp in spans) - min(sp[1] for sp in spans)) / 1e9) \
        if spans else 0.0
    summary = {
        'bag': os.path.abspath(bag), 'files': files, 'duration_s': duration,
        'messages_read_per_topic': dict(sorted(counts.items())),
        'topic_types': dict(sorted(topics.items())),
        'handles': summary_handles,
        'warning': {'index': opts.warning_index, 'threshold': opts.warning_threshold},
        'pairing': {'policy': policy, 'max_skew_s': opts.max_skew_s},
        'window_s': {'start': opts.start_s, 'end': opts.end_s},
        'geometry_sha256': geometry.sha256(),
        'recorded_comparison': {h: hr.recorded_comparison for h, hr in results.items()
                                if hr.recorded_comparison},
        'damage': None,
        '_clouds': clouds,
    }
    if damage:
        summary['damage'] = {**damage[0], 'ranges': damage,
                             'messages_recovered': int(sum(counts.values()))}
    try:
        write_samples_npz(out_dir, results)
        if opts.write_bag:
            _write_bag(opts, results, models, summary)
        summary['elapsed_s'] = time.perf_counter() - t_start
        write_report(out_dir, summary, results, opts.warning_index, opts.warning_threshold,
                     figures=opts.figures, before_summary=lambda: csv.finish(len(handles)),
                     t_start=t_start, interactive=opts.interactive)
    except OSError as exc:
        raise InputError(f'{out_dir}: writing the outputs failed ({exc.strerror or exc}); '
                         f'no summary.json was written') from None
    if out is not None:
        _print_summary(out, summary, counts, out_dir, opts.warning_threshold)
    return summary


def _write_bag(opts, results, models, summary):
    from sinaflex_master_analysis.replay.output_bag import write_output_bag
    total = 3 * sum(len(hr.t_ns) for hr in results.values())
    try:
        with progress(total, 'write bag', opts.progress, unit='msg') as bar:
            summary['output_bag'] = write_output_bag(opts.write_bag, results, models,
                                                     opts.base_frame, progress=bar.update)
    except OSError as exc:
        raise InputError(f'--write-bag {opts.write_bag}: {exc.strerror or exc}') from None


def _print_summary(out, summary, counts, out_dir, threshold):
    total = sum(counts.values())
    out.write(f"read {total:,} messages in {summary['elapsed_s']:.2f} s "
              f"({total / max(summary['elapsed_s'], 1e-9):,.0f} messages/s)\n")
    for h, d in summary['handles'].items():
        if d['paired_samples'] == 0:
            n_in = sum(n for t, n in counts.items()
                       if t.lstrip('/') in (d['motor_topic'][1:], d['encoder_topic'][1:]))
            out.write(f"{h}: no paired sample ({n_in} messages on {d['motor_topic']} and "
                      f"{d['encoder_topic']}; rejected {sum(d['rejected'].values())})\n")
            continue
        tr = d['translational']
        out.write(f"{h}: {d['paired_samples']:,} paired samples, mean translational "
                  f"{tr['mean']:.3f}, {d['time_below_warning_s']:.2f} s below "
                  f"{threshold}, visited {100 * d['coverage']['fraction']:.1f} % "
                  f"of the workspace; rejected {sum(d['rejected'].values())}\n")
    if summary.get('output_bag'):
        out.write(f"output bag: {summary['output_bag']['path']}\n")
    out.write(f"report: {os.path.join(out_dir, 'report.html')}\n")


def _topic_overrides(items, flag):
    out = {}
    for item in items or []:
        if '=' not in item:
            raise InputError(f'{flag} {item!r}: expected HANDLE=TOPIC')
        h, t = item.split('=', 1)
        if h not in ('left', 'right'):
            raise InputError(f'{flag} {item!r}: handle must be left or right')
        out[h] = t
    return out


def _check_output_bag(target, bag):
    """Refuse an output bag that is the input bag or lies inside it, or that exists."""
    out, src = os.path.realpath(target), os.path.realpath(bag)
    inside = out == src or (os.path.isdir(src) and out.startswith(src.rstrip(os.sep) + os.sep))
    if inside:
        raise InputError(f'--write-bag {target}: that is the input bag (or inside it); '
                         f'choose another folder')
    if os.path.lexists(out):
        raise InputError(f'--write-bag {target}: already exists (rosbag2 does not overwrite '
                         f'a bag either); remove it or choose another folder')
    parent = os.path.dirname(out)
    if not os.path.isdir(parent):
        raise InputError(f'--write-bag {target}: {parent} is not a directory')


def _bag_size(path):
    try:
        if os.path.isdir(path):
            return sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path)
                       if os.path.isfile(os.path.join(path, f)))
        return os.path.getsize(path) if os.path.exists(path) else 0
    except OSError:
        return 0
