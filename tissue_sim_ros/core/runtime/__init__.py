"""Runtime: the ROS-free cores of the nodes (force loop, latency process, release queue).

Uses :mod:`~tissue_sim_ros.core.mechanics` only.
"""
