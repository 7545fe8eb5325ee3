<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the package's nodes (rmw_fastrtps_cpp), loaded by default: the nodes
  set FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it is already set (docs/node.md).

  It changes two things from Fast DDS's defaults, for every DataWriter:
  - A NACK for a sample is ignored for 10 ms after sending it (nackSupressionDuration, 0 by
    default). With 0, each sample sent to a reliable reader re-arms the suppression timer,
    which wakes the event thread once per sample and reader: at 1 kHz per handle with a
    recorder on four topics of both handles, 8,000 thread wake-ups a second, most of what a
    reliable reader cost the node (bench/node_bench.py: node CPU 69-72 % -> 54-56 %, p99
    latency 36-81 ms -> 3 ms).
  - A heartbeat every 50 ms (heartbeatPeriod, 3 s by default). The node keeps 1000 samples
    a topic for a reader that falls behind (output_depth); a reliable writer tracks every
    sample a reader has not yet acknowledged, and readers acknowledge when they get a
    heartbeat. With 3 s (and the piggybacked heartbeats every quarter of the history) those
    lists grew to hundreds of samples per reader and the p99 latency went from 0.9 to
    1.6 ms; with 50 ms, 0.9-1.1 ms (node_bench, interleaved). A lost sample is also repaired
    within 50 ms instead of 3 s.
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
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </publisher>
</profiles>
