"""What the three nodes share: parameters, graph discovery and QoS, stamps, diagnostics."""
