rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    spin_att.time_base: '{"gps_minus_utc_s": 18, "leap_seconds_source": "brdc0010.22n
      LEAP SECONDS (agrees with the IERS table)", "stamps": "ros_utc_unix"}'
  duration:
    nanoseconds: 10000000000
  files:
  - duration:
      nanoseconds: 10000000000
    message_count: 3432
    path: mica_small.mcap
    starting_time:
      nanoseconds_since_epoch: 1640998782000000000
  message_count: 3432
  relative_file_paths:
  - mica_small.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1640998782000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 29
    topic_metadata:
      name: /gps/ephemeris
      offered_qos_profiles: []
      serialization_format: cdr
      type: spin_att_msgs/msg/GpsEphemeris
      type_description_hash: 
        RIHS01_feb9b11d145a0705d96549cdbc4075ba11fde68cf7e91089b8b63e6c4023e369
  - message_count: 1
    topic_metadata:
      name: /truth/line_bias
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/Float64
      type_description_hash: 
        RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
  - message_count: 11
    topic_metadata:
      name: /nav/receiver_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: spin_att_msgs/msg/ReceiverState
      type_description_hash: 
        RIHS01_6490ec67d82ba64816eb18a74ded54f6505dbde07754001766829a977cc38c0a
  - message_count: 1000
    topic_metadata:
      name: /mag/field
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/MagneticField
      type_description_hash: 
        RIHS01_e80f32f56a20486c9923008fc1a1db07bbb273cbbf6a5b3bfa00835ee00e4dff
  - message_count: 501
    topic_metadata:
      name: /truth/attitude
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/QuaternionStamped
      type_description_hash: 
        RIHS01_381add86c6c3160644d228ca342182c7fd6c7fab11c7a85ad817a9cc22dbac6e
  - message_count: 501
    topic_metadata:
      name: /tf
      offered_qos_profiles: []
      serialization_format: cdr
      type: tf2_msgs/msg/TFMessage
      type_description_hash: 
        RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
  - message_count: 501
    topic_metadata:
      name: /truth/angular_velocity
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: 
        RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 20
    topic_metadata:
      name: /rf/bursts
      offered_qos_profiles: []
      serialization_format: cdr
      type: spin_att_msgs/msg/RfBurst
      type_description_hash: 
        RIHS01_43b27cc1b50c63dc6c71332fbfc9da87b61633819fe33fdbcba7e6f03882b7c3
  - message_count: 2
    topic_metadata:
      name: /tf_static
      offered_qos_profiles: []
      serialization_format: cdr
      type: tf2_msgs/msg/TFMessage
      type_description_hash: 
        RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
  - message_count: 640
    topic_metadata:
      name: /truth/tracks
      offered_qos_profiles: []
      serialization_format: cdr
      type: spin_att_msgs/msg/SatTrack
      type_description_hash: 
        RIHS01_419028ac7d877735e622dd9fba4572fdb453be86d5e7dfd812e60c8eb12b89cc
  - message_count: 220
    topic_metadata:
      name: /truth/diff_phase
      offered_qos_profiles: []
      serialization_format: cdr
      type: spin_att_msgs/msg/DiffPhase
      type_description_hash: 
        RIHS01_0147920680347a20acb884d05b086e20e8af565c2562b4013f77e87ce9f2c5d3
  - message_count: 6
    topic_metadata:
      name: /hci/crossings
      offered_qos_profiles: []
      serialization_format: cdr
      type: spin_att_msgs/msg/HorizonCrossing
      type_description_hash: 
        RIHS01_f01f0829abfff7179f4f454ed27bd9737206b0db87761aa8f9fd8a1a652d6412
  version: 9
