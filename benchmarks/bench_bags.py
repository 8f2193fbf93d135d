"""Benchmark of reading recordings (planner.io.ros.bag_source, issue 10): a 60 s, four-sensor, 30 Hz
PointCloud2 bag → synchronised planner frames, in ROS 1, ROS 2 sqlite3 and ROS 2 mcap storage.

* **first read**: `BagSource(...)` — open, discover the topics, read every message's header
  stamp and the tf tree, lay the 30 Hz frames and match the messages (no data kept);
* **frames**: iterating it — the streaming read of the messages, PointCloud2 decoding (structured
  view, NaN drop), the transform into the world frame (float32) and the frames' assembly;
* **total** per minute of recording, and the real-time factor 60 s / total (goal ≥ 5×).

Data: frame 30 of the built dynamic sequence (each Kinect's fused cloud, ≈34k points; else the
demo scene's clouds), in each sensor's optical frame, float32 x, y, z + 4 bytes of padding
(point_step 16, PCL's PointXYZ): 4 × 1800 messages, ≈3.9 GB a bag, plus /tf_static. The sensors'
stamps are 2 ms apart with ±1 ms of jitter. Each bag is written into a temporary folder (one
serialised message per sensor, its header stamp patched per message), read, and deleted; the
reads come from the page cache (the bag was just written), so this measures the decoder, not the
disk. Medians of 3 reads (1 with repeats ≤ 3, `dnbv bench --quick`): about 75 s for the three
storages with one read each, most of it writing the bags. Prints figures, never asserts.
"""

from __future__ import annotations

import shutil
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

if not __package__:  # run as a script from a checkout
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.base.checkout import load_benchmark, load_module  # noqa: E402
from planner.io.ros.bag_messages import POINTCLOUD2
from planner.io.ros.bag_source import BagSource

_writer = load_module("tests", "bag_writer")  # the tests' bag writer (tests/ is not installed)
STORAGES, BagWriter = _writer.STORAGES, _writer.BagWriter
SECONDS = 60
RATE_HZ = 30.0
EPOCH_NS = 1_700_000_000 * 10**9


def _scene():
    return load_benchmark("scenes").frame_30()


def write_bag(path: Path, storage: str, scene, seconds: float = SECONDS, rate_hz: float = RATE_HZ) -> int:
    """A ``seconds`` recording of the scene's clouds at ``rate_hz`` per sensor; returns its bytes."""
    rng = np.random.default_rng(0)
    with BagWriter(path, storage) as bag:
        static = [("world", s.name, s.transform_sensor_to_world) for s in scene.sensors]
        bag.write("/tf_static", bag.tf_message(static, EPOCH_NS), EPOCH_NS)
        templates = []
        for cloud in scene.clouds:
            pose = scene.sensor(cloud.sensor).transform_sensor_to_world
            points = ((cloud.points_in_world - pose[:3, 3]) @ pose[:3, :3]).astype(np.float32)
            message = bag.cloud_message(cloud.sensor, EPOCH_NS, points, point_step=16)
            templates.append((f"/{cloud.sensor}/points", bytearray(bag.serialize(message, POINTCLOUD2))))
        stamp_format = "<iI" if bag.ros2 else "<II"  # after the CDR header / the ROS 1 seq
        for k in range(int(seconds * rate_hz)):
            for i, (topic, raw) in enumerate(templates):
                stamp = EPOCH_NS + round(k * 1e9 / rate_hz) + i * 2_000_000 + int(rng.integers(-1_000_000, 1_000_000))
                struct.pack_into(stamp_format, raw, 4, stamp // 1_000_000_000, stamp % 1_000_000_000)
                bag.write_raw(topic, POINTCLOUD2, bytes(raw), stamp)
    return sum(p.stat().st_size for p in ([path] if path.is_file() else path.rglob("*")) if p.is_file())


def _read(path: Path) -> tuple[float, float, int, int]:
    """(first read s, frames s, frames, points) of one pass over the bag."""
    started = time.perf_counter()
    source = BagSource(path, "world", rate_hz=RATE_HZ)
    indexed = time.perf_counter()
    frames = points = 0
    for frame, _ in source:
        frames += 1
        points += sum(len(p) for p in frame.clouds.values())
    done = time.perf_counter()
    return indexed - started, done - indexed, frames, points


def run(repeats: int = 3, storages: tuple[str, ...] = STORAGES) -> list[tuple[str, float]]:
    tag, scene = _scene()
    out: list[tuple[str, float]] = []
    runs = 1 if repeats <= 3 else 3  # each run reads a minute of recording twice (`dnbv bench --quick`: 3)
    for storage in storages:
        folder = Path(tempfile.mkdtemp(prefix=f"dnbv-bench-bags-{storage}-"))
        try:
            path = folder / ("recording.bag" if storage == "ros1" else "recording")
            size = write_bag(path, storage, scene)
            samples = [_read(path) for _ in range(runs)]
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        first = float(np.median([s[0] for s in samples]))
        frames_s = float(np.median([s[1] for s in samples]))
        total = float(np.median([s[0] + s[1] for s in samples]))
        n_frames, points = samples[0][2], samples[0][3]
        label = f"[{tag}, {storage}, {SECONDS} s × 4 sensors × {RATE_HZ:g} Hz, {size / 1e9:.1f} GB]"
        out.append((f"{label} first read: stamps, tf, frame plan", 1e3 * first))
        out.append(
            (
                f"{label} {n_frames} frames: read + decode + world transform "
                f"({points / n_frames / 1e3:.0f}k points/frame)",
                1e3 * frames_s,
            )
        )
        out.append((f"{label} per frame, both reads", 1e3 * total / n_frames))
        out.append((f"{label} total: {SECONDS / total:.1f}× real time (goal ≥ 5×)", 1e3 * total))
    return out


if __name__ == "__main__":
    chosen = tuple(a for a in sys.argv[1:] if a in STORAGES) or STORAGES
    for label, value in run(storages=chosen):
        print(f"  {label:<120} {value:10.1f} ms")
