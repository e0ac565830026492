rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  duration:
    nanoseconds: 3299642868
  starting_time:
    nanoseconds_since_epoch: 1797305885915054060
  message_count: 2718
  topics_with_message_count:
  - topic_metadata:
      name: /tissue/steps
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles: "- history: 3\n  depth: 0\n  reliability: 1\n  durability:\
        \ 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: ''
    message_count: 2714
  - topic_metadata:
      name: /tissue/loop_events
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles: "- history: 3\n  depth: 0\n  reliability: 1\n  durability:\
        \ 1\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n\
        \    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions:\
        \ false"
      type_description_hash: ''
    message_count: 4
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - live_palpation_0.mcap
  files:
  - path: live_palpation_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797305885915054060
    duration:
      nanoseconds: 3299642868
    message_count: 2718
  custom_data:
    tissue_sim_ros/step_record: '{"version": 1, "fields": ["step", "model_time_s",
      "depth_m", "depth_rate_m_per_s", "force_model_N", "force_out_N", "gain", "flags"],
      "flags": {"extrapolated": 1, "no_input": 2, "rejected": 4, "fading": 8, "resynced":
      16, "published": 32}}'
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
    tissue_sim_ros.fade_s: '0.5'
    tissue_sim_ros.max_rate_n_per_s: '1000.0'
    tissue_sim_ros.max_jump_m: '0.01'
    tissue_sim_ros.max_catchup_steps: '1000'
  ros_distro: jazzy
