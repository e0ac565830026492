"""I/O: measurement and parameter files, phantom data, rosbag2 MCAP bags, replay, figures.

Uses mechanics and runtime.
"""
