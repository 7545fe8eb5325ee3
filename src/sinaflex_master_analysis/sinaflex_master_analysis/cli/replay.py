"""The ``replay`` verb: dexterity over a recorded session."""

import os
import sys
import time

from sinaflex_master_analysis.cli.common import EXIT_DAMAGED, InputError, output_folder, progress
from sinaflex_master_kinematics.core.kinematics import HandleModel
from sinaflex_master_kinematics.core.geometry import GeometryError, load_geometry


def register(sub):
    """Add the verb's parser to ``sub``."""
    rp = sub.add_parser('replay', help='dexterity over a recorded session (rosbag2 MCAP)',
                        description='Pair motor and encoder samples as the live node does, '
                                    'compute pose and indices of every pair, write '
                                    'summary.json, samples.csv/npz, figures and report.html. '
                                    'Exit 4 when the bag is damaged (the report covers what '
                                    'was read before the damage).')
    rp.add_argument('bag', help='an .mcap file, a rosbag2 folder (metadata.yaml) or a .db3')
    rp.add_argument('--handle', default='left,right', help='handles (default left,right)')
    rp.add_argument('--motor-topic', action='append', metavar='H=TOPIC')
    rp.add_argument('--encoder-topic', action='append', metavar='H=TOPIC')
    rp.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    rp.add_argument('--out', default='reports/replay', metavar='DIR')
    rp.add_argument('--write-mcap', metavar='FILE',
                    help='also write the recomputed topics as a rosbag2 MCAP')
    rp.add_argument('--start', type=float, metavar='S', help='from S seconds into the bag')
    rp.add_argument('--end', type=float, metavar='S', help='up to S seconds into the bag')
    rp.add_argument('--pairing-policy', default='on_any',
                    choices=('on_any', 'on_motor', 'on_encoder'),
                    help='as the node\'s pairing_policy (default on_any)')
    rp.add_argument('--max-skew', type=float, default=0.02, metavar='S',
                    help='as the node\'s max_skew_s (default 0.02)')
    rp.add_argument('--warning-index', default='translational',
                    choices=('manipulability', 'translational', 'rotational'))
    rp.add_argument('--warning-threshold', type=float, default=0.10)
    rp.add_argument('--no-figures', action='store_true')
    rp.set_defaults(func=run)


