"""Real recordings in: ROS 1 and ROS 2 bags → the live planner's frames (issue 10).

`BagSource` reads a ROS 1 ``.bag`` file or a ROS 2 bag (its folder with ``metadata.yaml``, or its
``.db3`` / ``.mcap`` file: sqlite3 and mcap storage) through ``rosbags.highlevel.AnyReader`` and
serves `planner.live.SensorFrame`s at a fixed rate, each with a `FrameReport`.

Sensors. Per sensor one topic: ``sensor_msgs/PointCloud2`` (x, y, z float32 or float64 fields at
any offsets and point_step, organised or not, either endianness; NaN and (0, 0, 0) "no return"
points dropped) or a ``sensor_msgs/Image`` depth image (``16UC1``/``mono16`` in mm, ``32FC1`` in
m; NaN/negative = no return) with its ``sensor_msgs/CameraInfo`` (intrinsics from K, width,
height; the first message is used). Without ``topics`` the bag's topics are discovered: every
PointCloud2 topic whose frame is not the world frame, every Image topic with a depth encoding
(where one frame has several, those whose name contains "depth"); a frame with both a depth image
and a cloud keeps the depth image. The depth image's CameraInfo is ``<image's namespace>/
camera_info`` (ROS's convention), else the CameraInfo topic of the same frame. A sensor is named
after its message frame id ("/" → "_": its name is part of file names) unless named in
``topics``. Cloud sensors get Kinect V2 intrinsics (`planner.scene.Sensor` defaults): the planner
renders their clouds into depth images with them.

The message's frame must be the sensor's optical frame (z along the view, x right, y down: ROS's
``*_optical_frame``); a cloud sensor's clouds are served in the world frame, float32, and the
live labeller takes their points as already fused (as a built scene's clouds): a raw driver
cloud's stray points count as seen. Depth images are served as the bag holds them (uint16 mm or
float32 m); the labeller fuses their back-projections itself.

Extrinsics. The sensor pose (world ← frame id) and the robot base pose (world ← ``base_frame``,
default ``base_link``) are composed up the tf tree of ``/tf_static`` and ``/tf``
(``tf2_msgs/TFMessage``) to the world frame the user names, or come from a calibration file, or
both: a calibration entry replaces whatever tf says about that frame and the frames below it
compose onto it. A ``/tf`` edge takes its value at the first frame (the last message at or before
it, else the first); the cell's sensors are fixed, so a sensor chain that moves by more than
5 mm or 0.5° over the recording is reported in `BagSource.warnings`. No base frame in the tree:
the cell spec's base pose is kept (and said in the warnings).

Calibration file (JSON): one object, frame id → 4×4 rigid transform world ← frame (nested lists,
row-major, metres), e.g. ``{"kinect_1_rgb_optical_frame": [[1,0,0,0.9],[0,1,0,0.7],[0,0,1,1.3],
[0,0,0,1]], "base_link": [...]}``. Leading "/" of frame ids are ignored (tf1's "/world").

The arm. A ``sensor_msgs/JointState`` topic (``joints_topic``, default ``/joint_states`` where
the bag has it) gives each frame the UR10's configuration while the sensors captured
(`planner.live.SensorFrame.arm_joints`, URDF order; a joint name matches with a prefix too, e.g.
``ur10_elbow_joint``; other joints are ignored), linear between the messages around the frame's
time, none beyond them by more than the tolerance. The live planner takes the arm's own points out
of the watch region with it (`planner.sweep.near_arm`): without it a moving arm reads as an
occluder coming, and a parked one as an obstacle of every sweep.

Synchronisation. Message time = its header stamp (the bag's receive time where the stamp is 0).
Frames are laid every 1/rate_hz s over the span where every sensor has messages: from the latest
first message to the earliest last one (plus the tolerance, for sensors a few ms apart); frame k
takes, from each sensor, the message nearest its time if within ``tolerance_s`` (default half a
period; a tie goes to the earlier message). A sensor with none is *dropped* at that frame; a
sensor whose nearest message is the one the previous frame served is *stale* (no newer message
was nearer). Sensors whose stamps never overlap are an error.

A frame without a fresh message from every sensor is *held*, never skipped: each sensor without
one (dropped or stale) serves its last message again — the one the previous frame served; at
frame 0, its latest message at or before the frame's time (there is one: frames start at the
latest first message). Every frame therefore has data of every sensor and the frames stay evenly
spaced: the live tracker's clock is the frame count (`planner.tracker`), so skipping a frame
would shift time, and a frame with a sensor's data missing would read as that sensor seeing
nothing (no occluder). `FrameReport.held` names the held sensors per frame (its ``offsets`` give
the held data's age) and `BagSource.warnings` says how many frames held data. This one rule
(`_hold`) serves every reader of a bag: ``dnbv track --bag`` (offline, ``--policy``, ``--live``),
``dnbv serve --bag`` and ``dnbv import-bag``.

Depth units. The first depth image of each sensor with at least
`planner.projective.DEPTH_CHECK_MIN_PIXELS` valid pixels is checked against the sensor's range
(`planner.projective.check_depth_range`): most of them outside it is an InputError naming the
topic, the encoding's unit and the depths seen (a 16UC1 image not in mm). A unit error is in every
image; a later one mostly out of range (a hand over the lens) is no error.

Reading is streaming: construction reads the bag once for the messages' stamps (their headers;
no data is kept) and the tf tree, ``frames()`` / iteration read it once more and decode only the
messages a frame uses, holding only those not yet served (memory does not grow with the bag's
length); ``frame(k)`` fetches frame k's messages by their log time.

Bad input — a missing topic, an unknown frame id, a PointCloud2 without x, y, z, a truncated or
corrupt file, sensors whose stamps never overlap, a world frame not connected to a sensor —
raises `planner.errors.InputError`, one line naming the topic, frame or file.

The cell. `BagSource.cell_scene(template)`: the bag's sensors (and base pose, where the bag has
the base frame) in the template's cell — target, table normal, dome, workcell, voxel size, camera
mount, forced occlusions of a ``dnbv-scene/1`` spec (`load_cell_template`; its sensors and clouds
are ignored) or, without one, the demo workcell's (`default_cell`, `planner.synth.demo_scene`'s
geometry: built without its clouds' cost).

`import_bag` writes a bag as a dnbv sequence folder readable by
`planner.datasets.load_sequence_dir`, through a temporary folder renamed at the end:
``frame_NNNN/scene.json`` (``dnbv-scene/1``, notes: frame, stamp, dropped, stale, held, arm_joints, and
``cell``: the cell spec used) with per-sensor
``cloud_<sensor>.ply`` and ``depth_<sensor>.png`` + ``notes.depth_images`` by
`planner.datasets.write_capture` (the datasets' writer) — a cloud sensor's PLY is its points in
the workcell; a depth sensor's PNG is its image in mm and its PLY its back-projection fused as
the live raycast labeller fuses it — and ``sequence.json`` (``dnbv-sequence/1``: rate_hz,
frames; notes: the bag, sensors and topics, stamps, the per-frame report of offsets, dropped,
stale and held sensors, warnings). Every frame has every sensor's data (held where not fresh,
above); a frame with no point inside the workcell is left out (and marked "skipped" in the
report). `dnbv import-bag` runs it. `BagWriter` writes bags (the tests' and benchmarks').
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import struct
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.errors import InputError
from planner.files import remove_stale, write_failed, write_json
from planner.validate import parse_json

if TYPE_CHECKING:
    from planner.live import SensorFrame
    from planner.scene import Scene, Sensor

DEFAULT_RATE_HZ = 30.0
DEFAULT_BASE_FRAME = "base_link"
TF_TOPICS = ("/tf_static", "/tf")
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
JOINT_STATE = "sensor_msgs/msg/JointState"
DEFAULT_JOINTS_TOPIC = "/joint_states"
JOINT_STATE_GAP_S = 0.1  # s: a longer gap between joint states is reported (UR drivers publish at 125-500 Hz)
DEPTH_ENCODINGS = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}  # mm, mm, m
QUIET_READ_S = 0.5  # the first read reports progress only once it has taken this long (a bad bag: one line)
MOVING_TRANSLATION_M = 0.005  # a sensor chain moving more than this over the recording is reported
MOVING_ROTATION_RAD = math.radians(0.5)
_POINT_FIELD_TYPES = {7: "f4", 8: "f8"}  # sensor_msgs/PointField FLOAT32, FLOAT64

Progress = Callable[[str, float], None]


def _frame_name(frame_id: str) -> str:
    """A tf frame id without tf1's leading slash."""
    return frame_id.strip().lstrip("/")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


# ---------------------------------------------------------------- reading errors


def _read_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    errors: list[type[BaseException]] = [
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        OSError,
        EOFError,
        struct.error,
        KeyError,
        IndexError,
        AssertionError,  # rosbags asserts on record consistency
    ]
    with contextlib.suppress(ImportError):
        import apsw  # the sqlite3 storage's driver

        errors.append(apsw.Error)
    return tuple(errors)


@contextlib.contextmanager
def _reading(path: Path, what: str = "cannot read the bag"):
    """Turn the reader's own errors (a truncated or corrupt file) into one InputError naming it."""
    try:
        yield
    except InputError:
        raise
    except _read_errors() as error:
        detail = _one_line(" ".join(str(a) for a in error.args) or type(error).__name__)
        raise InputError(f"{path}: {what} (truncated or corrupt?): {detail}") from None


