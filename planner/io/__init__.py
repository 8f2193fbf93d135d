"""Data in and out: the shipped datasets, the Kinect simulator, the benchmark scenes, ROS bags."""
