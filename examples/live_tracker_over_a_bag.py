"""A live tracker over a ROS 1 / ROS 2 recording of the cell's sensors: frames in one at a time,
the arm's state and its move commands out (what a robot driver would execute).

    python examples/live_tracker_over_a_bag.py cell.bag world [predictive]

The bag holds the sensors' PointCloud2 or depth Image topics and their tf (see the docs: Your own
cell); ``world`` is the tf frame that is the planner's world.
"""

from __future__ import annotations

import sys

from planner import LiveTracker, PolicySettings, open_bag
from planner.perception.live_planner import sequence_sensor_frame


def main(argv: list[str]) -> int:
    bag, world = argv[0], argv[1]
    policy = argv[2] if len(argv) > 2 else "predictive"
    recording = open_bag(bag, world)  # the bag's frames at 30 Hz, its sensors and cell
    tracker = LiveTracker(recording.cell, policy, None, PolicySettings(), recording.rate_hz)
    for k in range(recording.n_frames):
        step = tracker.step(sequence_sensor_frame(recording, k))
        state = "in transit" if step.arm.held < 0 else f"holding view {step.arm.held + 1}"
        command = " — move commanded" if step.command is not None else ""
        print(f"frame {k}: {state}, target occluded in the camera: {bool(step.occluded)}{command}")
    metrics = tracker.run().metrics()
    print(f"{metrics['moves']} move(s), {100 * metrics['occluded_fraction']:.0f} % of frames occluded")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