def _open_reader(path: Path):
    """An open AnyReader of the bag at ``path`` (InputError naming the file if it is not one)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise InputError(f"{path}: bag not found")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise InputError(f"{path}: not a ROS 2 bag folder (no metadata.yaml)")
    if path.is_file() and path.suffix not in (".bag", ".db3", ".mcap"):
        raise InputError(f"{path}: not a bag (expected a ROS 1 .bag file, or a ROS 2 bag folder, .db3 or .mcap file)")
    store = Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE  # for bags without definitions
    with _reading(path):
        reader = AnyReader([path], default_typestore=get_typestore(store))
        reader.open()
    return reader


def _first_message(reader, connections, path: Path):
    """The first message on ``connections`` deserialised, or None."""
    with _reading(path):
        messages = reader.messages(connections=connections)
        try:
            for connection, _, raw in messages:
                return reader.deserialize(raw, connection.msgtype)
        finally:
            messages.close()
    return None


def _header_stamp_ns(raw, is2: bool) -> int | None:
    """The message's header stamp (ns) read from its first bytes: ROS 1 ``uint32 seq, uint32 sec,
    uint32 nsec``; CDR a 4-byte encapsulation header (byte 1: 1 little-, 0 big-endian), then
    ``int32 sec, uint32 nanosec``. None if the bytes are not that."""
    if len(raw) < 12:
        return None
    if is2:
        if raw[0] != 0 or raw[1] not in (0, 1):
            return None
        sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
    else:
        sec, nsec = struct.unpack_from("<II", raw, 4)
    return sec * 1_000_000_000 + nsec


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


# ---------------------------------------------------------------- decoding


@dataclass(frozen=True)
class _CloudLayout:
    dtype: np.dtype  # structured: x, y, z at their offsets, itemsize point_step
    packed: bool  # x, y, z consecutive: one (3,) subarray field "p"


_LAYOUTS: dict[tuple, _CloudLayout] = {}


def cloud_layout(msg, topic: str) -> _CloudLayout:
    """The structured view of a PointCloud2's x, y, z (InputError naming the topic if it has none)."""
    fields = {f.name: f for f in msg.fields}
    key = (tuple((f.name, f.offset, f.datatype, f.count) for f in msg.fields), msg.point_step, bool(msg.is_bigendian))
    layout = _LAYOUTS.get(key)
    if layout is not None:
        return layout
    missing = [axis for axis in "xyz" if axis not in fields]
    if missing:
        raise InputError(
            f"topic {topic}: PointCloud2 without {', '.join(missing)} field(s) "
            f"(fields: {', '.join(fields) or 'none'}): expected x, y, z"
        )
    kinds = {fields[a].datatype for a in "xyz"}
    if len(kinds) != 1 or not kinds <= set(_POINT_FIELD_TYPES):
        raise InputError(
            f"topic {topic}: PointCloud2 x, y, z fields of datatype {sorted(kinds)}: "
            "expected FLOAT32 (7) or FLOAT64 (8), all three the same"
        )
    base = ">" if msg.is_bigendian else "<"
    kind = base + _POINT_FIELD_TYPES[kinds.pop()]
    size = np.dtype(kind).itemsize
    offsets = [int(fields[a].offset) for a in "xyz"]
    step = int(msg.point_step)
    if step < 1 or max(offsets) + size > step:
        raise InputError(f"topic {topic}: PointCloud2 point_step {step} does not hold its x, y, z fields {offsets}")
    packed = offsets[1] == offsets[0] + size and offsets[2] == offsets[0] + 2 * size
    if packed:
        dtype = np.dtype({"names": ["p"], "formats": [(kind, 3)], "offsets": [offsets[0]], "itemsize": step})
    else:
        dtype = np.dtype({"names": list("xyz"), "formats": [kind] * 3, "offsets": offsets, "itemsize": step})
    layout = _CloudLayout(dtype, packed)
    _LAYOUTS[key] = layout
    return layout


def decode_cloud(msg, topic: str) -> np.ndarray:
    """(N, 3) float32 points of a PointCloud2 in its own frame, NaN/inf and (0, 0, 0) dropped.
    Vectorised: a structured view of the data (organised clouds with row padding by strides)."""
    layout = cloud_layout(msg, topic)
    height, width = int(msg.height), int(msg.width)
    step, row = int(msg.point_step), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if height * width == 0:
        return np.zeros((0, 3), dtype=np.float32)
    row = row if row > 0 else width * step
    if row < width * step or data.size < (height - 1) * row + width * step:
        raise InputError(
            f"topic {topic}: PointCloud2 of {height}x{width} points (point_step {step}, row_step {row}) "
            f"holds only {data.size} bytes"
        )
    view = np.ndarray((height, width), dtype=layout.dtype, buffer=data, strides=(row, step))
    if layout.packed:
        points = np.array(view["p"], dtype=np.float32).reshape(-1, 3)  # one copy, native float32
    else:
        points = np.empty((height * width, 3), dtype=np.float32)
        for i, axis in enumerate("xyz"):
            points[:, i] = view[axis].reshape(-1)
    finite, nonzero = bool(np.isfinite(points).all()), bool(points.all())  # whole-array tests: fast
    if finite and nonzero:  # the common case of an unorganised cloud: nothing to drop
        return points
    # Per-column tests and a selection of 12-byte rows: numpy's row reductions and boolean row
    # indexing over 3 columns are 5-10x slower.
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    valid = np.isfinite(x + y + z) if not finite else np.ones(len(points), dtype=bool)
    if not nonzero:
        valid &= (x != 0) | (y != 0) | (z != 0)
    return points.view("V12").reshape(-1)[valid].view(np.float32).reshape(-1, 3)


def decode_depth(msg, topic: str) -> np.ndarray:
    """(H, W) depth image of a sensor_msgs/Image: uint16 mm (16UC1, mono16) or float32 m
    (32FC1, NaN/inf/negative → 0), native byte order, contiguous."""
    encoding = str(msg.encoding)
    if encoding not in DEPTH_ENCODINGS:
        raise InputError(
            f"topic {topic}: depth image encoding {encoding!r}: expected {', '.join(DEPTH_ENCODINGS)} "
            "(16UC1/mono16 in mm, 32FC1 in m)"
        )
    dtype = np.dtype((">" if msg.is_bigendian else "<") + DEPTH_ENCODINGS[encoding])
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    step = step if step > 0 else width * dtype.itemsize
    if (
        height < 1
        or width < 1
        or step < width * dtype.itemsize
        or data.size < (height - 1) * step + width * dtype.itemsize
    ):
        raise InputError(
            f"topic {topic}: depth image of {height}x{width} ({encoding}, step {step}) holds only {data.size} bytes"
        )
    view = np.ndarray((height, width), dtype=dtype, buffer=data, strides=(step, dtype.itemsize))
    if dtype.kind != "f":
        return np.ascontiguousarray(view, dtype=dtype.newbyteorder("="))  # may stay a view of the message
    image = np.array(view, dtype=dtype.newbyteorder("="))  # a copy: no return → 0 below
    image[~(image > 0) | ~np.isfinite(image)] = 0.0
    return image


def _camera_intrinsics(msg, topic: str) -> dict:
    """width, height, fx, fy, cx, cy of a CameraInfo (K is ``k`` in ROS 2, ``K`` in ROS 1)."""
    k = getattr(msg, "k", None)
    if k is None:
        k = getattr(msg, "K", None)
    k = np.asarray(k, dtype=np.float64).reshape(-1) if k is not None else np.zeros(0)
    width, height = int(msg.width), int(msg.height)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0 or width < 1 or height < 1:
        raise InputError(
            f"topic {topic}: CameraInfo without intrinsics (width {width}, height {height}, K {k.tolist()}): "
            "expected K with fx, fy > 0 (an uncalibrated camera?)"
        )
    return {
        "width": width,
        "height": height,
        "fx": float(k[0]),
        "fy": float(k[4]),
        "cx": float(k[2]),
        "cy": float(k[5]),
    }


# ---------------------------------------------------------------- tf and calibration


