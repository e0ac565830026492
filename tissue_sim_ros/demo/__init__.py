"""Demo harnesses: the end-to-end story, the live ROS loop and the golden-bag recorder."""