def run(args, out):
    """The ``replay`` subcommand."""
    from sinaflex_master_analysis.bag.mcap_io import BagError
    from sinaflex_master_analysis.replay.pipeline import (ReplayError, compare_recorded,
                                                          compute_handle, gc_paused, pair_handle,
                                                          read_bag, run_per_handle)
    from sinaflex_master_analysis.reports.replay import (SamplesCsv, coverage, stats, time_below,
                                                         write_report, write_samples_npz)
    t_start = time.perf_counter()
    try:
        geometry = load_geometry(args.geometry)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    handles = [h for h in args.handle.split(',') if h]
    for h in handles:
        if h not in geometry.handles:
            raise InputError(f'--handle {h!r}: not in the geometry '
                             f'({", ".join(geometry.handles)})')
    motor = {h: f'{h}/motor/joint_states' for h in handles}
    encoder = {h: f'{h}/encoder/joint_states' for h in handles}
    motor.update(_topic_overrides(args.motor_topic, '--motor-topic'))
    encoder.update(_topic_overrides(args.encoder_topic, '--encoder-topic'))
    wanted = [t for h in handles for t in (motor[h], encoder[h])]
    kin_topics = {h: f'{h}/kinematics' for h in handles}
    out_dir = output_folder(args.out)
    size = _bag_size(args.bag)
    try:
        with progress(size, 'read') as bar, gc_paused():
            bar.unit = 'B'
            collector, counts, topics, damage, files, meta = read_bag(
                args.bag, wanted, list(kin_topics.values()), progress=bar.update)
    except (BagError, ReplayError) as exc:
        raise InputError(str(exc)) from None
    found = [t for t in wanted if counts.get(t)]
    if not found:
        listing = '\n'.join(f'  {t} ({ty}): {counts.get(t, 0)} messages'
                            for t, ty in sorted(topics.items())) or '  (no topics)'
        if damage and not topics:
            raise InputError(f'{args.bag}: damaged at byte {damage["offset"]} before any '
                             f'message ({damage["reason"]})')
        raise InputError(f'no messages on the expected topics {wanted}; the bag has:\n'
                         f'{listing}\n(choose them with --motor-topic / --encoder-topic)')
    start_ns = end_ns = None
    spans = [sp for sp in (td.log_time_span() for td in collector.data.values()) if sp]
    t0 = min(sp[0] for sp in spans) if spans else 0
    if args.start is not None:
        start_ns = t0 + int(args.start * 1e9)
    if args.end is not None:
        end_ns = t0 + int(args.end * 1e9)
    summary_handles = {}
    models = {h: HandleModel.from_geometry(geometry, h) for h in handles}
    csv = SamplesCsv(out_dir)

    def replay_one(k):
        # Runs in a worker process per handle (see run_per_handle).
        h = handles[k]
        paired, rejected, noted = pair_handle(models[h], collector.data[motor[h]],
                                              collector.data[encoder[h]], args.pairing_policy,
                                              int(args.max_skew * 1e9), start_ns, end_ns)
        return compute_handle(models[h], paired, rejected, noted)
    with gc_paused():
        results = dict(zip(handles, run_per_handle(replay_one, len(handles))))
    # The CSV parts are formatted by forked writers while this process goes on (NPZ,
    # coverage, figures, report); summary.json waits for them.
    for k, (h, hr) in enumerate(results.items()):
        csv.start(k, h, hr)
    for h, hr in results.items():
        if collector.kinematics.get(kin_topics[h]):
            hr.recorded_comparison = compare_recorded(models[h], hr, collector.kinematics[
                kin_topics[h]])
    cloud = None
    for h, hr in results.items():
        cov, reachable = coverage(models[h], hr.p_ee_m)
        cloud = reachable if cloud is None else cloud
        summary_handles[h] = {
            'motor_topic': motor[h], 'encoder_topic': encoder[h],
            'paired_samples': int(len(hr.t_ns)),
            'rejected': dict(sorted(hr.rejected.items())),
            'noted': dict(sorted(hr.noted.items())),
            'manipulability': stats(hr.indices['manipulability']),
            'translational': stats(hr.indices['translational']),
            'rotational': stats(hr.indices['rotational']),
            'time_below_warning_s': time_below(hr.t_ns, hr.indices[args.warning_index],
                                               args.warning_threshold),
            'out_of_limits_samples': int((~hr.within_limits).sum()),
            'coverage': cov,
            'decoded_by': {t: dict(collector.data[t].decoded_by)
                           for t in (motor[h], encoder[h])},
        }
    duration = float((max(sp[2] for sp in spans) - min(sp[1] for sp in spans)) / 1e9) \
        if spans else 0.0
    summary = {
        'bag': os.path.abspath(args.bag), 'files': files, 'duration_s': duration,
        'messages_read_per_topic': dict(sorted(counts.items())),
        'topic_types': dict(sorted(topics.items())),
        'handles': summary_handles,
        'warning': {'index': args.warning_index, 'threshold': args.warning_threshold},
        'pairing': {'policy': args.pairing_policy, 'max_skew_s': args.max_skew},
        'window_s': {'start': args.start, 'end': args.end},
        'geometry_sha256': geometry.sha256(),
        'recorded_comparison': {h: hr.recorded_comparison for h, hr in results.items()
                                if hr.recorded_comparison},
        'damage': None,
        '_cloud': cloud,
    }
    if damage:
        summary['damage'] = {**damage, 'messages_recovered': int(sum(counts.values()))}
    write_samples_npz(out_dir, results)
    if args.write_mcap:
        _write_outputs_mcap(args.write_mcap, results, models, geometry)
        summary['output_mcap'] = os.path.abspath(args.write_mcap)
    summary['elapsed_s'] = time.perf_counter() - t_start
    write_report(out_dir, summary, results, args.warning_index, args.warning_threshold,
                 figures=not args.no_figures, before_summary=lambda: csv.finish(len(handles)),
                 t_start=t_start)
    total = sum(counts.values())
    out.write(f"read {total:,} messages in {summary['elapsed_s']:.2f} s "
              f"({total / max(summary['elapsed_s'], 1e-9):,.0f} messages/s)\n")
    for h, d in summary_handles.items():
        if d['paired_samples'] == 0:
            n_in = counts.get(d['motor_topic'], 0) + counts.get(d['encoder_topic'], 0)
            out.write(f"{h}: no paired sample ({n_in} messages on {d['motor_topic']} and "
                      f"{d['encoder_topic']}; rejected {sum(d['rejected'].values())})\n")
            continue
        tr = d['translational']
        out.write(f"{h}: {d['paired_samples']:,} paired samples, mean translational "
                  f"{tr['mean']:.3f}, {d['time_below_warning_s']:.2f} s below "
                  f"{args.warning_threshold}, visited {100 * d['coverage']['fraction']:.1f} % "
                  f"of the workspace; rejected {sum(d['rejected'].values())}\n")
    out.write(f"report: {os.path.join(out_dir, 'report.html')}\n")
    if damage:
        print(f"sinaflex-workspace: the bag is damaged at byte {damage['offset']:,} "
              f"({damage['reason']}); {total:,} messages before it were recovered and "
              f"reported", file=sys.stderr)
        return EXIT_DAMAGED
    return 0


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


