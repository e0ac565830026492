"""tissue_sim_ros: realistic soft-tissue reaction force for ROS 2 teleoperation and haptics.

The physics lives in the ROS-free :mod:`tissue_sim_ros.core`; nodes and the CLI are thin edges.
"""

__version__ = '0.1.0'
