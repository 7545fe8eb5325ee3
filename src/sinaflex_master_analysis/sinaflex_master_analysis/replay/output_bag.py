"""The replay's output bag: the recomputed topics, as the live node publishes them."""

import os

from sinaflex_master_kinematics.core.evaluation import evaluate


def write_output_bag(folder, results, models, opts, policy, chunk=20000):
    """Write H/measured_cp, H/dexterity and H/kinematics as a rosbag2 folder; its summary."""
    from std_msgs.msg import Header

    from sinaflex_master_kinematics.ros import conversions
    from sinaflex_master_analysis.bag.mcap_io import Rosbag2McapWriter
    os.makedirs(folder)
    name = os.path.basename(os.path.normpath(folder))
    path = os.path.join(folder, f'{name}_0.mcap')
    writer = Rosbag2McapWriter(path)
    for h, hr in results.items():
        for start in range(0, len(hr.t_ns), chunk):
            sl = slice(start, start + chunk)
            st = evaluate(models[h], hr.q[sl])
            for k in range(st.q.shape[0]):
                i = start + k
                one = _row(st, k)
                header = Header(stamp=conversions.ns_to_stamp(int(hr.t_ns[i])),
                                frame_id=opts.base_frame)
                t = int(hr.t_ns[i])
                writer.add(f'/{h}/measured_cp', 'geometry_msgs/msg/PoseStamped',
                           conversions.pose_stamped(header, one.R_base_ee, one.p_base_ee_m), t)
                writer.add(f'/{h}/dexterity', 'sinaflex_master_msgs/msg/Dexterity',
                           conversions.dexterity(header, h, one, False,
                                                 bool(hr.within_limits[i])), t)
                writer.add(f'/{h}/kinematics', 'sinaflex_master_msgs/msg/HandleKinematics',
                           conversions.handle_kinematics(header, h, one, float(hr.gripper[i]),
                                                         False), t)
    writer.close()
    return {'path': os.path.abspath(folder), 'files': [path]}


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
