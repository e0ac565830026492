"""ROS 2 nodes: thin message edges around tissue_sim_ros.core (no physics here)."""
