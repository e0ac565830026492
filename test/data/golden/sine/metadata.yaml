rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  duration:
    nanoseconds: 1200000000
  starting_time:
    nanoseconds_since_epoch: 1000000000000
  message_count: 2400
  topics_with_message_count:
  - topic_metadata:
      name: /tool/pose
      type: geometry_msgs/msg/PoseStamped
      serialization_format: cdr
      offered_qos_profiles: "- history: 3\n  depth: 0\n  reliability: 2\n  durability:\
        \ 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
    message_count: 1200
  - topic_metadata:
      name: /tissue/wrench
      type: geometry_msgs/msg/WrenchStamped
      serialization_format: cdr
      offered_qos_profiles: "- history: 3\n  depth: 0\n  reliability: 2\n  durability:\
        \ 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
    message_count: 1200
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - sine_0.mcap
  files:
  - path: sine_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1000000000000
    duration:
      nanoseconds: 1200000000
    message_count: 2400
  custom_data:
    tissue_sim_ros.model: wiechert-nonlinear
    tissue_sim_ros.params: '{"k0": 2.03, "k1": 0.438, "k2": 0.102, "b1": 5073.0, "b2":
      39.24, "kappa0": 909.9, "kappa1": 1522.0, "kappa2": 81.18}'
    tissue_sim_ros.params_name: takacs-nonlinear
    tissue_sim_ros.step_s: '0.001'
    tissue_sim_ros.surface_point_m: '[0.0, 0.0, 0.0]'
    tissue_sim_ros.surface_normal: '[0.0, 0.0, 1.0]'
    tissue_sim_ros.max_force_n: '50.0'
    tissue_sim_ros.extrapolate_max_s: '0.02'
    tissue_sim_ros.twist_fresh_s: '0.05'
    tissue_sim_ros.input_timeout_s: '0.1'
    tissue_sim_ros.fade_s: '0.02'
    tissue_sim_ros.max_rate_n_per_s: '1000.0'
    tissue_sim_ros.start_ns: '1000000000000'
    tissue_sim_ros.scenario: sine
    tissue_sim_ros.link: None
  ros_distro: jazzy
