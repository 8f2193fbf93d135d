"""A second DDS participant publishing a bag's messages at their stamps on ROS 2's wire (the ROS 2
transport's tests): ``python tests/ros2_publisher.py BAG [--speed S] [--part first|second|all]``.

Waits for the node's readers, publishes /tf_static and each CameraInfo's first message (again
every 0.5 s until the node says it tracks: `node_ready`), waits ``--settle`` s more, then every message in log
order at its stamp (÷ speed).
``--part``: the messages before the middle of the bag, after it, or all (a publisher restarted
mid-run: two processes). ``--silent TOPIC:A:B``: that topic's messages from A s to B s after
the first are not sent. ``--malformed TOPIC``: that topic's third message goes out 1 pixel narrower.
``--seconds S``: the bag's messages looped to S s (`live_cell.looped`: the benchmark's live cell).
Prints the number of frames sent (the fewest messages of a depth image topic)."""

from __future__ import annotations

import argparse
import sys
import time

from planner.io.ros.bag_messages import open_reader
from planner.io.ros.ros2_transport import Ros2Participant


def node_ready(dds: Ros2Participant, resend, timeout_s: float = 60.0) -> bool:
    """Whether the node, which has the cell (CameraInfo, tf), says it is tracking with no sensor
    data yet: a decision "no frame: silent …" on /dnbv/decisions (its start-up, a few seconds,
    over; else the first images would wait in its readers and the oldest be overwritten).
    ``resend()`` every 0.5 s meanwhile (the start-up messages again, as a camera driver publishes
    its CameraInfo with every image): a writer's match may be another reader's — the app's
    watcher — before the node's readers are up, and a message sent then never reaches the node."""
    import json

    reader = dds.reader("/dnbv/decisions", "std_msgs/msg/String")
    deadline = time.monotonic() + timeout_s
    last = time.monotonic()
    while time.monotonic() < deadline:
        for sample in reader.take(N=64):
            data = getattr(sample, "data", None)
            if data and str(json.loads(data).get("reason", "")).startswith("no frame"):
                return True
        if time.monotonic() - last > 0.5:
            resend()
            last = time.monotonic()
        time.sleep(0.05)
    return False


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("bag")
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--part", choices=("all", "first", "second"), default="all")
    p.add_argument("--settle", type=float, default=0.5)
    p.add_argument("--silent", default=None)
    p.add_argument("--malformed", default=None)
    p.add_argument("--seconds", type=float, default=None)
    args = p.parse_args(argv)
    reader = open_reader(__import__("pathlib").Path(args.bag))
    messages = [(c.topic, c.msgtype, log, reader.deserialize(raw, c.msgtype)) for c, log, raw in reader.messages()]
    reader.close()
    if args.seconds:
        from live_cell import looped

        types = {topic: msgtype for topic, msgtype, _, _ in messages}
        begin = messages[0][2]
        laps = looped([(t, log, m) for t, _, log, m in messages], args.seconds)
        messages = [(topic, types[topic], begin + at, message) for topic, at, message in laps]
    dds = Ros2Participant()
    for topic, msgtype in {(t, m) for t, m, _, _ in messages}:
        dds.writer(topic, msgtype)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # every writer matched by the node's readers
        if all(w.get_publication_matched_status().current_count > 0 for w in dds.writers.values()):
            break
        time.sleep(0.05)
    else:
        print("publisher: no reader matched", file=sys.stderr)
        return 1
    firsts: list[tuple[str, object]] = []  # every /tf_static message, each CameraInfo topic's first
    for topic, msgtype, _, message in messages:
        if topic == "/tf_static" or (msgtype.endswith("CameraInfo") and topic not in {t for t, _ in firsts}):
            firsts.append((topic, message))

    def send_firsts() -> None:
        for topic, message in firsts:
            dds.write(topic, message)

    send_firsts()
    if not node_ready(dds, send_firsts):
        print("publisher: the node did not start (no 'no frame' decision in 60 s)", file=sys.stderr)
        return 1
    time.sleep(args.settle)
    first, last = messages[0][2], messages[-1][2]
    middle = (first + last) // 2
    silent = None
    if args.silent:
        topic, a, b = args.silent.rsplit(":", 2)
        silent = (topic, first + int(float(a) * 1e9), first + int(float(b) * 1e9))
    counts: dict[str, int] = {}
    start = time.monotonic()
    for topic, _, log, message in messages:
        if (
            topic == "/tf_static"
            or (args.part == "first" and log >= middle)
            or (args.part == "second" and log < middle)
        ):
            continue
        if silent and topic == silent[0] and silent[1] <= log < silent[2]:
            continue
        counts[topic] = counts.get(topic, 0) + 1
        if topic == args.malformed and counts[topic] == 3:
            message.width -= 1
        wait = start + (log - (first if args.part != "second" else middle)) / 1e9 / args.speed - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        dds.write(topic, message)
    time.sleep(1.0)
    dds.close()
    print(min((n for t, n in counts.items() if t.endswith("image_raw")), default=0))
    return 0


if __name__ == "__main__":
    sys.exit(main())
