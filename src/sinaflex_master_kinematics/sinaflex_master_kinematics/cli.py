"""
``sinaflex-kinematics``: forward kinematics, Jacobians and dexterity from the command line.

Examples::

    sinaflex-kinematics fk --handle right --joints 0 0.2 0.1 0 0 0
    sinaflex-kinematics fk --handle left --joints 0 0.2 0.1 0 0 0 --json
    sinaflex-kinematics fk --handle right --batch poses.csv --json
    sinaflex-kinematics poses            # named poses of both handles, as a table
    sinaflex-kinematics check-geometry my_geometry.yaml
    sinaflex-kinematics urdf --out console.urdf   # both handles, for RViz / Foxglove
"""

import argparse
import json
import math
import sys

import numpy as np

from sinaflex_master_kinematics.core.evaluation import HandleState, evaluate
from sinaflex_master_kinematics.core.geometry import KINEMATIC_JOINTS, GeometryError, load_geometry
from sinaflex_master_kinematics.core.jacobian import jacobian_in_ee_frame
from sinaflex_master_kinematics.core.kinematics import HandleModel, quaternion_from_rotation
from sinaflex_master_kinematics.core.urdf import console_urdf, urdf_joint_positions

EXIT_USAGE = 2
EXIT_INPUT = 3

# A few poses that a console engineer recognises [rad], within the default joint limits.
NAMED_POSES = {
    'home': (0.0, 0.25, 0.55, 0.0, 0.6, 0.0),
    'reach_forward': (0.0, 1.0, 0.5, 0.0, 0.3, 0.0),
    'raised': (0.0, -0.6, 0.2, 0.0, 0.0, 0.0),
    'lowered': (0.0, 0.4, 1.0, 0.0, 1.0, 0.0),
    'swung_out': (0.5, 0.3, 0.6, 0.25, 0.6, 1.0),
    'wrist_turned': (-0.3, 0.2, 0.5, -0.2, 1.2, -2.0),
}


class InputError(Exception):
    """Bad user input: reported on stderr with exit code 3."""


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _matrix(a):
    return [[float(v) for v in row] for row in np.asarray(a)]


def state_to_dict(state: HandleState, i=None, model: HandleModel = None) -> dict:
    """
    JSON-ready dict of one configuration of a HandleState (row i of a batch).

    Floats keep full double precision (json writes repr); +inf (a singular condition number)
    becomes null, because JSON has no infinity. With the handle's ``model``, the dict also
    maps every movable joint of the console URDF to its value (``urdf_joint_positions``).
    """
    def pick(a):
        return a if i is None else a[i]
    R = pick(state.R_base_ee)
    j_rcm, j_ee = pick(state.jacobian_rcm_base), pick(state.jacobian_ee_base)
    idx = state.indices
    return {
        'handle': state.handle,
        'joints_rad': dict(zip(KINEMATIC_JOINTS, (float(v) for v in pick(state.q)))),
        'rotation_base_ee': _matrix(R),
        'quaternion_base_ee_xyzw': [float(v) for v in quaternion_from_rotation(R)],
        'position_rcm_m': [float(v) for v in pick(state.p_base_rcm_m)],
        'position_ee_m': [float(v) for v in pick(state.p_base_ee_m)],
        'jacobian': _matrix(j_rcm),
        'jacobian_layout': 'rows [vx vy vz wx wy wz] of the RCM point in base-frame axes, '
                           'columns [theta1 theta2 theta3 yaw pitch roll] (paper eq 8)',
        'jacobian_ee_base': _matrix(j_ee),
        'jacobian_rcm_body': _matrix(jacobian_in_ee_frame(j_rcm, R)),
        'jacobian_ee_body': _matrix(jacobian_in_ee_frame(j_ee, R)),
        'index_point': state.index_point,
        'characteristic_length_m': idx.characteristic_length_m,
        'sigma_min': float(pick(idx.sigma_min)),
        'sigma_max': float(pick(idx.sigma_max)),
        'condition_number': _finite_or_none(pick(idx.condition_number)),
        'manipulability': float(pick(idx.manipulability)),
        'yoshikawa': float(pick(idx.yoshikawa)),
        'translational_inverse_condition': float(pick(idx.translational_inverse_condition)),
        'rotational_inverse_condition': float(pick(idx.rotational_inverse_condition)),
        'within_limits': bool(pick(state.within_limits)),
        'interference_free': bool(pick(state.interference_free)),
        **({} if model is None else
           {'urdf_joint_positions': urdf_joint_positions(model, pick(state.q))}),
    }


def _format_matrix(a, indent='    '):
    return '\n'.join(indent + ' '.join(f'{v:+10.5f}' for v in row) for row in np.asarray(a))