def _matrix_of(transform) -> np.ndarray:
    """4×4 of a geometry_msgs/Transform (translation, unit quaternion)."""
    t, q = transform.translation, transform.rotation
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError("zero or non-finite quaternion")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    matrix = np.eye(4)
    matrix[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    matrix[:3, 3] = [float(t.x), float(t.y), float(t.z)]
    if not np.all(np.isfinite(matrix)):
        raise ValueError("non-finite translation")
    return matrix


@dataclass
class _Edge:
    parent: str
    stamps: list[int] = field(default_factory=list)
    matrices: list[np.ndarray] = field(default_factory=list)  # parent ← child
    static: bool = False


class TfTree:
    """The tf tree of a recording: child → parent edges of ``/tf_static`` (the last value) and
    ``/tf`` (every value, by stamp); a static edge wins over a dynamic one for the same child."""

    def __init__(self) -> None:
        self.edges: dict[str, _Edge] = {}

    def add(self, parent: str, child: str, matrix: np.ndarray, stamp_ns: int, static: bool) -> None:
        edge = self.edges.get(child)
        if static:  # the last static value wins
            self.edges[child] = _Edge(parent, [stamp_ns], [matrix], static=True)
            return
        if edge is not None and edge.static:
            return
        if edge is None or edge.parent != parent:  # a new parent starts the edge's history afresh
            edge = self.edges[child] = _Edge(parent)
        edge.stamps.append(stamp_ns)
        edge.matrices.append(matrix)

    @property
    def frames(self) -> set[str]:
        return set(self.edges) | {e.parent for e in self.edges.values()}

    def edge(self, child: str, at_ns: int) -> tuple[str, np.ndarray, float, float] | None:
        """(parent, parent ← child at ``at_ns``, how far it moves over the recording (m, rad)) or None."""
        edge = self.edges.get(child)
        if edge is None:
            return None
        if len(edge.matrices) == 1:
            return edge.parent, edge.matrices[0], 0.0, 0.0
        order = np.argsort(np.asarray(edge.stamps), kind="stable")
        stamps = np.asarray(edge.stamps)[order]
        i = max(int(np.searchsorted(stamps, at_ns, side="right")) - 1, 0)
        chosen = edge.matrices[int(order[i])]
        stacked = np.stack(edge.matrices)  # (n, 4, 4): how far the edge strays from its chosen value
        moved = float(np.linalg.norm(stacked[:, :3, 3] - chosen[:3, 3], axis=1).max())
        cos = (np.einsum("ij,nij->n", chosen[:3, :3], stacked[:, :3, :3]) - 1.0) / 2.0  # trace(Rcᵀ R) = 1 + 2 cos
        turned = float(np.arccos(np.clip(cos, -1.0, 1.0)).max())
        return edge.parent, chosen, moved, turned

    def chain(
        self, frame: str, at_ns: int, stop: Callable[[str], bool] | None = None, where: str = ""
    ) -> tuple[str, np.ndarray, list[tuple[str, float, float]]]:
        """(the frame reached, it ← frame, [(child, moved m, turned rad)] of the edges walked): up
        the tree from ``frame`` to its root, or to the first frame where ``stop`` holds. A cycle is an
        InputError (prefixed with ``where``, e.g. the bag's path)."""
        matrix, walked, seen = np.eye(4), [], {frame}
        current = frame
        while True:
            if stop is not None and stop(current):
                return current, matrix, walked
            step = self.edge(current, at_ns)
            if step is None:
                return current, matrix, walked
            parent, edge_matrix, moved, turned = step
            if parent in seen:
                raise InputError(f"{where}tf tree: a cycle through frame {parent!r}")
            seen.add(parent)
            matrix = edge_matrix @ matrix
            walked.append((current, moved, turned))
            current = parent


def tf_connections(reader, path: Path) -> list:
    """The bag's /tf_static and /tf connections (InputError if one is not a TFMessage)."""
    connections = [c for c in reader.connections if c.topic in TF_TOPICS]
    for connection in connections:
        if connection.msgtype != TF_MESSAGE:
            raise InputError(f"{path}: topic {connection.topic}: type {connection.msgtype}, expected {TF_MESSAGE}")
    return connections


def add_tf_message(tree: TfTree, message, topic: str, path: Path) -> None:
    """Add a TFMessage of ``topic`` (/tf_static or /tf) to the tree."""
    for transform in message.transforms:
        parent, child = _frame_name(transform.header.frame_id), _frame_name(transform.child_frame_id)
        try:
            matrix = _matrix_of(transform.transform)
        except ValueError as error:
            raise InputError(f"{path}: topic {topic}: transform {parent} → {child}: {error}") from None
        tree.add(parent, child, matrix, _stamp_ns(transform.header), topic == "/tf_static")


def read_tf(reader, path: Path) -> TfTree:
    """The tf tree of the bag's /tf_static and /tf topics (empty if it has neither)."""
    tree = TfTree()
    connections = tf_connections(reader, path)
    if connections:
        with _reading(path):
            for connection, _, raw in reader.messages(connections=connections):
                add_tf_message(tree, reader.deserialize(raw, connection.msgtype), connection.topic, path)
    return tree


def read_calibration(path) -> dict[str, np.ndarray]:
    """frame id → 4×4 world ← frame of a calibration JSON file (module docstring)."""
    from planner.robot import validate_rigid

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"{path}: not a valid calibration JSON file ({_one_line(str(error))})") from None
    table = parse_json(text, str(path), "a valid calibration JSON file")
    if not isinstance(table, dict) or not table:
        raise InputError(f"{path}: expected an object of frame id → 4x4 world←frame transform")
    poses = {}
    for frame, value in table.items():
        try:
            validate_rigid(value, f"'{frame}'")
        except ValueError as error:
            raise InputError(f"{path}: frame {error}") from None
        poses[_frame_name(frame)] = np.asarray(value, dtype=np.float64)
    return poses


class _Poses:
    """world ← frame from the calibration and the tf tree (module docstring)."""

    def __init__(self, tree: TfTree, calibration: Mapping[str, np.ndarray], world: str, at_ns: int, path: Path):
        self.tree, self.calibration, self.world, self.at_ns, self.path = tree, calibration, world, at_ns, path

    def known(self, frame: str) -> bool:
        return frame == self.world or frame in self.calibration or frame in self.tree.frames

    def pose(self, frame: str, what: str) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
        """(world ← frame, the tf edges walked with how far each moves); InputError naming ``what``."""
        if not self.known(frame):
            frames = sorted(self.tree.frames | set(self.calibration))
            raise InputError(
                f"{what}: unknown frame id {frame!r}: not in the tf tree (/tf_static, /tf) nor the calibration "
                f"(frames: {', '.join(frames) or 'none'})"
            )
        root, matrix, walked = self.tree.chain(
            frame, self.at_ns, lambda f: f in self.calibration or f == self.world, f"{self.path}: "
        )
        if root in self.calibration:
            return self.calibration[root] @ matrix, walked
        if root == self.world:
            return matrix, walked
        if self.world in self.tree.frames:
            world_root, root_from_world, world_walked = self.tree.chain(self.world, self.at_ns)
            if world_root == root:
                return np.linalg.inv(root_from_world) @ matrix, walked + world_walked
            where = f"{self.world!r} hangs under {world_root!r}"
            if world_root == self.world:
                where = f"{self.world!r} is the root of another tree"
        else:
            where = f"{self.world!r} is not in the tf tree"
        raise InputError(
            f"{what}: world frame {self.world!r} is not connected to frame {frame!r} in the tf tree "
            f"({frame!r} hangs under {root!r}, {where}; give the frame in a calibration file?)"
        )


# ---------------------------------------------------------------- streams and frames


@dataclass(frozen=True, eq=False)
class SensorStream:
    """One sensor's topic: ``kind`` "cloud" or "depth", its message frame id, its CameraInfo
    topic (depth), and per message in reading order the log time and the stamp (ns)."""

    name: str
    kind: str
    topic: str
    frame_id: str
    info_topic: str | None
    log_ns: np.ndarray
    stamps_ns: np.ndarray
    intrinsics: dict | None = None

    @property
    def n_messages(self) -> int:
        return len(self.stamps_ns)

    def describe(self) -> dict:
        out = {"topic": self.topic, "kind": self.kind, "frame_id": self.frame_id, "messages": self.n_messages}
        if self.info_topic:
            out["camera_info"] = self.info_topic
        return out


@dataclass(frozen=True)
class FrameReport:
    """Frame ``index`` at ``stamp`` (s): per sensor the offset (s) of the message it serves from
    the frame time (a held one's: how old its data are, negative); the sensors dropped (no message
    within the tolerance) and stale (the previous frame's message again), whose last data are
    held (module docstring)."""

    index: int
    stamp: float
    offsets: dict[str, float]
    dropped: tuple[str, ...] = ()
    stale: tuple[str, ...] = ()

    @property
    def held(self) -> tuple[str, ...]:
        """The sensors without a fresh message at this frame (dropped, then stale): their last data served."""
        return self.dropped + self.stale

    def to_json(self) -> dict:
        return {
            "frame": self.index,
            "stamp": self.stamp,
            "offsets_ms": {name: round(1e3 * dt, 3) for name, dt in self.offsets.items()},
            "dropped": list(self.dropped),
            "stale": list(self.stale),
            "held": list(self.held),
        }


def _plan(
    streams: list[SensorStream], rate_hz: float, tolerance_ns: int, path: Path
) -> tuple[int, np.ndarray, np.ndarray]:
    """(first frame time ns, frame times (K,) ns, chosen message (K, S) int64, −1 = dropped)."""
    firsts = [int(s.stamps_ns.min()) for s in streams]
    lasts = [int(s.stamps_ns.max()) for s in streams]
    t0, t1 = max(firsts), min(lasts)
    if t1 < t0 - tolerance_ns:
        late, early = int(np.argmax(firsts)), int(np.argmin(lasts))
        raise InputError(
            f"{path}: the sensors' stamps never overlap: {streams[late].name} ({streams[late].topic}) starts at "
            f"{firsts[late] / 1e9:.3f} s, after {streams[early].name} ({streams[early].topic}) ends at "
            f"{lasts[early] / 1e9:.3f} s"
        )
    period = 1e9 / rate_hz
    n_frames = max(int(math.floor((t1 + tolerance_ns - t0) / period + 1e-6)) + 1, 1)  # the last within reach
    times = t0 + np.round(np.arange(n_frames) * period).astype(np.int64)
    choice = np.full((n_frames, len(streams)), -1, dtype=np.int64)
    for s, stream in enumerate(streams):
        order = np.argsort(stream.stamps_ns, kind="stable")
        stamps = stream.stamps_ns[order]
        after = np.clip(np.searchsorted(stamps, times, side="left"), 0, len(stamps) - 1)
        before = np.clip(after - 1, 0, len(stamps) - 1)
        d_after, d_before = np.abs(stamps[after] - times), np.abs(times - stamps[before])
        nearest = np.where(d_before <= d_after, before, after)
        distance = np.minimum(d_before, d_after)
        choice[:, s] = np.where(distance <= tolerance_ns, order[nearest], -1)
    return t0, times, choice


