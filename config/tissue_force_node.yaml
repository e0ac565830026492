# Defaults of tissue_force_node (ros2 run tissue_sim_ros tissue_force_node --ros-args --params-file <this>)
tissue_force_node:
  ros__parameters:
    rate_hz: 1000.0                  # loop and model step rate (read-only)
    model: wiechert-nonlinear        # preset (read-only)
    params: takacs-nonlinear         # parameter set name or YAML file (read-only); live values: tissue.<name>
    contact: point                   # point | distributed (read-only)
    distributed_params: takacs-specific   # per-m^2 set for contact = distributed
    indenter_radius_m: 0.01
    indenter_width_m: 0.025
    indenter_cell_m: 0.0001
    surface_point_m: [0.0, 0.0, 0.0] # a point of the undeformed surface, pose frame (m)
    surface_normal: [0.0, 0.0, 1.0]  # outward normal (towards the tool)
    frame_id: ""                     # wrench frame; empty: the pose's frame
    max_force_n: 50.0                # output saturation (N)
    extrapolate_max_s: 0.02          # longest depth extrapolation past the last pose (s)
    twist_fresh_s: 0.05              # a twist older than this is not used (s)
    max_catchup_steps: 1000          # most model steps one late tick may run
    diagnostics_rate_hz: 1.0
    qos_reliability: best_effort     # best_effort (sensor data) | reliable
