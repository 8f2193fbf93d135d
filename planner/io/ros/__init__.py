"""ROS 1 / ROS 2 recordings: the bag source and its replay through the live planner."""
