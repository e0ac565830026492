# Link preset: Earth-orbit / lunar-distance teleoperation, ~2 s one way.
/**:
  ros__parameters:
    delay_s: 2.0
    jitter_s: 0.05
    jitter_distribution: normal
    jitter_correlation: 0.9
    loss_probability: 0.01
    loss_correlation: 0.5
    preserve_order: true
