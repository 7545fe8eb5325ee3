"""``sinaflex-workspace``: workspace sweeps, design studies and bag replays.

Examples::

    sinaflex-workspace sweep --out reports/workspace          # the paper's study
    sinaflex-workspace sweep --grid 5 5 5 8 8 --index manipulability --out /tmp/small
    sinaflex-workspace study --vary links.upper_arm_length_m=0.2:0.35:6 --out /tmp/study
"""

import argparse
import math
import os
import sys
import time

from sinaflex_master_kinematics.geometry import GeometryError, load_geometry
from sinaflex_master_kinematics.kinematics import HandleModel

EXIT_INPUT = 3
EXIT_DAMAGED = 4          # replay: the bag is truncated or corrupted; the report covers what
#                           was read before the damage
EXIT_INTERRUPTED = 130


class InputError(Exception):
    """Bad user input: reported on stderr with exit code 3."""


def _progress(total, desc):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit='pt', unit_scale=True, disable=None,
                file=sys.stderr, leave=False)


def _geometry_and_model(args):
    try:
        geometry = load_geometry(args.geometry)
        return geometry, HandleModel.from_geometry(geometry, args.handle)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _out_dir(path):
    from .report import OutputError, prepare_out_dir
    try:
        return prepare_out_dir(path)
    except OutputError as exc:
        raise InputError(str(exc)) from None


def _grid(geometry, args):
    from .sweep import GridError, make_grid
    try:
        return make_grid(geometry, args.grid, args.include_roll, force=args.force)
    except GridError as exc:
        raise InputError(str(exc)) from None


def cmd_sweep(args, out):
    """The ``sweep`` subcommand."""
    from .sweep import run_sweep
    from .workspace_report import reading_statistics, write_report
    t_start = time.perf_counter()
    geometry, model = _geometry_and_model(args)
    grid = _grid(geometry, args)
    out_dir = _out_dir(args.out)
    with _progress(grid.full_size, f'sweep {args.handle}') as bar:
        result = run_sweep(model, grid, characteristic_length_m=args.characteristic_length,
                           points=('rcm', 'ee'), progress=bar.update)
    if result.q.shape[0] == 0:
        raise InputError('no grid point satisfies the interference rule; widen '
                         'interference.theta2_minus_theta3_rad or the theta2/theta3 limits')
    readings, by_unit = reading_statistics(model, grid, args.characteristic_length,
                                           result.readings)
    summary = write_report(out_dir, model, grid, result, args.index, readings, by_unit,
                           t_start, make_figures=not args.no_figures)
    ext = summary['extent_mm']
    out.write(
        f"{summary['points']:,} points ({summary['removed_by_interference']:,} removed by the "
        f"interference rule), envelope {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm\n"
        f"GCI ({args.index}) {summary['gci']:.4f}, range {summary['manipulability']['min']:.3f}"
        f" to {summary['manipulability']['max']:.3f}, above 0.44: "
        f"{100 * summary['fraction_above_0_44']:.1f} %\n"
        f"full-J manipulability (paper eq 6, metres): GCI "
        f"{summary['readings']['manipulability']['gci']:.4f}, max "
        f"{summary['readings']['manipulability']['max']:.4f} (ceiling ~0.436)\n"
        f"reading that matches the paper: {summary['reading_matching_the_paper']}\n"
        f"compute {summary['elapsed_s']['compute']:.2f} s, total "
        f"{summary['elapsed_s']['total']:.2f} s\n"
        f"report: {os.path.join(out_dir, 'report.html')}\n")
    return 0


def cmd_study(args, out):
    """The ``study`` subcommand."""
    from .study import StudyError, parse_vary, run_study, write_study
    geometry, _ = _geometry_and_model(args)
    try:
        varies = [parse_vary(v) for v in args.vary]
    except StudyError as exc:
        raise InputError(str(exc)) from None
    if len(varies) > 2:
        raise InputError('--vary may be given once or twice')
    _grid(geometry, args)   # validates the grid before the long run
    out_dir = _out_dir(args.out)
    total = math.prod(len(v) for _, v in varies)
    try:
        with _progress(total, 'study') as bar:
            rows = run_study(geometry, args.handle, varies, args.grid, args.index,
                             args.include_roll, progress=bar.update)
    except StudyError as exc:
        raise InputError(str(exc)) from None
    best = write_study(out_dir, varies, rows, args.index,
                       {'handle': args.handle, 'grid_counts': list(args.grid),
                        'geometry_sha256': geometry.sha256()})
    from .study import format_rows
    out.write(format_rows([k for k, _ in varies], rows, args.index))
    keys = ', '.join(f'{k} = {best[k]:.4f}' for k, _ in varies)
    out.write(f'best GCI ({args.index}) {best["gci"]:.4f} at {keys}\n'
              f'table: {os.path.join(out_dir, "study.csv")}, plot: '
              f'{os.path.join(out_dir, "study.png")}\n')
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


def cmd_replay(args, out):
    """The ``replay`` subcommand."""
    from .bag_io import BagError
    from .replay import (ReplayError, compare_recorded, compute_handle, gc_paused,
                         pair_handle, read_bag, run_per_handle)
    from .replay_report import (SamplesCsv, coverage, stats, time_below, write_report,
                                write_samples_npz)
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
    out_dir = _out_dir(args.out)
    size = _bag_size(args.bag)
    try:
        with _progress(size, 'read') as bar, gc_paused():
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


def _bag_size(path):
    if os.path.isdir(path):
        return sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path))
    return os.path.getsize(path) if os.path.exists(path) else 0


