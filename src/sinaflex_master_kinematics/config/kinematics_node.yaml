# Default parameters of kinematics_node, generated from its parameter table
# (sinaflex_master_kinematics.ros.node_parameters.parameters_yaml; a test checks
# this file). Use: --ros-args --params-file FILE, or the launch file.
sinaflex_kinematics:
  ros__parameters:
    # geometry YAML; empty = the installed config/geometry.yaml
    geometry_file: ""
    # handles to serve (names defined in the geometry)
    handles: [left, right]
    # namespace of a handle's topics ({handle} is replaced by its name)
    topic_prefix_format: "{handle}"
    # separate: H/motor/joint_states and H/encoder/joint_states; joint_states: one joint_states
    #   topic with every joint of every handle (ros2_control's joint_state_broadcaster)
    #   (separate | joint_states)
    input_topics: separate
    # frame_id of every output (the base frame)
    base_frame: console_base
    # cycle: one output per driver cycle; on_any new sample; on_motor; on_encoder; timer: at
    #   timer_rate_hz (cycle | on_any | on_motor | on_encoder | timer)
    pairing_policy: cycle
    # cycle policy: a sample whose partner has not come within this time is paired with the
    #   other stream's latest [s] (range 0.0005 .. 1.0)
    pairing_timeout_s: 0.005
    # output rate of the timer policy [Hz] (range 1.0 .. 5000.0)
    timer_rate_hz: 1000.0
    # largest motor/encoder stamp difference that is paired [s] (range 0.0 .. 1.0)
    max_skew_s: 0.02
    # a stamp this far behind its stream's last one is a driver restart: pairing restarts
    #   instead of rejecting every later sample [s] (range 0.001 .. 3600.0)
    stamp_reset_s: 1.0
    # input QoS: sensor_data (best effort) or reliable (sensor_data | reliable)
    input_qos: sensor_data
    # input queue depth (range 1 .. 1000)
    input_depth: 100
    # output queue depth (reliable, keep last) (range 1 .. 10000)
    output_depth: 1000
    # a stream silent for longer marks its handle stale [s] (range 0.005 .. 60.0)
    input_deadline_s: 0.1
    # index watched for near_singular: manipulability (full J), translational or rotational
    #   (manipulability | translational | rotational)
    singularity_index: translational
    # near-singular when the index drops below (range 0.0 .. 1.0)
    singularity_enter_threshold: 0.1
    # no longer near-singular above (> enter) (range 0.0 .. 1.0)
    singularity_leave_threshold: 0.15
    # linear rows divided by this length for the full-J index [m] (range 1e-06 .. 100.0)
    characteristic_length_m: 1.0
    # /diagnostics rate [Hz]; health is judged over each period (range 0.1 .. 100.0)
    diagnostics_rate_hz: 1.0
    # handles/markers rate [Hz]; 0 = off (range 0.0 .. 100.0)
    markers_rate_hz: 10.0
    # joint_states (URDF joint names, for robot_state_publisher) rate [Hz]; 0 = off (range 0.0
    #   .. 1000.0)
    joint_states_rate_hz: 50.0
    # minimum period of repeated warnings [s] (range 0.0 .. 3600.0)
    log_throttle_s: 2.0
    # events (rclpy EventsExecutor) or single (SingleThreadedExecutor) (events | single)
    executor: events
    # SCHED_FIFO priority of the node's process; 0 = the normal scheduler (range 0 .. 99)
    realtime_priority: 0
    left:
      joint_names:       # the driver's name of each model joint
        theta1: theta1
        theta2: theta2
        theta3: theta3
        yaw: yaw
        pitch: pitch
        roll: roll
        gripper: gripper
    right:
      joint_names:       # the driver's name of each model joint
        theta1: theta1
        theta2: theta2
        theta3: theta3
        yaw: yaw
        pitch: pitch
        roll: roll
        gripper: gripper
