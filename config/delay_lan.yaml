# Link preset: hospital LAN, ~1 ms one way.
/**:
  ros__parameters:
    delay_s: 0.001
    jitter_s: 0.0002
    jitter_distribution: normal
    jitter_correlation: 0.0
    loss_probability: 0.0
    preserve_order: true
