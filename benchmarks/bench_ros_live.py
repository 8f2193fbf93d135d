"""Benchmark of the live node (`dnbv live`, planner.io.ros.live_node): message in → outputs out
at 4 sensors, 30 Hz, over 60 s of a live cell fed at real time, and whether the node keeps up.

Data: the built dynamic sequence's 61 frames (4 Kinect depth images 512×424 uint16 mm, CameraInfo,
/tf_static, /joint_states at 50 Hz; the sensors' stamps 0, 2, 4, 6 ms after each frame's time, as
tests/sequence_bag.py writes them) looped to ``seconds`` (each loop's stamps shifted by 61/30 s).

* **in-process**: `LiveNode.on_message` called with each decoded message at its stamp (the
  process sleeps until then), the node's outputs collected in memory;
* **ROS 2**: a second process (tests/ros2_publisher.py ``--seconds``) publishes the messages at
  their stamps over Cyclone DDS on loopback; the node runs `planner.io.ros.ros2_transport.run`.
* **ROS 2 with the app**: `dnbv serve --live ros2` as it runs — the node `dnbv live --ros2` in
  its own process (its latency from its summary at Ctrl-C), the app in this one watching the
  cell and playing it (`dnbv_viz.live`; its drawing threads niced as `serve` nices them,
  `yield_to_node`), the publisher in a third.

Latency (`LiveNode.latency_ms`): per frame, from the arrival of the newest message it uses to its
decision published (a move's trajectory before it). Rows: median and p95 (the first frame
apart), frames decided of frames published, frames held (not fresh from every sensor). Prints
figures, never asserts; the machine's load is printed beside them.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

if not __package__:  # run as a script from a checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.base.checkout import REPO_DIR, load_module  # noqa: E402
from planner.io.ros.bag_messages import open_reader  # noqa: E402
from planner.io.ros.live_node import LiveNode, NodeSettings, latency_summary, parse_sensor_topics  # noqa: E402

SECONDS = 60.0
RATE_HZ = 30.0


def _live_cell():
    sys.path.insert(0, str(REPO_DIR / "tests"))  # tests/ helpers import each other by name
    return load_module("tests", "live_cell")


def write_cell_bag(folder: Path) -> tuple[Path, list[str]]:
    """The dynamic sequence's frames as a ROS 2 bag of depth images (tests/live_cell.py's)."""
    live_cell = _live_cell()
    from planner.io import dataset_build, datasets

    dataset_build.build_all()
    return live_cell.write_live_bag(datasets, folder)


def bag_messages(path: Path) -> list[tuple[str, int, object]]:
    """(topic, log time ns, rosbags message) in log order."""
    reader = open_reader(path)
    try:
        return [(c.topic, log, reader.deserialize(raw, c.msgtype)) for c, log, raw in reader.messages()]
    finally:
        reader.close()


def settings_for(sensors: list[str]) -> NodeSettings:
    topics = ",".join(f"{name}=/{name}/depth/image_raw" for name in sensors)
    return NodeSettings("world", parse_sensor_topics(topics), "predictive", 10, rate_hz=RATE_HZ)


def summary(node: LiveNode, published_frames: int, seconds: float) -> dict:
    frames = [d for d in node.decisions if d.get("frame") is not None]
    return {
        **latency_summary(node.latency_ms),
        "decided": len(frames),
        "published": published_frames,
        "held": sum(1 for d in frames if not d["fresh"]),
        "moves": sum(1 for d in frames if d["moved"]),
        "planning_ms": float(np.median([d["ms"] for d in frames[1:]])) if len(frames) > 1 else None,
        "seconds": seconds,
    }


def in_process(messages, sensors, seconds: float) -> dict:
    """The node's core fed at real time (module docstring)."""
    node = LiveNode(settings_for(sensors), lambda topic, kind, message: None)
    start = time.perf_counter()
    images = 0
    for topic, at, message in _live_cell().looped(messages, seconds):
        wait = start + at / 1e9 - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        node.on_message(topic, message)
        images += topic.endswith("/depth/image_raw")
    return summary(node, images // len(sensors), seconds)


def over_ros2(bag: Path, sensors, seconds: float) -> dict:
    """The node on Cyclone DDS (loopback, a domain of its own), a second process publishing."""
    from planner.io.ros import ros2_transport

    os.environ["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 50)
    os.environ.pop("CYCLONEDDS_URI", None)
    stop, started, out = threading.Event(), threading.Event(), {}

    def node() -> None:
        out["node"] = ros2_transport.run(settings_for(sensors), stop, started.set)

    thread = threading.Thread(target=node, daemon=True)
    thread.start()
    started.wait(30)
    env = {**os.environ, "PYTHONPATH": f"{REPO_DIR}{os.pathsep}{REPO_DIR / 'tests'}"}
    publisher = [sys.executable, str(REPO_DIR / "tests" / "ros2_publisher.py"), str(bag)]
    done = subprocess.run(publisher + ["--seconds", str(seconds)], env=env, capture_output=True, text=True)
    stop.set()
    thread.join(30)
    if done.returncode != 0 or "node" not in out:
        raise RuntimeError(f"ros2 publisher failed: {done.stderr.strip()}")
    sent = [int(x) for x in done.stdout.split() if x.isdigit()]
    return summary(out["node"], sent[-1] if sent else 0, seconds)


def with_app(bag: Path, sensors, seconds: float) -> dict:
    """`dnbv serve --live ros2` as it runs: the node in its own process (its summary read at
    Ctrl-C), the app in this one watching the cell and playing it; a second process publishing."""
    import json
    import signal

    from dnbv_viz import sources
    from dnbv_viz.app import Studio
    from dnbv_viz.live import start_live, yield_to_node
    from planner.cli.main import build_parser

    os.environ["ROS_DOMAIN_ID"] = str(200 + os.getpid() % 30)
    os.environ.pop("CYCLONEDDS_URI", None)
    topics = ",".join(f"{name}=/{name}/depth/image_raw" for name in sensors)
    args = build_parser().parse_args(
        ["serve", "--live", "ros2", "--world-frame", "world", "--topics", topics, "--start", "11", "--no-node"]
    )
    node = subprocess.Popen(
        [sys.executable, "-m", "planner.cli", "live", "--ros2", "--world-frame", "world", "--topics", topics]
        + ["--policy", "predictive", "--start", "11"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    extra, first, stop = start_live(args)
    env = {**os.environ, "PYTHONPATH": f"{REPO_DIR}{os.pathsep}{REPO_DIR / 'tests'}"}
    publisher = subprocess.Popen(
        [sys.executable, str(REPO_DIR / "tests" / "ros2_publisher.py"), str(bag), "--seconds", str(seconds)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    folder = Path(tempfile.mkdtemp())
    fps = []

    def app() -> None:  # as `dnbv serve --live` runs it: the app's threads niced, the node's process not
        yield_to_node()
        studio = Studio(
            dataset_dir=folder, port=0, catalog=sources.Catalog(folder, extra=extra), preload=False, per_client=False
        )
        try:
            session = studio.session
            if session.planning.select_scene(first):
                session.playback.set_playing(True)
                while publisher.poll() is None:
                    time.sleep(0.5)
                    fps.append(session.state.playback.fps)
                session.playback.set_playing(False)
        finally:
            studio.stop()

    try:
        drawing = threading.Thread(target=app, name="app")
        drawing.start()
        drawing.join()
    finally:
        publisher.wait()
        stop()
        node.send_signal(signal.SIGINT)
        out, _ = node.communicate(timeout=60)
    summary = json.loads(out.strip().splitlines()[-1])
    sent = [int(x) for x in (publisher.stdout.read() if publisher.stdout else "").split() if x.isdigit()]
    good = [f for f in fps if f == f]
    return {
        **summary["latency"],
        "decided": summary["frames"],
        "published": sent[-1] if sent else 0,
        "held": summary["held_frames"],
        "moves": summary["moves"],
        "planning_ms": float("nan"),
        "seconds": seconds,
        "app_fps": float(np.median(good)) if good else float("nan"),
    }


def _label(what: str, s: dict) -> str:
    return (
        f"live node, {what}: 4 sensors at 30 Hz for {s['seconds']:g} s, message in → out "
        f"(p95 {s['p95_ms']:.1f} ms, the planning's median {s['planning_ms']:.1f} ms; "
        f"frames decided {s['decided']} of {s['published']}, held {s['held']}, "
        f"moves {s['moves']}; load {os.getloadavg()[0]:.1f})"
    )


def run(repeats: int = 5, seconds: float | None = None) -> list[tuple[str, float]]:
    """Rows (label, median ms): one real-time run each, of `SECONDS` (10 s with repeats ≤ 3:
    `dnbv bench --quick`)."""
    seconds = seconds or (SECONDS if repeats > 3 else 10.0)
    with tempfile.TemporaryDirectory() as folder:
        bag, sensors = write_cell_bag(Path(folder))
        messages = bag_messages(bag)
        out = []
        s = in_process(messages, sensors, seconds)
        out.append((_label("in-process at real time", s), s["median_ms"]))
        try:
            import cyclonedds  # noqa: F401
        except ImportError:
            out.append(("live node over ROS 2 skipped (cyclonedds not installed: pip install '.[ros]')", float("nan")))
            return out
        s = over_ros2(bag, sensors, seconds)
        out.append((_label("over ROS 2 (Cyclone DDS, loopback, publisher in another process)", s), s["median_ms"]))
        s = with_app(bag, sensors, seconds)
        label = f"over ROS 2, `dnbv serve --live ros2` watching (the app drew {s['app_fps']:.1f} frames a second)"
        out.append((_label(label, s), s["median_ms"]))
        return out


if __name__ == "__main__":
    for label, value in run(seconds=float(sys.argv[1]) if len(sys.argv) > 1 else None):
        print(f"  {label:<110} {value:10.3f}")