def _hold(streams: list[SensorStream], times: np.ndarray, choice: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(served (K, S) int64: the message each frame serves of each sensor, fresh (K, S) bool):
    a sensor without a fresh message at a frame — none within the tolerance (−1 in ``choice``),
    or the message the previous frame served — holds its last one: the previous frame's; at frame
    0, its latest message at or before the frame's time (its first, if none: not in a `_plan`,
    whose frames start at the latest first message). The one rule of a bag's frames (module
    docstring: held, never skipped)."""
    served = choice.copy()
    frames = np.arange(len(times))
    for s, stream in enumerate(streams):
        column = served[:, s]
        if column[0] < 0:
            order = np.argsort(stream.stamps_ns, kind="stable")
            at = int(np.searchsorted(stream.stamps_ns[order], times[0], side="right")) - 1
            column[0] = order[max(at, 0)]
        last_known = np.maximum.accumulate(np.where(column >= 0, frames, 0))  # forward fill of the −1s
        served[:, s] = column[last_known]
    fresh = choice >= 0
    fresh[1:] &= choice[1:] != served[:-1]
    return served, fresh


def _spans(indices: Iterable[int], limit: int = 8) -> str:
    """'1-5, 9, 12-14' of sorted frame indices (the first ``limit`` runs, then '…')."""
    runs: list[list[int]] = []
    for i in indices:
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    text = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:limit])
    return text + (", …" if len(runs) > limit else "")


def held_note(reports: list[FrameReport]) -> str | None:
    """One line on the frames that held a sensor's last data (None if every frame was fresh):
    how many, which, per sensor how many frames, and the oldest data served."""
    held = [r for r in reports if r.held]
    if not held:
        return None
    per_sensor: dict[str, int] = {}
    for r in held:
        for name in r.held:
            per_sensor[name] = per_sensor.get(name, 0) + 1
    oldest = max(-r.offsets[name] for r in held for name in r.held if name in r.offsets)
    return (
        f"{len(held)} of {len(reports)} frames lack a fresh message from every sensor (frames "
        f"{_spans(r.index for r in held)}): held, each such sensor's last data served again ("
        + ", ".join(f"{name} {n}" for name, n in per_sensor.items())
        + f" frame(s); the oldest {max(oldest, 0.0):.3f} s old)"
    )


class BagSource:
    """A recording as planner frames (module docstring).

    path: ROS 1 .bag file or ROS 2 bag (folder, .db3 or .mcap). world_frame: the tf frame the
    planner's world is. topics: None (discover), {sensor name: topic} or [topic, ...] (named by
    frame id); a depth image topic may name its CameraInfo as "IMAGE:INFO". rate_hz: frames per
    second; tolerance_s: how far a message may be from its frame's time (default half a period).
    calibration: a calibration JSON path or {frame: 4×4 world ← frame}. base_frame: the robot
    base's tf frame. progress(message, fraction) follows the first read once it has taken 0.5 s.

    ``sensors`` (planner Sensors), ``n_frames``, ``stamps`` (s), ``reports``, ``frame(k)``,
    iteration / ``frames()`` → (SensorFrame, FrameReport), ``base_pose``, ``warnings``,
    ``cell_scene(template)``. Close it (or use it as a context) to release ``frame(k)``'s reader."""

    def __init__(
        self,
        path,
        world_frame: str,
        topics: Mapping[str, str] | Iterable[str] | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
        tolerance_s: float | None = None,
        calibration: str | Path | Mapping[str, Any] | None = None,
        base_frame: str | None = DEFAULT_BASE_FRAME,
        progress: Progress | None = None,
        joints_topic: str | None = DEFAULT_JOINTS_TOPIC,
    ):
        self.path = Path(path)
        self.joints_topic = joints_topic
        if not isinstance(world_frame, str) or not _frame_name(world_frame):
            raise InputError(f"world frame: expected a tf frame name, got {world_frame!r}")
        self.world_frame = _frame_name(world_frame)
        if (
            isinstance(rate_hz, bool)
            or not isinstance(rate_hz, (int, float))
            or not math.isfinite(rate_hz)
            or rate_hz <= 0
        ):
            raise InputError(f"rate: expected a number of frames per second > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        if tolerance_s is None:
            tolerance_s = 0.5 / self.rate_hz
        if isinstance(tolerance_s, bool) or not isinstance(tolerance_s, (int, float)) or not tolerance_s >= 0:
            raise InputError(f"tolerance: expected seconds ≥ 0, got {tolerance_s!r}")
        if not math.isfinite(tolerance_s):
            raise InputError(f"tolerance: expected finite seconds, got {tolerance_s!r}")
        self.tolerance_s = float(tolerance_s)
        self.base_frame = _frame_name(base_frame) if base_frame else None
        if isinstance(calibration, Mapping):
            from planner.robot import validate_rigid

            poses = {}
            for frame, value in calibration.items():
                try:
                    validate_rigid(value, f"calibration frame '{frame}'")
                except ValueError as error:
                    raise InputError(str(error)) from None
                poses[_frame_name(frame)] = np.asarray(value, dtype=np.float64)
            self.calibration = poses
        else:
            self.calibration = read_calibration(calibration) if calibration is not None else {}
        self.warnings: list[str] = []
        self._reader = None
        self._cache: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()

        reader = _open_reader(self.path)
        try:
            self.is_ros2 = bool(reader.is2)
            chosen = self._choose_topics(reader, topics)
            self._joints_connections = self._joint_state_connections(reader, joints_topic)
            self.streams, self.tf = self._index(reader, chosen, progress)
            tolerance_ns = int(round(self.tolerance_s * 1e9))
            self._t0, self._times, chosen_messages = _plan(self.streams, self.rate_hz, tolerance_ns, self.path)
            self._choice, self._fresh = _hold(self.streams, self._times, chosen_messages)  # what each frame serves
            self._dropped = chosen_messages < 0  # (K, S): no message within the tolerance
        except InputError as error:  # every message names the bag
            if str(self.path) in str(error):
                raise
            raise InputError(f"{self.path}: {error}") from None
        finally:
            with contextlib.suppress(Exception):
                reader.close()
        self._poses = _Poses(self.tf, self.calibration, self.world_frame, self._t0, self.path)
        self.sensors = tuple(self._sensor(stream) for stream in self.streams)
        self.base_pose = self._base_pose(base_frame is not None)
        self.reports = self._reports()
        note = held_note(self.reports)
        if note:
            self.warnings.append(note)
        spans = [(s.name, s.stamps_ns.min() / 1e9, s.stamps_ns.max() / 1e9) for s in self.streams]
        lo, hi = min(a for _, a, _ in spans), max(b for _, _, b in spans)
        reach = self.tolerance_s + 1.0 / self.rate_hz
        if self._times[0] / 1e9 - lo > reach or hi - self._times[-1] / 1e9 > reach:
            self.warnings.append(
                f"frames cover {self._times[0] / 1e9:.3f}..{self._times[-1] / 1e9:.3f} s, where every sensor has "
                "messages (" + ", ".join(f"{n} {a:.3f}..{b:.3f} s" for n, a, b in spans) + ")"
            )
        self.warnings += self._joint_state_warnings()
        self._units_checked = [stream.kind != "depth" for stream in self.streams]  # a depth sensor's units
        self._rotations = [s.transform_sensor_to_world[:3, :3].T.astype(np.float32) for s in self.sensors]
        self._translations = [s.transform_sensor_to_world[:3, 3].astype(np.float32) for s in self.sensors]

    # ------------------------------------------------------------ construction

    def _topic_table(self, reader) -> dict[str, tuple[str | None, list]]:
        table: dict[str, tuple[str | None, list]] = {}
        for connection in reader.connections:
            msgtype, connections = table.get(connection.topic, (connection.msgtype, []))
            if msgtype != connection.msgtype:
                msgtype = None  # one topic, several types
            connections.append(connection)
            table[connection.topic] = (msgtype, connections)
        return table

    def _peek(self, reader, table, topic: str):
        """The first message of ``topic`` deserialised, or None if it has none."""
        return _first_message(reader, table[topic][1], self.path)

    def _choose_topics(self, reader, topics) -> list[dict]:
        table = self._topic_table(reader)
        known = ", ".join(f"{t} ({m or 'several types'})" for t, (m, _) in sorted(table.items())) or "none"
        if topics is None:
            return self._discover(reader, table, known)
        wanted: list[tuple[str | None, str]] = (
            [(name, topic) for name, topic in topics.items()]
            if isinstance(topics, Mapping)
            else [(None, topic) for topic in topics]
        )
        if not wanted:
            raise InputError("topics: expected at least one sensor topic")
        chosen = []
        for name, spec in wanted:
            if not isinstance(spec, str) or not spec:
                raise InputError(f"topics: sensor {name!r}: expected a topic name, got {spec!r}")
            topic, _, info = spec.partition(":")
            label = f"topic {topic}" + (f" (sensor {name})" if name else "")
            if topic not in table:
                raise InputError(f"{self.path}: {label} is not in the bag (topics: {known})")
            msgtype = table[topic][0]
            if msgtype not in (POINTCLOUD2, IMAGE):
                raise InputError(f"{self.path}: {label}: type {msgtype}, expected {POINTCLOUD2} or a depth {IMAGE}")
            first = self._peek(reader, table, topic)
            if first is None:
                raise InputError(f"{self.path}: {label} has no message")
            if msgtype == POINTCLOUD2:
                cloud_layout(first, topic)
                chosen.append(self._entry(name, "cloud", topic, first, None))
                continue
            decode_depth_encoding_check(first, topic)
            if info:
                if info not in table:
                    raise InputError(
                        f"{self.path}: topic {info} (CameraInfo of {topic}) is not in the bag (topics: {known})"
                    )
                if table[info][0] != CAMERA_INFO:
                    raise InputError(f"{self.path}: topic {info}: type {table[info][0]}, expected {CAMERA_INFO}")
            else:
                info = self._info_topic(reader, table, topic, _frame_name(first.header.frame_id))
            chosen.append(self._entry(name, "depth", topic, first, info))
        self._name_entries(chosen)
        return chosen

    def _entry(self, name, kind, topic, first, info) -> dict:
        return {
            "name": name,
            "kind": kind,
            "topic": topic,
            "frame_id": _frame_name(first.header.frame_id),
            "info": info,
        }

    def _info_topic(self, reader, table, topic: str, frame: str) -> str:
        """The CameraInfo topic of a depth image topic: its namespace's camera_info, else the one of its frame."""
        namespace = topic.rsplit("/", 1)[0]
        candidate = f"{namespace}/camera_info"
        if table.get(candidate, (None,))[0] == CAMERA_INFO:
            return candidate
        same_frame = []
        for other, (msgtype, _) in sorted(table.items()):
            if msgtype == CAMERA_INFO:
                first = self._peek(reader, table, other)
                if first is not None and _frame_name(first.header.frame_id) == frame:
                    same_frame.append(other)
        if len(same_frame) == 1:
            return same_frame[0]
        raise InputError(
            f"{self.path}: topic {topic}: no CameraInfo for this depth image (looked for {candidate} and a "
            f"CameraInfo of frame {frame!r}{': several: ' + ', '.join(same_frame) if same_frame else ''}); "
            "name it as IMAGE:INFO"
        )

    def _joint_state_connections(self, reader, topic: str | None) -> list:
        """The connections of the arm's JointState topic (its configuration while the sensors
        captured: the watch region's self-filter), [] if the bag has none. A topic named other than
        the default must be in the bag."""
        if topic is None:
            return []
        table = self._topic_table(reader)
        if topic not in table:
            if topic != DEFAULT_JOINTS_TOPIC:
                raise InputError(f"{self.path}: joint states topic {topic} is not in the bag")
            return []
        msgtype, connections = table[topic]
        if msgtype != JOINT_STATE:
            raise InputError(f"{self.path}: topic {topic}: type {msgtype}, expected {JOINT_STATE}")
        return connections

    def _joint_state_warnings(self) -> list[str]:
        """What the self-filter will lack: no joint states at all, frames beyond them, or gaps
        between them longer than `JOINT_STATE_GAP_S` (a configuration interpolated over a gap may
        be far from where the arm was)."""
        if self.joints_topic is None:
            return []
        stamps = self.joint_stamps_ns
        if not len(stamps):
            return [
                f"no {JOINT_STATE} on {self.joints_topic}: the arm's own points are not filtered from the "
                "space the tracking watches and sweeps (dnbv track --live filters them where it commands the arm)"
            ]
        out = []
        tolerance = int(round(self.tolerance_s * 1e9))
        missing = int(np.count_nonzero((self._times < stamps[0] - tolerance) | (self._times > stamps[-1] + tolerance)))
        if missing:
            out.append(
                f"{self.joints_topic}: joint states cover {stamps[0] / 1e9:.3f}..{stamps[-1] / 1e9:.3f} s; "
                f"{missing} of {len(self._times)} frames have none (not self-filtered)"
            )
        gaps = np.diff(stamps) / 1e9
        if len(gaps) and gaps.max() > JOINT_STATE_GAP_S:
            at = int(np.argmax(gaps))
            out.append(
                f"{self.joints_topic}: {int(np.count_nonzero(gaps > JOINT_STATE_GAP_S))} gap(s) over "
                f"{JOINT_STATE_GAP_S:g} s between joint states (the longest {gaps[at]:.3f} s from "
                f"{stamps[at] / 1e9:.3f} s): the arm's configuration is interpolated across them"
            )
        return out

    def arm_joints_at(self, time_ns: int) -> np.ndarray | None:
        """(6,) rad: the arm's configuration at ``time_ns`` (linear between the JointState messages
        around it, URDF order), None without messages within the tolerance of it."""
        stamps = self.joint_stamps_ns
        if not len(stamps):
            return None
        tolerance = int(round(self.tolerance_s * 1e9))
        if time_ns < stamps[0] - tolerance or time_ns > stamps[-1] + tolerance:
            return None
        return np.array([np.interp(time_ns, stamps, self.joint_positions[:, j]) for j in range(6)])

    def _discover(self, reader, table, known: str) -> list[dict]:
        clouds, depths = [], []
        for topic, (msgtype, _) in sorted(table.items()):
            if msgtype not in (POINTCLOUD2, IMAGE):
                continue
            first = self._peek(reader, table, topic)
            if first is None:
                continue
            frame = _frame_name(first.header.frame_id)
            if msgtype == POINTCLOUD2:
                if frame == self.world_frame:
                    self.warnings.append(f"topic {topic}: a cloud in the world frame, not a sensor's view: skipped")
                    continue
                cloud_layout(first, topic)
                clouds.append(self._entry(None, "cloud", topic, first, None))
            elif str(first.encoding) in DEPTH_ENCODINGS:
                depths.append((topic, first, frame))
        by_frame: dict[str, list] = {}
        for topic, first, frame in depths:
            by_frame.setdefault(frame, []).append((topic, first))
        chosen = []
        for frame, entries in by_frame.items():
            named = [e for e in entries if "depth" in e[0].lower()]
            for topic, first in named or entries:
                chosen.append(self._entry(None, "depth", topic, first, self._info_topic(reader, table, topic, frame)))
        depth_frames = {e["frame_id"] for e in chosen}
        for entry in clouds:
            if entry["frame_id"] in depth_frames:
                self.warnings.append(
                    f"topic {entry['topic']}: frame {entry['frame_id']!r} has a depth image: cloud skipped"
                )
            else:
                chosen.append(entry)
        if not chosen:
            raise InputError(
                f"{self.path}: no sensor topic found (a {POINTCLOUD2}, or a depth {IMAGE} 16UC1/32FC1 with its "
                f"CameraInfo); topics: {known}"
            )
        self._name_entries(chosen)
        return chosen

    def _name_entries(self, chosen: list[dict]) -> None:
        names: dict[str, str] = {}
        for entry in chosen:
            if entry["name"] is None:
                entry["name"] = entry["frame_id"].replace("/", "_")  # a file name part (cloud_<sensor>.ply)
            if "/" in entry["name"] or entry["name"] != entry["name"].strip():
                raise InputError(f"topics: sensor name {entry['name']!r}: expected no '/' and no surrounding spaces")
            if not entry["name"]:
                raise InputError(f"{self.path}: topic {entry['topic']}: messages without a frame id: name the sensor")
            if entry["name"] in names:
                raise InputError(
                    f"{self.path}: topics {names[entry['name']]} and {entry['topic']} are both sensor "
                    f"{entry['name']!r}: choose with --topics NAME=TOPIC,..."
                )
            names[entry["name"]] = entry["topic"]

    def _index(self, reader, chosen: list[dict], progress: Progress | None) -> tuple[list[SensorStream], TfTree]:
        """One read of the sensors' topics for their stamps (no data kept) and of /tf_static and
        /tf for the tf tree; the CameraInfos' first messages."""
        table = self._topic_table(reader)
        by_topic = {entry["topic"]: i for i, entry in enumerate(chosen)}
        tf = tf_connections(reader, self.path)
        joints = self._joints_connections
        connections = [c for entry in chosen for c in table[entry["topic"]][1]] + tf + joints
        joint_stamps: list[int] = []
        joint_positions: list[np.ndarray] = []
        total = max(sum(max(int(c.msgcount), 0) for c in connections), 1)
        logs: list[list[int]] = [[] for _ in chosen]
        stamps: list[list[int]] = [[] for _ in chosen]
        tree = TfTree()
        step = max(total // 100, 1)
        is2 = self.is_ros2
        started, reported = time.perf_counter(), False
        with _reading(self.path):
            for n, (connection, log_ns, raw) in enumerate(reader.messages(connections=connections)):
                i = by_topic.get(connection.topic)
                if i is None and connection.msgtype == JOINT_STATE:
                    message = reader.deserialize(raw, connection.msgtype)
                    stamp = _stamp_ns(message.header)
                    joint_stamps.append(stamp if stamp > 0 else log_ns)
                    joint_positions.append(ur10_joints_of(message, connection.topic))
                    continue
                if i is None:
                    add_tf_message(tree, reader.deserialize(raw, connection.msgtype), connection.topic, self.path)
                    continue
                stamp = _header_stamp_ns(raw, is2)
                if stamp is None:
                    stamp = _stamp_ns(reader.deserialize(raw, connection.msgtype).header)
                logs[i].append(log_ns)
                stamps[i].append(stamp if stamp > 0 else log_ns)
                if progress is not None and n % step == 0:
                    if reported or time.perf_counter() - started > QUIET_READ_S:
                        reported = True
                        progress(f"indexing {self.path.name}", min(n / total, 1.0))
        if progress is not None and reported:
            progress(f"indexed {self.path.name}", 1.0)
        order = np.argsort(np.asarray(joint_stamps, dtype=np.int64), kind="stable")
        self.joint_stamps_ns = np.asarray(joint_stamps, dtype=np.int64)[order]
        self.joint_positions = np.asarray(joint_positions, dtype=np.float64).reshape(-1, 6)[order]
        streams = []
        for i, entry in enumerate(chosen):
            if not stamps[i]:
                raise InputError(f"{self.path}: topic {entry['topic']} has no message")
            intrinsics = None
            if entry["kind"] == "depth":
                info = self._peek(reader, table, entry["info"])
                if info is None:
                    raise InputError(
                        f"{self.path}: topic {entry['info']} (CameraInfo of {entry['topic']}) has no message"
                    )
                intrinsics = _camera_intrinsics(info, entry["info"])
            streams.append(
                SensorStream(
                    entry["name"],
                    entry["kind"],
                    entry["topic"],
                    entry["frame_id"],
                    entry["info"],
                    np.asarray(logs[i], dtype=np.int64),
                    np.asarray(stamps[i], dtype=np.int64),
                    intrinsics,
                )
            )
        return streams, tree

    def _sensor(self, stream: SensorStream) -> Sensor:
        from planner.scene import Sensor

        what = f"{self.path}: topic {stream.topic} (sensor {stream.name})"
        pose, walked = self._poses.pose(stream.frame_id, what)
        self._moving(stream.name, walked)
        return Sensor(stream.name, pose, **(stream.intrinsics or {}))

    def _moving(self, name: str, walked: list[tuple[str, float, float]]) -> None:
        moved = sum(m for _, m, _ in walked)
        turned = sum(t for _, _, t in walked)
        if moved > MOVING_TRANSLATION_M or turned > MOVING_ROTATION_RAD:
            edges = ", ".join(child for child, m, t in walked if m > 0 or t > 0)
            self.warnings.append(
                f"{name}: its tf chain moves by up to {1e3 * moved:.1f} mm / {math.degrees(turned):.2f}° over the "
                f"recording (/tf of {edges}); the planner keeps the pose at the first frame"
            )

    def _base_pose(self, wanted: bool) -> np.ndarray | None:
        if not self.base_frame or not wanted:
            return None
        try:
            pose, walked = self._poses.pose(self.base_frame, f"robot base frame {self.base_frame!r}")
        except InputError as error:
            self.warnings.append(f"{error}; the cell spec's robot base pose is kept")
            return None
        self._moving(self.base_frame, walked)
        return pose

    def _reports(self) -> list[FrameReport]:
        reports = []
        for k in range(len(self._times)):
            offsets, dropped, stale = {}, [], []
            for s, stream in enumerate(self.streams):
                j = int(self._choice[k, s])
                offsets[stream.name] = (int(stream.stamps_ns[j]) - int(self._times[k])) / 1e9
                if not self._fresh[k, s]:  # held: dropped (none within the tolerance) or stale
                    (dropped if self._dropped[k, s] else stale).append(stream.name)
            reports.append(FrameReport(k, int(self._times[k]) / 1e9, offsets, tuple(dropped), tuple(stale)))
        return reports

    # ------------------------------------------------------------ the frames

    @property
    def n_frames(self) -> int:
        return len(self._times)

    @property
    def stamps(self) -> np.ndarray:
        """(K,) float64 s: the frames' times."""
        return self._times / 1e9

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (int(self._times[-1]) - int(self._times[0])) / 1e9

    def _decode(self, s: int, message) -> np.ndarray:
        try:
            return self._decode_message(s, message)
        except InputError as error:
            raise InputError(f"{self.path}: {error}") from None

    def _decode_message(self, s: int, message) -> np.ndarray:
        stream = self.streams[s]
        if stream.kind == "depth":
            image = decode_depth(message, stream.topic)
            sensor = self.sensors[s]
            if image.shape != (sensor.height, sensor.width):
                raise InputError(
                    f"topic {stream.topic}: depth image of {image.shape[1]}x{image.shape[0]}, its "
                    f"CameraInfo {stream.info_topic} says {sensor.width}x{sensor.height}"
                )
            if not self._units_checked[s]:  # the sensor's first image with enough returns (module docstring)
                from planner.projective import check_depth_range

                mm = image.dtype.kind != "f"
                reading = f"encoding {message.encoding} ({'mm: 1000 units per metre' if mm else 'm'})"
                where = f"topic {stream.topic} (sensor {stream.name})"
                self._units_checked[s] = check_depth_range(
                    image, 1000.0 if mm else 1.0, sensor.min_range, sensor.max_range, where, reading
                )
            return image
        points = decode_cloud(message, stream.topic)
        world = points @ self._rotations[s]
        flat = world.reshape(-1)  # + t as one flat add of t tiled: a broadcast over 3 columns is slow
        tiled = self._translations[s]
        if tiled.size < flat.size:
            tiled = self._translations[s] = np.tile(tiled[:3], max(2 * len(points), 1024))
        flat += tiled[: flat.size]
        return world

    def _sensor_frame(self, k: int, data: Mapping[int, np.ndarray]) -> SensorFrame:
        from planner.live import SensorFrame

        depths, clouds = {}, {}
        for s, stream in enumerate(self.streams):
            if s in data:
                (depths if stream.kind == "depth" else clouds)[stream.name] = data[s]
        arm = self.arm_joints_at(int(self._times[k]))
        return SensorFrame(float(self.stamps[k]), depths, clouds, arm_joints=arm)

    def _check_index(self, k) -> int:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.n_frames:
            raise InputError(f"{self.path}: frame {k!r}: expected an index in 0..{self.n_frames - 1}")
        return int(k)

    def frame(self, k: int) -> tuple[SensorFrame, FrameReport]:
        """Frame k (0-based): its messages fetched by their log time (a few decoded ones cached)."""
        k = self._check_index(k)
        if self._reader is None:
            self._reader = _open_reader(self.path)
        reader = self._reader
        table = self._topic_table(reader)
        data = {}
        for s, stream in enumerate(self.streams):
            j = int(self._choice[k, s])
            if j < 0:
                continue
            key = (s, j)
            if key not in self._cache:
                log_ns = int(stream.log_ns[j])
                rank = j - int(np.searchsorted(stream.log_ns, log_ns, side="left"))  # among equal log times
                found = None
                with _reading(self.path):
                    messages = reader.messages(connections=table[stream.topic][1], start=log_ns, stop=log_ns + 1)
                    try:
                        for i, (connection, _, raw) in enumerate(messages):
                            if i == rank:
                                found = reader.deserialize(raw, connection.msgtype)
                                break
                    finally:
                        messages.close()
                if found is None:
                    raise InputError(f"{self.path}: topic {stream.topic}: message {j} not found (the bag changed?)")
                self._cache[key] = self._decode(s, found)
                while len(self._cache) > 2 * len(self.streams):
                    self._cache.popitem(last=False)
            else:
                self._cache.move_to_end(key)
            data[s] = self._cache[key]
        return self._sensor_frame(k, data), self.reports[k]

    def frames(
        self, start: int = 0, stop: int | None = None, progress: Progress | None = None
    ) -> Iterator[tuple[SensorFrame, FrameReport]]:
        """Frames start..stop−1 in one streaming read: a message is decoded only if a frame uses
        it and kept only until the last frame using it has been served."""
        stop = self.n_frames if stop is None else stop
        if not 0 <= start <= stop <= self.n_frames:
            raise InputError(f"{self.path}: frames {start}..{stop}: expected 0 ≤ start ≤ stop ≤ {self.n_frames}")
        if start == stop:
            return
        choice = self._choice[start:stop]
        n_sensors = len(self.streams)
        needed: list[dict[int, int]] = []  # sensor → {message: last frame (relative) using it}
        first_ns, last_ns = None, None
        for s, stream in enumerate(self.streams):
            uses: dict[int, int] = {}
            for k, j in enumerate(choice[:, s].tolist()):
                if j >= 0:
                    uses[j] = k
            needed.append(uses)
            if uses:
                lo, hi = int(stream.log_ns[min(uses)]), int(stream.log_ns[max(uses)])
                first_ns = lo if first_ns is None else min(first_ns, lo)
                last_ns = hi if last_ns is None else max(last_ns, hi)
        reader = _open_reader(self.path)
        try:
            table = self._topic_table(reader)
            by_topic = {stream.topic: s for s, stream in enumerate(self.streams)}
            connections = [c for stream in self.streams for c in table[stream.topic][1]]
            # message ordinals of the first message read, per sensor (log times are in reading order)
            counts = [
                int(np.searchsorted(s.log_ns, first_ns, side="left")) if first_ns is not None else 0
                for s in self.streams
            ]
            held: list[dict[int, np.ndarray]] = [{} for _ in range(n_sensors)]
            k = 0
            total = stop - start
            step = max(total // 100, 1)

            def ready(k: int) -> bool:
                row = choice[k]
                return all(row[s] < counts[s] for s in range(n_sensors))

            def serve(k: int):
                row = choice[k]
                data = {s: held[s][int(row[s])] for s in range(n_sensors) if row[s] >= 0}
                out = self._sensor_frame(start + k, data), self.reports[start + k]
                for s in range(n_sensors):
                    j = int(row[s])
                    if j >= 0 and needed[s][j] == k:
                        del held[s][j]
                return out

            if first_ns is not None and last_ns is not None:
                with _reading(self.path):
                    messages = reader.messages(connections=connections, start=first_ns, stop=last_ns + 1)
                    try:
                        for connection, _, raw in messages:
                            s = by_topic[connection.topic]
                            j = counts[s]
                            counts[s] += 1
                            if j in needed[s]:
                                held[s][j] = self._decode(s, reader.deserialize(raw, connection.msgtype))
                            while k < total and ready(k):
                                yield serve(k)
                                k += 1
                                if progress is not None and k % step == 0:
                                    progress(f"frame {start + k}/{self.n_frames}", k / total)
                            if k == total:
                                break
                    finally:
                        messages.close()
            while k < total:  # messages the read did not reach
                if not ready(k):
                    raise InputError(f"{self.path}: frame {start + k}: its messages were not found (the bag changed?)")
                yield serve(k)
                k += 1
            if progress is not None:
                progress(f"{total} frames", 1.0)
        finally:
            with contextlib.suppress(Exception):
                reader.close()

    def __iter__(self) -> Iterator[tuple[SensorFrame, FrameReport]]:
        return self.frames()

    def __len__(self) -> int:
        return self.n_frames

    def close(self) -> None:
        if self._reader is not None:
            with contextlib.suppress(Exception):
                self._reader.close()
            self._reader = None
        self._cache.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ------------------------------------------------------------ the cell

    def cell_scene(self, template: Scene | None = None) -> Scene:
        """The planner Scene of the recorded cell, without clouds: the bag's sensors; target,
        table normal, dome, workcell, voxel size, camera mount and forced occlusions from
        ``template`` (default: the demo workcell, `default_cell`); the robot base pose from the
        bag's tf/calibration where it has ``base_frame``, else the template's. ``notes.cell`` names
        the template's spec file (or name); a template that is itself a bag's cell scene keeps its own."""
        template = default_cell() if template is None else template
        mount = template.mount
        if self.base_pose is not None:  # the template's camera mount and table plane stay
            mount = replace(template.mount, transform_base_to_world=self.base_pose)
        template_notes = template.notes if isinstance(template.notes, dict) else {}
        if template_notes.get("made_by") == "planner.bags" and "cell" in template_notes:
            cell = template_notes["cell"]  # a bag's cell scene again (dnbv import-bag's): its spec, not the bag
        else:
            cell = template.source if template.source and not template.source.startswith("<") else template.name
        notes = {"made_by": "planner.bags", "bag": str(self.path), "world_frame": self.world_frame, "cell": cell}
        return replace(
            template,
            sensors=self.sensors,
            clouds=(),
            mount=mount,
            source=str(self.path),
            notes=notes,
        )

    def summary(self) -> dict:
        """What the recording gave: sensors, frames, drops and stale data (sensor frames), the
        frames that held data, warnings (JSON-able)."""
        dropped = sum(len(r.dropped) for r in self.reports)
        stale = sum(len(r.stale) for r in self.reports)
        held = sum(1 for r in self.reports if r.held)
        return {
            "bag": str(self.path),
            "world_frame": self.world_frame,
            "rate_hz": self.rate_hz,
            "tolerance_s": self.tolerance_s,
            "n_frames": self.n_frames,
            "first_stamp": float(self.stamps[0]),
            "duration_s": self.duration,
            "sensors": {s.name: s.describe() for s in self.streams},
            "base_frame": self.base_frame if self.base_pose is not None else None,
            "dropped": dropped,
            "stale": stale,
            "held_frames": held,
            "warnings": list(self.warnings),
        }


def decode_depth_encoding_check(message, topic: str) -> None:
    """InputError naming the topic unless the Image carries a depth encoding."""
    if str(message.encoding) not in DEPTH_ENCODINGS:
        raise InputError(
            f"topic {topic}: image encoding {message.encoding!r} is not a depth image "
            f"(expected {', '.join(DEPTH_ENCODINGS)}: 16UC1/mono16 in mm, 32FC1 in m)"
        )


# ---------------------------------------------------------------- writing bags

STORAGES = ("ros1", "sqlite3", "mcap")


def ur10_joints_of(message, topic: str) -> np.ndarray:
    """(6,) rad: a JointState's positions of the UR10's joints in URDF order (`planner.motion.
    JOINT_NAMES`; a name matches with a prefix too, "ur10_elbow_joint"); other joints ignored."""
    from planner.motion import JOINT_NAMES

    names = [str(n) for n in message.name]
    positions = np.asarray(message.position, dtype=np.float64).reshape(-1)
    if len(positions) != len(names):
        raise InputError(f"topic {topic}: a JointState with {len(names)} names and {len(positions)} positions")
    q = np.empty(6)
    for j, joint in enumerate(JOINT_NAMES):
        found = [i for i, n in enumerate(names) if n == joint or n.endswith("_" + joint) or n.endswith("/" + joint)]
        if len(found) != 1:
            raise InputError(f"topic {topic}: a JointState without joint {joint} (names: {', '.join(names) or 'none'})")
        q[j] = positions[found[0]]
    if not np.all(np.isfinite(q)):
        raise InputError(f"topic {topic}: a JointState with non-finite positions {q.tolist()}")
    return q


def quaternion_of(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a 3×3 rotation (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        r = math.sqrt(1.0 + trace) * 2
        q = ((m[2, 1] - m[1, 2]) / r, (m[0, 2] - m[2, 0]) / r, (m[1, 0] - m[0, 1]) / r, 0.25 * r)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        r = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = (0.25 * r, (m[0, 1] + m[1, 0]) / r, (m[0, 2] + m[2, 0]) / r, (m[2, 1] - m[1, 2]) / r)
    elif m[1, 1] > m[2, 2]:
        r = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 1] + m[1, 0]) / r, 0.25 * r, (m[1, 2] + m[2, 1]) / r, (m[0, 2] - m[2, 0]) / r)
    else:
        r = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[0, 2] + m[2, 0]) / r, (m[1, 2] + m[2, 1]) / r, 0.25 * r, (m[1, 0] - m[0, 1]) / r)
    norm = math.sqrt(sum(c * c for c in q))
    return (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)


