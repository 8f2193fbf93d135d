"""The simulator: Kinect V2 captures of a workcell from a spec."""