def format_state(d: dict) -> str:
    """Human-readable block for one configuration (the dict of :func:`state_to_dict`)."""
    flags = []
    if not d['within_limits']:
        flags.append('OUT OF JOINT LIMITS')
    if not d['interference_free']:
        flags.append('VIOLATES THE theta2-theta3 INTERFERENCE RULE')
    cond = d['condition_number']
    lines = [
        f"handle {d['handle']}: joints [rad] "
        + ' '.join(f'{k}={v:+.4f}' for k, v in d['joints_rad'].items()),
        '  position_rcm_m  ' + ' '.join(f'{v:+.5f}' for v in d['position_rcm_m']),
        '  position_ee_m   ' + ' '.join(f'{v:+.5f}' for v in d['position_ee_m']),
        '  rotation_base_ee', _format_matrix(d['rotation_base_ee']),
        '  jacobian (RCM, base axes; rows vx vy vz wx wy wz; cols t1 t2 t3 yaw pitch roll)',
        _format_matrix(d['jacobian']),
        f"  condition number {cond:.4f}" if cond is not None else '  condition number inf',
        f"  manipulability {d['manipulability']:.4f}  yoshikawa {d['yoshikawa']:.4g}  "
        f"sigma min/max {d['sigma_min']:.4g}/{d['sigma_max']:.4g}",
        f"  translational {d['translational_inverse_condition']:.4f}  "
        f"rotational {d['rotational_inverse_condition']:.4f}",
    ]
    if flags:
        lines.append('  WARNING: ' + '; '.join(flags))
    return '\n'.join(lines)


def parse_joint_values(values, where):
    """Six finite floats from strings; InputError naming ``where`` otherwise."""
    if len(values) != 6:
        raise InputError(f'{where}: expected 6 values, got {len(values)} (theta1 theta2 '
                         f'theta3 yaw pitch roll [rad])')
    out = []
    for name, text in zip(KINEMATIC_JOINTS, values):
        try:
            v = float(text)
        except ValueError:
            raise InputError(f'{where}: {name} = {text!r} is not a number') from None
        if not math.isfinite(v):
            raise InputError(f'{where}: {name} = {text!r} is not finite')
        out.append(v)
    return out


def _is_number(text):
    try:
        float(text)
        return True
    except ValueError:
        return False


def read_batch_csv(path):
    """
    Rows of 6 joint values from a CSV file (comma, semicolon or whitespace separated).

    A first line that is not numeric is taken as a header; blank lines and '#' comments are
    skipped. Returns an (N, 6) array.
    """
    try:
        with open(path, 'r', encoding='utf-8') as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise InputError(f'cannot read {path}: {exc.strerror}') from None
    except UnicodeDecodeError:
        raise InputError(f'{path}: not a text file') from None
    rows = []
    first = True
    for lineno, line in enumerate(lines, 1):
        text = line.split('#', 1)[0].strip()
        if not text:
            continue
        fields = text.replace(';', ' ').replace(',', ' ').split()
        if first:
            first = False
            if not all(_is_number(t) for t in fields):
                continue  # a header line
        rows.append(parse_joint_values(fields, f'{path}:{lineno}'))
    if not rows:
        raise InputError(f'{path}: no configurations found')
    return np.array(rows)


def _load_geometry(path, what='geometry: '):
    """Return the geometry of a file (None: the package's); a bad one is an InputError."""
    try:
        return load_geometry(path)
    except GeometryError as exc:
        raise InputError(f'{what}{exc}') from None


def _load_model(args):
    geometry = _load_geometry(args.geometry)
    try:
        return HandleModel.from_geometry(geometry, args.handle)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def cmd_fk(args, out):
    """Run the ``fk`` subcommand."""
    model = _load_model(args)
    opts = dict(index_point=args.index_point, characteristic_length_m=args.characteristic_length)
    if args.joints is not None:
        q = np.array(parse_joint_values(args.joints, '--joints'))
        d = state_to_dict(evaluate(model, q, **opts), model=model)
        out.write((json.dumps(d, indent=2) if args.json else format_state(d)) + '\n')
        if not (d['within_limits'] and d['interference_free']):
            print('warning: configuration outside the joint limits or the interference rule '
                  '(computed anyway, flagged above)', file=sys.stderr)
        return 0
    q = read_batch_csv(args.batch)
    state = evaluate(model, q, **opts)
    rows = [state_to_dict(state, i, model=model) for i in range(q.shape[0])]
    if args.json:
        out.write(json.dumps(rows, indent=1) + '\n')
    else:
        out.write('\n\n'.join(format_state(d) for d in rows) + '\n')
    flagged = sum(not (d['within_limits'] and d['interference_free']) for d in rows)
    if flagged:
        print(f'warning: {flagged} of {len(rows)} configurations outside the joint limits or '
              f'the interference rule (computed anyway, flagged)', file=sys.stderr)
    return 0