def _write_outputs_mcap(path, results, models, geometry, chunk=20000):
    """Recomputed PoseStamped, Dexterity and HandleKinematics as a rosbag2 MCAP."""
    from std_msgs.msg import Header

    from sinaflex_master_kinematics import conversions
    from sinaflex_master_kinematics.evaluation import evaluate
    from .bag_io import Rosbag2McapWriter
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

    from sinaflex_master_kinematics.dexterity import DexterityIndices
    idx = state.indices
    one_idx = DexterityIndices(**{f: (getattr(idx, f)[k] if f != 'characteristic_length_m'
                                      else idx.characteristic_length_m)
                                  for f in DexterityIndices.__dataclass_fields__})
    return replace(state, q=state.q[k], R_base_ee=state.R_base_ee[k],
                   p_base_rcm_m=state.p_base_rcm_m[k], p_base_ee_m=state.p_base_ee_m[k],
                   jacobian_rcm_world=state.jacobian_rcm_world[k],
                   jacobian_ee_world=state.jacobian_ee_world[k], indices=one_idx,
                   within_limits=bool(state.within_limits[k]),
                   interference_free=bool(state.interference_free[k]))


def _positive_length(text):
    v = float(text)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError('must be a positive finite length [m]')
    return v


def _add_sweep_options(p):
    from .sweep import DEFAULT_COUNTS, INDEX_CHOICES
    p.add_argument('--handle', choices=('left', 'right'), default='right',
                   help='handle (default right; both give the same numbers, mirrored)')
    p.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    p.add_argument('--grid', nargs=5, type=int, default=list(DEFAULT_COUNTS),
                   metavar=('N1', 'N2', 'N3', 'NYAW', 'NPITCH'),
                   help='values per joint over its limits (default %(default)s: 508,200 '
                        'points after the interference rule)')
    p.add_argument('--include-roll', type=int, default=0, metavar='N',
                   help='also sweep roll with N values (default 0: left out by symmetry)')
    p.add_argument('--index', choices=INDEX_CHOICES, default='translational',
                   help='index reported as the GCI (default translational: the reading that '
                        'reproduces the paper; all readings are in the report)')
    p.add_argument('--characteristic-length', type=_positive_length, default=1.0, metavar='M',
                   help='divide the linear rows by M [m] for the full-J index (default 1 = m)')
    p.add_argument('--force', action='store_true', help='allow grids over 20 M points')


def cmd_synthetic_bag(args, out):
    """The ``synthetic-bag`` subcommand."""
    from .session import write_session
    try:
        geometry = load_geometry(args.geometry)
    except GeometryError as exc:
        raise InputError(f'geometry: {exc}') from None
    if not (args.seconds > 0 and args.rate_hz > 0):
        raise InputError('--seconds and --rate-hz must be positive')
    parent = os.path.dirname(os.path.abspath(args.bag))
    if not os.path.isdir(parent):
        raise InputError(f'{parent}: no such directory')
    written = write_session(args.bag, geometry, seconds=args.seconds, rate_hz=args.rate_hz,
                            nan_every=args.nan_every, extra_topics=True)
    out.write(f'{args.bag}: {len(written):,} JointStates ({args.seconds:g} s at '
              f'{args.rate_hz:g} Hz per stream, both handles) in rosbag2 MCAP layout\n')
    return 0


def build_parser():
    """The argument parser."""
    p = argparse.ArgumentParser(prog='sinaflex-workspace',
                                description='Workspace and dexterity analysis of the Sinaflex '
                                            'master handles.')
    sub = p.add_subparsers(dest='command', required=True)
    sw = sub.add_parser('sweep', help='the workspace sweep of the paper (section IV)',
                        description='Sweep the joint grid, write summary.json, points.npz, '
                                    'figures and a self-contained report.html into --out.')
    _add_sweep_options(sw)
    sw.add_argument('--out', default='reports/workspace', metavar='DIR',
                    help='output directory (default %(default)s)')
    sw.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    sw.set_defaults(func=cmd_sweep)
    st = sub.add_parser('study', help='vary one or two geometry values; GCI, envelope, points',
                        description='One sweep per value: writes study.csv/json/txt/png.')
    st.add_argument('--vary', action='append', required=True, metavar='KEY=START:STOP:COUNT',
                    help='a geometry value as in the YAML, e.g. '
                         'links.upper_arm_length_m=0.2:0.35:6 (once or twice)')
    _add_sweep_options(st)
    st.add_argument('--out', default='reports/study', metavar='DIR')
    st.set_defaults(func=cmd_study)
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
    rp.set_defaults(func=cmd_replay)
    sb = sub.add_parser('synthetic-bag', help='write a synthetic recorded session (to try '
                                              'replay without a console)',
                        description='The console simulator\'s trajectory as both handles\' '
                                    'motor and encoder JointStates, in the MCAP layout '
                                    'rosbag2 writes (plus a /chatter topic that replay must '
                                    'ignore).')
    sb.add_argument('bag', help='the .mcap file to write')
    sb.add_argument('--seconds', type=float, default=20.0, help='length (default 20 s)')
    sb.add_argument('--rate-hz', type=float, default=200.0,
                    help='samples per second per stream (default 200)')
    sb.add_argument('--nan-every', type=int, default=0, metavar='K',
                    help='every K-th encoder sample carries a NaN (default 0: none)')
    sb.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    sb.set_defaults(func=cmd_synthetic_bag)
    return p


def main(argv=None, out=None):
    """Console-script entry point; returns the exit code."""
    out = out or sys.stdout
    args = build_parser().parse_args(argv)
    try:
        return args.func(args, out)
    except InputError as exc:
        print(f'sinaflex-workspace: error: {exc}', file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print('sinaflex-workspace: interrupted; no summary.json was written', file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == '__main__':
    sys.exit(main())
