<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the spin_att graph (spin-att graph, the launch file): every data writer
  sends its reliability heartbeat every 50 ms instead of Fast DDS's default 3 s.

  Why: a reliable reader acknowledges only when a heartbeat asks. Fast DDS piggybacks heartbeats
  on the data only once per socket buffer of bytes sent, so a writer of small messages
  (end markers, /tf, quaternions) waits for the periodic one: wait_for_all_acked, which every
  node calls before it exits and replay calls for back-pressure, then takes up to 3 s.
  Measured (pub/sub of 20000 x 101 B, wait_for_all_acked every 1000): 50.6 s of waits with the
  default, 0.76 s with 50 ms. The cost is one small packet per writer and reader every 50 ms.
  Only the heartbeat period is set; every QoS policy still comes from the nodes (rmw_fastrtps
  applies the ROS QoS on top of this default profile).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="spin_att_graph_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