def _bag_size(path):
    if os.path.isdir(path):
        return sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path))
    return os.path.getsize(path) if os.path.exists(path) else 0


def _write_outputs_mcap(path, results, models, geometry, chunk=20000):
    """Recomputed PoseStamped, Dexterity and HandleKinematics as a rosbag2 MCAP."""
    from std_msgs.msg import Header

    from sinaflex_master_kinematics.ros import conversions
    from sinaflex_master_kinematics.core.evaluation import evaluate
    from sinaflex_master_analysis.bag.mcap_io import Rosbag2McapWriter
    try:
        writer = Rosbag2McapWriter(path)
    except OSError as exc:
        raise InputError(f'--write-mcap {path}: {exc.strerror}') from None
    for h, hr in results.items():
        for start in range(0, len(hr.t_ns), chunk):
            sl = slice(start, start + chunk)
            st = evaluate(models[h], hr.q[sl])
            for k in range(st.q.shape[0]):
                i = start + k
                one = _row(st, k)
                header = Header(stamp=conversions.ns_to_stamp(int(hr.t_ns[i])),
                                frame_id='console_base')
                t = int(hr.t_ns[i])
                writer.add(f'{h}/measured_cp', 'geometry_msgs/msg/PoseStamped',
                           conversions.pose_stamped(header, one.R_base_ee, one.p_base_ee_m), t)
                writer.add(f'{h}/dexterity', 'sinaflex_master_msgs/msg/Dexterity',
                           conversions.dexterity(header, h, one, False,
                                                 bool(hr.within_limits[i])), t)
                writer.add(f'{h}/kinematics', 'sinaflex_master_msgs/msg/HandleKinematics',
                           conversions.handle_kinematics(header, h, one, float(hr.gripper[i]),
                                                         False), t)
    writer.close()


def _row(state, k):
    """Row k of a batched HandleState as a one-configuration HandleState."""
    from dataclasses import replace

    from sinaflex_master_kinematics.core.dexterity import DexterityIndices
    idx = state.indices
    one_idx = DexterityIndices(**{f: (getattr(idx, f)[k] if f != 'characteristic_length_m'
                                      else idx.characteristic_length_m)
                                  for f in DexterityIndices.__dataclass_fields__})
    return replace(state, q=state.q[k], R_base_ee=state.R_base_ee[k],
                   p_base_rcm_m=state.p_base_rcm_m[k], p_base_ee_m=state.p_base_ee_m[k],
                   jacobian_rcm_base=state.jacobian_rcm_base[k],
                   jacobian_ee_base=state.jacobian_ee_base[k], indices=one_idx,
                   within_limits=bool(state.within_limits[k]),
                   interference_free=bool(state.interference_free[k]))