class BagWriter:
    """Writes sensor data as a bag: ``storage`` "ros1" (a .bag file), "sqlite3" or "mcap" (a ROS 2
    bag folder). For the tests and benchmarks, and to export simulated data to a ROS pipeline.
    Use as a context; messages are written at their log time ``log_ns`` (default: their stamp)."""

    def __init__(self, path, storage: str = "ros1"):
        from rosbags.typesys import Stores, get_typestore

        if storage not in STORAGES:
            raise InputError(f"bag storage {storage!r}: expected one of {', '.join(STORAGES)}")
        self.path, self.storage, self.ros2 = Path(path), storage, storage != "ros1"
        if self.ros2:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            self.writer: Any = Writer(self.path, version=9, storage_plugin=plugin)
        else:
            from rosbags.rosbag1 import Writer as Writer1

            self.writer = Writer1(self.path)
        self.typestore = get_typestore(Stores.ROS2_HUMBLE if self.ros2 else Stores.ROS1_NOETIC)
        if TF_MESSAGE not in self.typestore.types:  # ROS 1's store lacks tf2_msgs
            from rosbags.typesys import get_types_from_msg

            self.typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE))
        self.types: dict[str, Any] = dict(self.typestore.types)
        self.connections: dict[tuple[str, str], Any] = {}
        self.seq = 0

    def __enter__(self):
        self.writer.open()
        return self

    def __exit__(self, *exc):
        return self.writer.__exit__(*exc)

    def serialize(self, message, msgtype: str) -> bytes:
        if self.ros2:
            return bytes(self.typestore.serialize_cdr(message, msgtype))
        return bytes(self.typestore.serialize_ros1(message, msgtype))

    def write_raw(self, topic: str, msgtype: str, raw: bytes, log_ns: int) -> None:
        key = (topic, msgtype)
        if key not in self.connections:
            self.connections[key] = self.writer.add_connection(topic, msgtype, typestore=self.typestore)
        self.writer.write(self.connections[key], int(log_ns), raw)

    def write(self, topic: str, message, log_ns: int | None = None) -> None:
        """Write ``message`` (a typestore message object) on ``topic`` (log time: its header stamp,
        a TFMessage's first transform's)."""
        if log_ns is None:
            header = message.header if hasattr(message, "header") else message.transforms[0].header
            log_ns = _stamp_ns(header)
        self.write_raw(topic, message.__msgtype__, self.serialize(message, message.__msgtype__), log_ns)

    def header(self, frame_id: str, stamp_ns: int):
        Time, Header = self.types["builtin_interfaces/msg/Time"], self.types["std_msgs/msg/Header"]
        stamp = Time(sec=int(stamp_ns) // 1_000_000_000, nanosec=int(stamp_ns) % 1_000_000_000)
        if self.ros2:
            return Header(stamp=stamp, frame_id=frame_id)
        self.seq += 1
        return Header(seq=self.seq, stamp=stamp, frame_id=frame_id)

    def joint_state(self, names: Iterable[str], positions, stamp_ns: int):
        """A JointState of ``names`` at ``positions`` (rad), no velocities or efforts."""
        position = np.asarray(positions, dtype=np.float64).reshape(-1)
        return self.types[JOINT_STATE](
            header=self.header("", stamp_ns),
            name=list(names),
            position=position,
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )

    def tf_message(self, transforms: Iterable[tuple[str, str, np.ndarray]], stamp_ns: int):
        """A TFMessage of (parent, child, 4×4 parent ← child) transforms."""
        T = self.types
        items = []
        for parent, child, matrix in transforms:
            matrix = np.asarray(matrix, dtype=np.float64)
            x, y, z, w = quaternion_of(matrix[:3, :3])
            transform = T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=matrix[0, 3], y=matrix[1, 3], z=matrix[2, 3]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            )
            items.append(
                T["geometry_msgs/msg/TransformStamped"](
                    header=self.header(parent, stamp_ns), child_frame_id=child, transform=transform
                )
            )
        return T[TF_MESSAGE](transforms=items)

    def cloud_message(
        self,
        frame_id: str,
        stamp_ns: int,
        points: np.ndarray,
        point_step: int = 16,
        big_endian: bool = False,
        shape: tuple[int, int] | None = None,
        row_padding: int = 0,
        dtype: str = "f4",
        offsets: tuple[int, int, int] | None = None,
        names: tuple[str, str, str] = ("x", "y", "z"),
    ):
        """A PointCloud2 of (N, 3) points in ``frame_id``: ``point_step`` bytes a point (x, y, z at
        ``offsets``, default packed from 0), organised as ``shape`` (H, W) with ``row_padding``
        bytes after each row, float32 ("f4") or float64 ("f8") fields, either endianness."""
        T = self.types
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        height, width = shape if shape is not None else (1, len(points))
        if height * width != len(points):
            raise ValueError(f"shape {shape} does not hold {len(points)} points")
        kind = (">" if big_endian else "<") + dtype
        size = np.dtype(kind).itemsize
        offsets = offsets if offsets is not None else (0, size, 2 * size)
        layout = np.dtype(
            {"names": list(names), "formats": [kind] * 3, "offsets": list(offsets), "itemsize": point_step}
        )
        row_step = width * point_step + row_padding
        data = np.zeros(height * row_step, dtype=np.uint8)
        view = np.ndarray((height, width), dtype=layout, buffer=data, strides=(row_step, point_step))
        grid = points.reshape(height, width, 3)
        for i, name in enumerate(names):
            view[name] = grid[:, :, i]
        datatype = _POINT_FIELD_TYPES_INVERSE[dtype]
        fields = [
            T["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=datatype, count=1)
            for name, offset in zip(names, offsets, strict=True)
        ]
        return T[POINTCLOUD2](
            header=self.header(frame_id, stamp_ns),
            height=height,
            width=width,
            fields=fields,
            is_bigendian=big_endian,
            point_step=point_step,
            row_step=row_step,
            data=data,
            is_dense=bool(np.isfinite(points).all()),
        )

    def depth_message(self, frame_id: str, stamp_ns: int, image: np.ndarray, big_endian: bool = False):
        """A depth Image: uint16 → 16UC1 (mm), float32 → 32FC1 (m)."""
        image = np.asarray(image)
        encoding = "16UC1" if image.dtype.kind in "ui" else "32FC1"
        kind = (">" if big_endian else "<") + ("u2" if encoding == "16UC1" else "f4")
        data = np.ascontiguousarray(image, dtype=kind).view(np.uint8).reshape(-1)
        height, width = image.shape
        return self.types[IMAGE](
            header=self.header(frame_id, stamp_ns),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=int(big_endian),
            step=width * np.dtype(kind).itemsize,
            data=data,
        )

    def camera_info_message(self, frame_id: str, stamp_ns: int, sensor: Sensor):
        """The CameraInfo of a planner Sensor (pinhole, no distortion)."""
        T = self.types
        k = [sensor.fx, 0.0, sensor.cx, 0.0, sensor.fy, sensor.cy, 0.0, 0.0, 1.0]
        p = [sensor.fx, 0.0, sensor.cx, 0.0, 0.0, sensor.fy, sensor.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        arrays = {
            "d": np.zeros(5),
            "k": np.asarray(k, dtype=np.float64),
            "r": np.eye(3).reshape(-1),
            "p": np.asarray(p, dtype=np.float64),
        }
        if not self.ros2:
            arrays = {key.upper(): value for key, value in arrays.items()}
        return T[CAMERA_INFO](
            header=self.header(frame_id, stamp_ns),
            height=sensor.height,
            width=sensor.width,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **arrays,
        )


_POINT_FIELD_TYPES_INVERSE = {"f4": 7, "f8": 8}


# ---------------------------------------------------------------- the cell spec


def default_cell() -> Scene:
    """The demo workcell's geometry (`planner.synth.demo_scene`: target, 1.6 × 1.2 × 1 m
    workcell over the table, 1 cm voxels, the default dome and UR10 mount), without its sensors
    and clouds. Built at a sixteenth of the sensors' resolution: cheap (its clouds are dropped)."""
    from planner.synth import demo_scene

    demo = demo_scene(stride=16)
    return replace(demo, name="bag", sensors=(), clouds=(), source="<demo workcell>", notes={})


def load_cell_template(path) -> Scene:
    """A cell spec: a ``dnbv-scene/1`` file (JSON/TOML, `planner.scene`) whose target,
    table_normal, dome, workcell, voxel_size, robot and occlude are used; its sensors are
    replaced by the bag's and its clouds (optional here) are not read."""
    from planner.scene import read_spec_file, scene_from_spec

    path = Path(path)
    return scene_from_spec(read_spec_file(path), str(path), path.parent, clouds=())


def parse_topics(text: str) -> dict[str, str] | list[str]:
    """``--topics``: "S=TOPIC,S2=TOPIC2" (a depth image topic may be "IMAGE:INFO") or "TOPIC,..."
    (sensors named by their frame id); not both kinds."""
    parts = [part.strip() for part in text.split(",") if part.strip()]
    if not parts:
        raise InputError(f"--topics: expected NAME=TOPIC,... or TOPIC,..., got {text!r}")
    named = [p for p in parts if "=" in p]
    if named and len(named) != len(parts):
        raise InputError(f"--topics: name every sensor (NAME=TOPIC) or none, got {text!r}")
    if not named:
        return parts
    out: dict[str, str] = {}
    for part in parts:
        name, _, topic = part.partition("=")
        name, topic = name.strip(), topic.strip()
        if not name or not topic:
            raise InputError(f"--topics: {part!r}: expected NAME=TOPIC")
        if name in out:
            raise InputError(f"--topics: sensor {name!r} named twice")
        out[name] = topic
    return out


# ---------------------------------------------------------------- writing a sequence


@dataclass(frozen=True)
class _DepthImage:
    """What `planner.datasets.write_capture` takes of a depth frame: the sensor and its uint16 mm image."""

    sensor: Sensor
    image_mm: np.ndarray

    def depth_mm(self) -> np.ndarray:
        return self.image_mm


@dataclass(frozen=True)
class _Capture:
    scene: Scene
    depth: list[_DepthImage]


def _millimetres(depth: np.ndarray) -> np.ndarray:
    if depth.dtype.kind in "ui":
        return np.ascontiguousarray(depth, dtype=np.uint16)
    return np.ascontiguousarray(np.clip(np.round(np.nan_to_num(depth) * 1000.0), 0, 65535).astype(np.uint16))


def _inside(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The float32 points inside the workcell (tested in float32: what the written PLY reloads as)."""
    points = np.asarray(points, dtype=np.float32)
    return points[np.all((points >= lo) & (points <= hi), axis=1)]


def frame_scene(cell: Scene, frame: SensorFrame, report: FrameReport) -> tuple[Scene, list[_DepthImage]]:
    """The frame as a scene of ``cell`` (its clouds: the cloud sensors' points and the depth
    images back-projected and fused as the live raycast labeller does, all cropped to the
    workcell) and its depth images (uint16 mm)."""
    from planner.projective import LIVE_FUSION, back_project, depth_from_millimetres
    from planner.scene import Cloud
    from planner.synth import fuse

    lo, hi = cell.workcell_min, cell.workcell_max
    sensors = {s.name: s for s in cell.sensors}
    images, metres = [], {}
    for name, depth in frame.depths.items():
        mm = _millimetres(np.asarray(depth))
        images.append(_DepthImage(sensors[name], mm))
        metres[name] = depth_from_millimetres(mm) if np.asarray(depth).dtype.kind in "ui" else np.asarray(depth)
    clouds = []
    if metres:
        raw = [(sensors[name], back_project(sensors[name], depth)) for name, depth in metres.items()]
        fused, _ = fuse(
            raw, lo, hi, cell.voxel_size, LIVE_FUSION, None, [metres[s.name].astype(np.float64) for s, _ in raw]
        )
        clouds += [Cloud(_inside(points, lo, hi), sensor.name) for (sensor, _), points in zip(raw, fused, strict=True)]
    clouds += [Cloud(_inside(points, lo, hi), name) for name, points in frame.clouds.items()]
    clouds = [c for c in clouds if len(c.points_in_world)]
    notes = {
        **cell.notes,
        "frame": report.index,
        "stamp": report.stamp,
        "dropped": list(report.dropped),
        "stale": list(report.stale),
        "held": list(report.held),
    }
    if frame.arm_joints is not None:  # the arm while the sensors captured (the live planner's self-filter)
        notes["arm_joints"] = [float(x) for x in frame.arm_joints]
    return replace(cell, name=f"{cell.name}-{report.index:04d}", clouds=tuple(clouds), notes=notes), images


def import_bag(
    source: BagSource,
    out,
    template: Scene | None = None,
    progress: Progress | None = None,
    force: bool = False,
    description: str | None = None,
) -> dict:
    """Write ``source`` as a dnbv sequence folder ``out`` (module docstring) through a temporary
    folder renamed at the end: ``out`` is never half-written. Every frame has every sensor's data
    (held where not fresh: `_hold`, noted per frame); a frame with no point inside the workcell is
    left out and marked "skipped" in the report. Returns the summary."""
    from planner.datasets import SEQUENCE_SCHEMA, write_capture

    out = Path(out)
    if out.exists() and not force:
        raise InputError(f"{out}: already exists (use --force to replace it)")
    cell = source.cell_scene(template)
    cell = replace(cell, name=out.name or cell.name)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        remove_stale(out.parent, re.compile(rf"\.{re.escape(out.name)}\.(?:importing|old)-(?P<pid>\d+)"))
        temporary = out.parent / f".{out.name}.importing-{os.getpid()}"
        shutil.rmtree(temporary, ignore_errors=True)
        temporary.mkdir()
    except OSError as error:
        raise write_failed(out, error) from None
    frames, reports, stamps = [], [], []
    try:
        for frame, report in source.frames(progress=progress):
            entry = report.to_json()
            scene, images = frame_scene(cell, frame, report)
            if not scene.clouds:
                entry["skipped"] = "no point in the workcell"
                reports.append(entry)
                continue
            name = f"frame_{len(frames):04d}"
            write_capture(_Capture(scene, images), temporary / name)
            entry["folder"] = name
            frames.append(f"{name}/scene.json")
            stamps.append(report.stamp)
            reports.append(entry)
        if not frames:
            raise InputError(f"{source.path}: no frame with sensor data inside the workcell to write")
        summary = source.summary()
        summary["written"] = len(frames)
        summary["skipped"] = len(reports) - len(frames)
        sequence = {
            "schema": SEQUENCE_SCHEMA,
            "name": out.name,
            "description": description or f"imported from {source.path.name} ({source.world_frame} frame)",
            "rate_hz": source.rate_hz,
            "frames": frames,
            "notes": {**summary, "stamps": stamps, "report": reports},
        }
        write_json(temporary / "sequence.json", sequence)
        trash = out.parent / f".{out.name}.old-{os.getpid()}"
        if out.exists():
            out.rename(trash)
        temporary.rename(out)
        shutil.rmtree(trash, ignore_errors=True)
    except OSError as error:
        raise write_failed(error.filename or out, error) from None
    finally:
        shutil.rmtree(temporary, ignore_errors=True)
    return summary