def cmd_poses(args, out):
    """Run the ``poses`` subcommand: print the named poses of both handles as a table."""
    geometry = _load_geometry(args.geometry)
    header = (f"{'pose':<14}{'handle':<7}{'EE x [mm]':>10}{'EE y [mm]':>10}{'EE z [mm]':>10}"
              f"{'cond':>9}{'manip':>8}{'transl':>8}{'rot':>7}{'yoshik':>9}  flags")
    lines = [header, '-' * len(header)]
    for name, q in NAMED_POSES.items():
        for handle in geometry.handles:
            st = evaluate(HandleModel.from_geometry(geometry, handle), np.array(q))
            i = st.indices
            p = st.p_base_ee_m * 1000.0
            flags = ('' if st.within_limits else 'LIMITS ') + \
                ('' if st.interference_free else 'INTERFERENCE')
            lines.append(f'{name:<14}{handle:<7}{p[0]:>10.1f}{p[1]:>10.1f}{p[2]:>10.1f}'
                         f'{i.condition_number:>9.3f}{i.manipulability:>8.4f}'
                         f'{i.translational_inverse_condition:>8.4f}'
                         f'{i.rotational_inverse_condition:>7.3f}{i.yoshikawa:>9.5f}  {flags}')
    out.write('\n'.join(lines) + '\n')
    out.write('cond, manip = condition number and its inverse (paper I1, I2) of the RCM '
              'Jacobian in metres; transl / rot = inverse conditions of its linear / angular '
              'rows.\n')
    return 0


def cmd_check_geometry(args, out):
    """Run the ``check-geometry`` subcommand."""
    geometry = _load_geometry(args.file, what='')
    out.write(f'{args.file}: valid (handles: {", ".join(geometry.handles)}; '
              f'sha256 {geometry.sha256()[:16]})\n')
    return 0


def cmd_urdf(args, out):
    """Run the ``urdf`` subcommand: write the console's URDF from the kinematics' geometry."""
    geometry = _load_geometry(args.geometry)
    text = console_urdf(geometry, geometry.handles)
    if args.out in (None, '-'):
        out.write(text)
        return 0
    try:
        with open(args.out, 'w', encoding='utf-8') as f:
            f.write(text)
    except OSError as exc:
        raise InputError(f'cannot write {args.out}: {exc.strerror}') from None
    print(f'wrote {args.out} (handles: {", ".join(geometry.handles)})', file=sys.stderr)
    return 0


def build_parser():
    """Build the argument parser (exposed for tests and --help)."""
    p = argparse.ArgumentParser(
        prog='sinaflex-kinematics',
        description='Kinematics of the Sinaflex master handles: pose, Jacobian and dexterity '
                    'indices for joint angles [rad].')
    sub = p.add_subparsers(dest='command', required=True)
    fk = sub.add_parser('fk', help='pose, Jacobian and indices for one or more configurations',
                        description='Forward kinematics of one handle. Out-of-limit angles '
                                    'are computed and flagged.')
    fk.add_argument('--handle', required=True, choices=('left', 'right'))
    src = fk.add_mutually_exclusive_group(required=True)
    src.add_argument('--joints', nargs='+', metavar='RAD',
                     help='theta1 theta2 theta3 yaw pitch roll [rad]')
    src.add_argument('--batch', metavar='FILE.csv',
                     help='one configuration per row, 6 columns, optional header')
    fk.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    fk.add_argument('--json', action='store_true', help='print JSON (full double precision)')
    fk.add_argument('--index-point', choices=('rcm', 'ee'), default='rcm',
                    help='Jacobian the indices are computed from (default: rcm, the paper)')
    fk.add_argument('--characteristic-length', type=float, default=1.0, metavar='M',
                    help='divide the linear rows by this length [m] before the SVD '
                         '(default 1.0 = metres)')
    fk.set_defaults(func=cmd_fk)
    poses = sub.add_parser('poses', help='named poses of both handles as a table')
    poses.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    poses.set_defaults(func=cmd_poses)
    chk = sub.add_parser('check-geometry', help='validate a geometry YAML file')
    chk.add_argument('file')
    chk.set_defaults(func=cmd_check_geometry)
    urdf = sub.add_parser('urdf', help='write the URDF of the console (every handle)',
                          description='URDF of the console: base link console_base, links and '
                                      'joints prefixed left_ / right_, frames H_rcm and H_ee '
                                      'at the RCM and the EE point (docs/viewers.md).')
    urdf.add_argument('--geometry', metavar='FILE', help='geometry YAML (default: installed)')
    urdf.add_argument('--out', metavar='FILE', help='output file (default: standard output)')
    urdf.set_defaults(func=cmd_urdf)
    return p


def main(argv=None, out=None):
    """Console-script entry point; returns the exit code."""
    out = out or sys.stdout
    args = build_parser().parse_args(argv)
    try:
        if getattr(args, 'characteristic_length', 1.0) <= 0 or \
                not math.isfinite(getattr(args, 'characteristic_length', 1.0)):
            raise InputError('--characteristic-length must be a positive finite length [m]')
        return args.func(args, out)
    except InputError as exc:
        print(f'sinaflex-kinematics: error: {exc}', file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:
        return 0


if __name__ == '__main__':
    sys.exit(main())
