"""Synthetic recorded sessions in the exact layout rosbag2 writes (MCAP, profile ros2, cdr).

The console simulator's trajectory, sampled as its drivers would report it (raw readings
through the inverse transmissions), for trying the replay without a console, and for tests
and benchmarks.
"""

import math

from sinaflex_master_kinematics.sim.trajectory import driver_readings
from sinaflex_master_kinematics.ros.conversions import make_joint_state
from sinaflex_master_kinematics.core.geometry import ENCODER_JOINTS, MOTOR_JOINTS

from sinaflex_master_analysis.bag.mcap_io import Rosbag2McapWriter

T0_NS = 1_797_000_000_000_000_000


def write_session(path, geometry, seconds=2.0, rate_hz=200.0, handles=('left', 'right'),
                  nan_every=0, extra_topics=True, chunk_size=1 << 20, fill_velocity=False):
    """A recorded session: motor and encoder JointStates of each handle at rate_hz.

    Returns the list of (handle, stream, stamp_ns, names, positions) written. Every
    ``nan_every``-th encoder sample carries a NaN. With extra_topics, a /chatter string topic
    is written too (replay must ignore it).
    """
    w = Rosbag2McapWriter(path, chunk_size=chunk_size)
    written = []
    n = int(seconds * rate_hz)
    for k in range(n):
        t = k / rate_hz
        stamp = T0_NS + int(t * 1e9)
        for h in handles:
            motor, enc = driver_readings(geometry, h, t)
            if nan_every and k % nan_every == nan_every - 1:
                enc[1] = math.nan
            for stream, names, pos, st in (('motor', MOTOR_JOINTS, motor, stamp),
                                           ('encoder', ENCODER_JOINTS, enc, stamp + 200_000)):
                msg = make_joint_state(st, names, pos)
                if fill_velocity:
                    msg.velocity = [0.5] * len(names)
                    msg.effort = [0.25] * len(names)
                w.add(f'/{h}/{stream}/joint_states', 'sensor_msgs/msg/JointState', msg, st)
                written.append((h, stream, st, list(names), pos))
        if extra_topics and k % 50 == 0:
            from std_msgs.msg import String
            w.add('/chatter', 'std_msgs/msg/String', String(data=f'tick {k}'), stamp)
    w.close()
    return written
