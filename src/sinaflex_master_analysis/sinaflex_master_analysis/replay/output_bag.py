"""
The replay's output bag: the recomputed outputs, as the live node publishes them.

Per handle H, every paired sample gives ``/H/measured_cp`` (geometry_msgs/PoseStamped, the EE
pose), ``/H/dexterity`` and ``/H/kinematics`` (sinaflex_master_msgs), stamped with the paired
sample's stamp (the newer input's, as the node stamps its outputs), ``frame_id`` the node's
``base_frame``, ``within_limits`` with the gripper rule and ``near_singular`` from the node's
hysteresis (core.monitor), run over the samples in order. The messages are encoded in blocks
(bag.cdr.FixedLayout) and written by bag.mcap_write in short time windows across handles.
"""

import numpy as np

from sinaflex_master_kinematics.core.evaluation import evaluate
from sinaflex_master_kinematics.core.kinematics import quaternion_from_rotation
from sinaflex_master_kinematics.core.monitor import SingularityHysteresis

from sinaflex_master_analysis.bag.cdr import FixedLayout
from sinaflex_master_analysis.bag.mcap_write import BagWriter, qos_profile

POSE = 'geometry_msgs/msg/PoseStamped'
DEXTERITY = 'sinaflex_master_msgs/msg/Dexterity'
KINEMATICS = 'sinaflex_master_msgs/msg/HandleKinematics'
WINDOW = 4096          # samples per handle and window (about 2-4 s at 1 kHz)


def near_singular_series(hr, singularity=None):
    """Return the node's near_singular flag after each sample of a HandleReplay."""
    hyst = singularity or SingularityHysteresis()
    field = {'manipulability': 'manipulability', 'translational': 'translational',
             'rotational': 'rotational'}[hyst.index]
    return np.array(hyst.run(hr.indices[field]), dtype=bool)


def output_topics(handle):
    """(topic, type) of the outputs written for a handle, in publishing order."""
    return [(f'/{handle}/measured_cp', POSE), (f'/{handle}/dexterity', DEXTERITY),
            (f'/{handle}/kinematics', KINEMATICS)]


class _HandleEncoder:
    """The three fixed layouts of one handle (its frame id and name never change)."""

    def __init__(self, handle, frame):
        self.pose = FixedLayout(POSE, {'header.frame_id': frame})
        self.dexterity = FixedLayout(DEXTERITY, {'header.frame_id': frame, 'handle': handle})
        self.kinematics = FixedLayout(KINEMATICS, {
            'header.frame_id': frame, 'handle': handle, 'jacobian_point': 'rcm',
            'jacobian_frame': frame})

    def encode(self, model, hr, rows, near, characteristic_length_m):
        """Return the (pose, dexterity, kinematics) payload arrays of the samples ``rows``."""
        st = evaluate(model, hr.q[rows], characteristic_length_m=characteristic_length_m)
        n = len(rows)
        idx = st.indices
        t = hr.t_ns[rows]
        sec, nsec = np.divmod(t, 1_000_000_000)
        quat = quaternion_from_rotation(st.R_base_ee)
        within = hr.within_limits[rows]
        near = near[rows]
        head = {'header.stamp.sec': sec, 'header.stamp.nanosec': nsec}

        def pose(prefix, p):
            out = {f'{prefix}position.{a}': p[:, k] for k, a in enumerate('xyz')}
            out.update({f'{prefix}orientation.{a}': quat[:, k] for k, a in enumerate('xyzw')})
            return out
        cp = self.pose.encode(n, {**head, **pose('pose.', st.p_base_ee_m)})
        dex = self.dexterity.encode(n, {
            **head, 'manipulability': idx.manipulability,
            'translational_inverse_condition': idx.translational_inverse_condition,
            'rotational_inverse_condition': idx.rotational_inverse_condition,
            'sigma_min': idx.sigma_min, 'near_singular': near, 'within_limits': within})
        cond = np.where(np.isfinite(idx.condition_number), idx.condition_number, np.inf)
        kin = self.kinematics.encode(n, {
            **head, 'joint_positions': hr.q[rows], 'gripper_position': hr.gripper[rows],
            **pose('rcm_pose.', st.p_base_rcm_m), **pose('ee_pose.', st.p_base_ee_m),
            'jacobian': st.jacobian_rcm_base.reshape(n, 36),
            'jacobian_ee': st.jacobian_ee_base.reshape(n, 36),
            'characteristic_length_m': np.full(n, float(idx.characteristic_length_m)),
            'sigma_min': idx.sigma_min, 'sigma_max': idx.sigma_max,
            'condition_number': cond, 'manipulability': idx.manipulability,
            'yoshikawa': idx.yoshikawa,
            'translational_inverse_condition': idx.translational_inverse_condition,
            'rotational_inverse_condition': idx.rotational_inverse_condition,
            'within_limits': within, 'interference_free': st.interference_free,
            'near_singular': near})
        return cp, dex, kin


def write_output_bag(path, results, models, base_frame, layout='folder', progress=None,
                     characteristic_length_m=1.0, singularity=None):
    """
    Write the outputs of every handle of a replay (HandleReplay per handle) as a rosbag2 bag.

    Returns {'path', 'files', 'topics': {topic: count}, 'near_singular_samples'}.
    ``progress(n)`` gets the number of messages written.
    """
    qos = [qos_profile('reliable', 10, 'volatile')]
    near = {h: near_singular_series(hr, SingularityHysteresis(
        singularity.index, singularity.enter, singularity.leave) if singularity else None)
        for h, hr in results.items()}
    with BagWriter(path, layout=layout, progress=progress) as writer:
        ids = {h: [writer.add_topic(t, ty, qos) for t, ty in output_topics(h)]
               for h in results}
        encoders = {h: _HandleEncoder(h, base_frame) for h in results}
        # Windows in time across handles: the k-th window of each handle covers the same
        # stretch of time when the handles run at the same rate; each is written whole.
        starts = {h: 0 for h in results}
        while any(starts[h] < len(hr.t_ns) for h, hr in results.items()):
            pending = [h for h, hr in results.items() if starts[h] < len(hr.t_ns)]
            edge = min(int(results[h].t_ns[min(starts[h] + WINDOW, len(results[h].t_ns)) - 1])
                       for h in pending)
            for h in pending:
                hr = results[h]
                end = int(np.searchsorted(hr.t_ns[starts[h]:], edge, side='right')) + starts[h]
                end = max(end, starts[h] + 1)
                rows = np.arange(starts[h], end)
                payloads = encoders[h].encode(models[h], hr, rows, near[h],
                                              characteristic_length_m)
                writer.write_samples(hr.t_ns[rows], list(zip(ids[h], payloads)))
                starts[h] = end
        counts = writer.topic_counts
        files = [writer.file_name]
    return {'path': writer.path, 'files': files, 'topics': counts,
            'near_singular_samples': {h: int(v.sum()) for h, v in near.items()}}
