<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the package's nodes (rmw_fastrtps_cpp), loaded by default: the nodes
  set FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it is already set (docs/node.md).

  It changes one thing from Fast DDS's defaults: every DataWriter ignores a NACK for a sample
  for 10 ms after sending it (nackSupressionDuration, 0 by default). With 0, each sample sent
  to a reliable reader re-arms the suppression timer, which wakes the event thread once per
  sample and reader: at 1 kHz per handle with a recorder on four topics of both handles,
  8,000 thread wake-ups a second, most of what a reliable reader cost the node
  (bench/node_bench.py: node CPU 69-72 % -> 54-56 %, p99 latency 36-81 ms -> 3 ms).
  Repair is unchanged: a reader NACKs a lost sample again at the writer's next heartbeat
  (every 3 s, Fast DDS's default), and it is resent if still in the writer's history.
  The ROS QoS of each topic (reliability, history, depth, durability) still comes from the
  node; a profile of your own replaces this file: copy the <times> element into it.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="sinaflex_writer" is_default_profile="true">
    <times>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </nackSupressionDuration>
    </times>
  </publisher>
</profiles>
