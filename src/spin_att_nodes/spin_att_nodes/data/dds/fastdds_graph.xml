<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the spin_att graph (spin-att graph, the launch file). Only four things are
  set; every QoS policy still comes from the nodes (rmw_fastrtps applies the ROS QoS on top of
  these default profiles).

  1. Writers send their reliability heartbeat every 50 ms instead of Fast DDS's default 3 s.
     A reliable reader acknowledges only when a heartbeat asks, and Fast DDS piggybacks
     heartbeats on the data only once per socket buffer of bytes sent, so a writer of small
     messages (end markers, /tf, quaternions) waits for the periodic one: wait_for_all_acked,
     which every node calls before it exits and replay calls for back-pressure, took up to 3 s.
     Measured (pub/sub of 20000 x 101 B, wait_for_all_acked every 1000): 50.6 s of waits with
     the default, 0.76 s with 50 ms.
  2. Readers and writers keep up to 100000 samples (Fast DDS's default: 5000). The topics are
     reliable keep-all: a node busy in a long computation (a mag/HCI batch solve) leaves its
     input in the reader's history, and past 5000 samples the reader rejected what arrived and
     the writer had to send it again and again (60 s flight, replay -> mag_hci -> record: the
     middleware threads of mag_hci 1.86 CPU s -> 0.45, replay 3.0 -> 1.7 CPU s, all 16.3 ->
     12.0 CPU s, loaded machine). Memory stays bounded by replay's ack_every_mb.
  3. Participants announce themselves every 250 ms instead of Fast DDS's default 3 s. Replay
     starts last (once every subscriber is in the graph) and its writers match the others'
     readers only when each of them has announced itself again after replay's first
     announcement: replay waited 2.6-2.8 s for its subscribers on the 60 s flight, 0.0-0.3 s
     with 250 ms, and the whole `spin-att graph` took 10.4-11.9 s against 13.0-14.5 s
     (interleaved, 2026-12-18). The lease duration stays 20 s; on loopback the announcements of
     ten participants cost nothing measurable.
  4. Type propagation is off (fastdds.type_propagation = disabled): Fast DDS then creates no
     TypeLookup service (two threads and four builtin endpoints per participant). Its reply
     thread (dds.tls.replies) crashed a node at start-up with a general protection fault in
     libfastdds 3.2.2 (kernel log; 2 of ~110 `spin-att graph` runs lost a node to SIGSEGV while
     the participants discovered each other, 2026-12-18). The graph's types are ROS types, matched
     by name; ROS's own type description service (what `ros2 topic echo` asks) is unchanged.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="spin_att_graph_participant" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property>
              <name>fastdds.type_propagation</name>
              <value>disabled</value>
            </property>
          </properties>
        </propertiesPolicy>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>250000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="spin_att_graph_writer" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>100000</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>100000</max_samples_per_instance>
          <allocated_samples>100</allocated_samples>
        </resourceLimitsQos>
      </topic>
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
    <data_reader profile_name="spin_att_graph_reader" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>100000</max_samples>
          <max_instances>1</max_instances>
          <max_samples_per_instance>100000</max_samples_per_instance>
          <allocated_samples>100</allocated_samples>
        </resourceLimitsQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
