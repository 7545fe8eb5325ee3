# Default parameters of kinematics_node (see the parameter descriptions: `--ros-args
# --params-file` this file, or the launch file, which loads it).
sinaflex_kinematics:
  ros__parameters:
    geometry_file: ""                 # empty = the installed config/geometry.yaml
    handles: [left, right]
    topic_prefix_format: "{handle}"   # topics are {handle}/motor/joint_states, ...
    base_frame: console_base
    pairing_policy: cycle             # cycle | on_any | on_motor | on_encoder | timer
    pairing_timeout_s: 0.005          # cycle: a sample waits this long for its partner
    timer_rate_hz: 1000.0             # only with pairing_policy: timer
    max_skew_s: 0.02                  # motor/encoder samples further apart are not paired
    stamp_reset_s: 1.0                # a stamp this far back = driver restart: re-pair
    input_qos: sensor_data            # sensor_data (best effort) | reliable
    input_depth: 10
    output_depth: 10
    input_deadline_s: 0.1             # a driver silent this long marks its handle stale
    singularity_index: translational  # manipulability | translational | rotational
    singularity_enter_threshold: 0.10
    singularity_leave_threshold: 0.15
    characteristic_length_m: 1.0
    diagnostics_rate_hz: 1.0
    markers_rate_hz: 10.0
    log_throttle_s: 2.0
