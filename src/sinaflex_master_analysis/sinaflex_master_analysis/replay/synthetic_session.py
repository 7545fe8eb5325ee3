"""
Synthetic recorded sessions, written as ``ros2 bag record -s mcap`` writes them.

The console simulator's trajectory, sampled as its drivers would report it (raw readings
through the inverse transmissions), on the node's input topics ``/H/motor/joint_states`` and
``/H/encoder/joint_states``, beside what a recorder also picks up (``/rosout``,
``/parameter_events``, a ``/chatter`` string topic): for trying the replay without a console,
and for tests and benchmarks. The bag is a rosbag2 folder (metadata.yaml + DIR_0.mcap) or a
single .mcap; it appears under its name only once complete.
"""

import math

import numpy as np

from sinaflex_master_kinematics.core.geometry import ENCODER_JOINTS, MOTOR_JOINTS
from sinaflex_master_kinematics.sim.trajectory import driver_readings

from sinaflex_master_analysis.bag.cdr import FixedLayout
from sinaflex_master_analysis.bag.mcap_write import BagWriter, qos_profile

T0_NS = 1_797_000_000_000_000_000
JOINT_STATE = 'sensor_msgs/msg/JointState'
ENCODER_LAG_NS = 200_000
BLOCK = 2048            # samples per stream encoded and written at once


def _joint_state_layout(names, frame_id, with_velocity):
    n = len(names) if with_velocity else 0
    return FixedLayout(JOINT_STATE, {'header.frame_id': frame_id, 'name': list(names),
                                     'position': len(names), 'velocity': n, 'effort': n})


def _other_topics(writer, stamps, every):
    """
    Write a recorder's other topics.

    /rosout, /parameter_events and /chatter every ``every`` samples.
    """
    layouts = {
        '/rosout': ('rcl_interfaces/msg/Log', FixedLayout('rcl_interfaces/msg/Log', {
            'name': 'console_simulator', 'msg': 'publishing both handles',
            'file': 'console_simulator.py', 'function': 'tick'})),
        '/parameter_events': ('rcl_interfaces/msg/ParameterEvent', FixedLayout(
            'rcl_interfaces/msg/ParameterEvent', {
                'node': '/console_simulator', 'new_parameters': 0,
                'changed_parameters': 0, 'deleted_parameters': 0})),
        '/chatter': ('std_msgs/msg/String', FixedLayout('std_msgs/msg/String',
                                                        {'data': 'tick'})),
    }
    picked = stamps[::every]
    sec, nsec = np.divmod(picked, 1_000_000_000)
    for topic, (type_name, layout) in layouts.items():
        cid = writer.add_topic(topic, type_name, [qos_profile('reliable', 1000)])
        values = {}
        for path, dt, count in layout.columns:
            values[path] = np.zeros(len(picked) if count == 1 else (len(picked), count), dt)
        for prefix in ('stamp.', 'header.stamp.'):
            if prefix + 'sec' in values:
                values[prefix + 'sec'], values[prefix + 'nanosec'] = sec, nsec
        if 'level' in values:
            values['level'][:] = 20
        writer.write_samples(picked, [(cid, layout.encode(len(picked), values))])


def write_session(path, geometry, seconds=2.0, rate_hz=200.0, handles=('left', 'right'),
                  nan_every=0, extra_topics=True, chunk_size=1 << 20, fill_velocity=False,
                  layout=None, progress=None, keep_written=True, compression='zstd'):
    """
    Write a recorded session: motor and encoder JointStates of each handle at rate_hz.

    ``layout`` is 'folder' (rosbag2's) or 'file'; by default a path ending in .mcap is a
    single file. Every ``nan_every``-th encoder sample carries a NaN. Returns the list of
    (handle, stream, stamp_ns, names, positions) written (empty without keep_written);
    ``progress(n)`` gets the number of messages written; ``compression`` is the chunks'
    (zstd, lz4 or none).
    """
    layout = layout or ('file' if str(path).endswith('.mcap') else 'folder')
    n = int(seconds * rate_hz)
    written = []
    qos = [qos_profile('best_effort', 10)]       # the simulator's sensor-data QoS
    with BagWriter(path, layout=layout, chunk_size=chunk_size, compression=compression,
                   progress=progress) as w:
        streams = {}
        for h in handles:
            for stream, names in (('motor', MOTOR_JOINTS), ('encoder', ENCODER_JOINTS)):
                cid = w.add_topic(f'/{h}/{stream}/joint_states', JOINT_STATE, qos)
                streams[(h, stream)] = (cid, names, _joint_state_layout(names, '',
                                                                        fill_velocity))
        stamps_all = T0_NS + (np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
        for first in range(0, n, BLOCK):
            ks = range(first, min(first + BLOCK, n))
            stamps = stamps_all[first:first + len(ks)]
            for h in handles:
                readings = [driver_readings(geometry, h, k / rate_hz) for k in ks]
                motor = np.array([m for m, _ in readings], float)
                enc = np.array([e for _, e in readings], float)
                if nan_every:
                    enc[[i for i, k in enumerate(ks) if k % nan_every == nan_every - 1], 1] = \
                        math.nan
                for stream, pos, st in (('motor', motor, stamps),
                                        ('encoder', enc, stamps + ENCODER_LAG_NS)):
                    cid, names, lay = streams[(h, stream)]
                    sec, nsec = np.divmod(st, 1_000_000_000)
                    values = {'header.stamp.sec': sec, 'header.stamp.nanosec': nsec,
                              'position': pos}
                    if fill_velocity:
                        values['velocity'] = np.full(pos.shape, 0.5)
                        values['effort'] = np.full(pos.shape, 0.25)
                    w.write_samples(st, [(cid, lay.encode(len(st), values))])
                    if keep_written:
                        written.extend((h, stream, int(t), list(names), list(p))
                                       for t, p in zip(st.tolist(), pos.tolist()))
        if extra_topics and n:
            _other_topics(w, stamps_all, 50)
    written.sort(key=lambda row: row[2])        # the order a recorder receives them in
    return written
