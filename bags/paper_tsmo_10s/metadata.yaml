rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    vessel_formation.bag_layout: '1'
    vessel_formation.scenario: "scenario:\n  name: paper_formation\n  duration_s:
      10.0\n  rate_hz: 100.0\n  substeps: 4\n  lag_compensation: true\n  metrics:\n\
      \    tol_n: 0.001\n    ss_start_s: 10.0\nreference:\n  type: line\n  start:\n\
      \  - 75.0\n  - 72.65769467591625\n  course_deg: 90.0\n  speed_m_s: 0.2\ncontroller:\n\
      \  kp:\n  - 15.0\n  - 15.0\n  - 5.0\n  ki:\n  - 1.0\n  - 1.0\n  - 0.5\n  kd:\n\
      \  - 30.0\n  - 30.0\n  - 6.0\n  tau_max:\n  - 50.0\n  - 50.0\n  - 20.0\n  feedforward:
      false\nobservers:\n  default: tsmo\n  nonlinear_sign:\n    ke1: 275.0\n    ke2:
      100.25\n    ke3: 0.25\n    p: 97\n    q: 101\n    eps: 0.001\n  tsmo_sign:\n\
      \    ke1: 275.0\n    ke2: 100.25\n    ke3: 0.25\n    p: 97\n    q: 101\n   \
      \ eps: 0.001\n  nonlinear:\n    ke1: 275.0\n    ke2: 100.25\n    ke3: 0.25\n\
      \    p: 97\n    q: 101\n    eps: 0.001\n  tsmo:\n    ke1: 275.0\n    ke2: 100.25\n\
      \    ke3: 0.25\n    p: 97\n    q: 101\n    eps: 0.001\n  ecdo:\n    k0: 20.0\n\
      \  ftdo:\n    L: 1.0\n    lambda0: 1.5\n    lambda1: 1.1\ngraph:\n  leader:
      vessel_1\n  neighbours:\n    vessel_2:\n      vessel_1: 1.0\n      vessel_3:
      1.0\n    vessel_3:\n      vessel_1: 1.0\n      vessel_2: 1.0\nvessels:\n  vessel_1:\n\
      \    model:\n      name: cybership2\n      M:\n      - - 25.8\n        - 0.0\n\
      \        - 0.0\n      - - 0.0\n        - 24.6612\n        - 1.0948\n      -
      - 0.0\n        - 1.0948\n        - 2.76\n      D0:\n      - - 0.7225\n     \
      \   - 0.0\n        - 0.0\n      - - 0.0\n        - 0.8612\n        - -0.1079\n\
      \      - - 0.0\n        - -0.1052\n        - 1.9\n      D_abs_u:\n      - -
      1.3274\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n       \
      \ - 0.0\n      - - 0.0\n        - 0.0\n        - 0.0\n      D_uu:\n      - -
      5.8664\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n       \
      \ - 0.0\n      - - 0.0\n        - 0.0\n        - 0.0\n      D_abs_v:\n     \
      \ - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 36.2823\n\
      \        - 0.845\n      - - 0.0\n        - -5.0437\n        - -0.08\n      D_abs_r:\n\
      \      - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 8.05\n\
      \        - 3.45\n      - - 0.0\n        - -0.13\n        - 0.75\n    initial:\n\
      \      x_m: 75.0\n      y_m: 72.65769467591625\n      psi_deg: 59.99999999999999\n\
      \      nu:\n      - 0.0\n      - 0.0\n      - 0.0\n    offset_m:\n    - 0.0\n\
      \    - 0.0\n    disturbance:\n      type: sum_of_sines\n      axes:\n      -
      offset: -0.9\n        terms:\n        - amplitude: 2.0\n          omega_rad_s:
      0.02\n          phase_rad: -0.5235987755982988\n        - amplitude: 1.5\n \
      \         omega_rad_s: 0.3\n          phase_rad: 0.0\n      - offset: 1.3\n\
      \        terms:\n        - amplitude: 2.0\n          omega_rad_s: 0.02\n   \
      \       phase_rad: 0.0\n        - amplitude: 1.5\n          omega_rad_s: 0.1\n\
      \          phase_rad: 0.0\n      - offset: 0.0\n        terms:\n        - amplitude:
      -1.0\n          omega_rad_s: 0.09\n          phase_rad: 1.0471975511965976\n\
      \        - amplitude: -4.0\n          omega_rad_s: 0.01\n          phase_rad:
      0.0\n    disturbance_bound: 8.21\n    observer:\n      method: tsmo\n      ke1:
      275.0\n      ke2: 100.25\n      ke3: 0.25\n      p: 97\n      q: 101\n     \
      \ eps: 0.001\n  vessel_2:\n    model:\n      name: paper_follower\n      M:\n\
      \      - - 15.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 22.0\n\
      \        - 0.0\n      - - 0.0\n        - 0.0\n        - 2.5\n      D0:\n   \
      \   - - 25.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 25.0\n\
      \        - 0.0\n      - - 0.0\n        - 0.0\n        - 15.0\n      D_abs_u:\n\
      \      - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n      - - 0.0\n        - 0.0\n        - 0.0\n      D_uu:\n \
      \     - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n      - - 0.0\n        - 0.0\n        - 0.0\n      D_abs_v:\n\
      \      - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n      - - 0.0\n        - 0.0\n        - 0.0\n      D_abs_r:\n\
      \      - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n      - - 0.0\n        - 0.0\n        - 0.0\n    initial:\n\
      \      x_m: 50.0\n      y_m: 50.0\n      psi_deg: 29.999999999999996\n     \
      \ nu:\n      - 0.0\n      - 0.0\n      - 0.0\n    offset_m:\n    - -25.0\n \
      \   - -22.65769467591625\n    disturbance:\n      type: constant\n      value:\n\
      \      - 1.5\n      - -1.5\n      - 0.5\n    disturbance_bound: 2.18\n    observer:\n\
      \      method: tsmo\n      ke1: 275.0\n      ke2: 100.25\n      ke3: 0.25\n\
      \      p: 97\n      q: 101\n      eps: 0.001\n  vessel_3:\n    model:\n    \
      \  name: paper_follower\n      M:\n      - - 15.0\n        - 0.0\n        -
      0.0\n      - - 0.0\n        - 22.0\n        - 0.0\n      - - 0.0\n        -
      0.0\n        - 2.5\n      D0:\n      - - 25.0\n        - 0.0\n        - 0.0\n\
      \      - - 0.0\n        - 25.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 15.0\n      D_abs_u:\n      - - 0.0\n        - 0.0\n        - 0.0\n\
      \      - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n      D_uu:\n      - - 0.0\n        - 0.0\n        - 0.0\n \
      \     - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n      D_abs_v:\n      - - 0.0\n        - 0.0\n        - 0.0\n\
      \      - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n      D_abs_r:\n      - - 0.0\n        - 0.0\n        - 0.0\n\
      \      - - 0.0\n        - 0.0\n        - 0.0\n      - - 0.0\n        - 0.0\n\
      \        - 0.0\n    initial:\n      x_m: 100.0\n      y_m: 50.0\n      psi_deg:
      59.99999999999999\n      nu:\n      - 0.0\n      - 0.0\n      - 0.0\n    offset_m:\n\
      \    - 25.0\n    - -22.65769467591625\n    disturbance:\n      type: constant\n\
      \      value:\n      - 1.5\n      - -1.5\n      - 0.5\n    disturbance_bound:
      2.18\n    observer:\n      method: tsmo\n      ke1: 275.0\n      ke2: 100.25\n\
      \      ke3: 0.25\n      p: 97\n      q: 101\n      eps: 0.001\n"
  duration:
    nanoseconds: 10000000000
  files:
  - duration:
      nanoseconds: 10000000000
    message_count: 12013
    path: paper_tsmo_10s.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 12013
  relative_file_paths:
  - paper_tsmo_10s.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1
    topic_metadata:
      name: /vessel_formation/scenario
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 1001
    topic_metadata:
      name: /vessel_1/odom
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1001
    topic_metadata:
      name: /vessel_1/control_wrench
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_1/disturbance_true
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_1/disturbance_estimate
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_2/odom
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1001
    topic_metadata:
      name: /vessel_2/control_wrench
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_2/disturbance_true
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_2/disturbance_estimate
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_3/odom
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1001
    topic_metadata:
      name: /vessel_3/control_wrench
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_3/disturbance_true
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 1001
    topic_metadata:
      name: /vessel_3/disturbance_estimate
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  version: 9
