"""From sensor data to occluder counts: ray-cast and projective labelling, fusion, the watch
region, the live planner."""
