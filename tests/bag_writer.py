"""Writing bags of the cell's sensors (ROS 1 and ROS 2): the recordings the tests and benchmarks replay."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from planner.base.errors import InputError
from planner.io.ros.bag_messages import (
    CAMERA_INFO,
    IMAGE,
    JOINT_STATE,
    POINTCLOUD2,
    TF_MESSAGE,
    quaternion_of,
    stamp_ns,
)

if TYPE_CHECKING:
    from planner.cell.scene_spec import Sensor


STORAGES = ("ros1", "sqlite3", "mcap")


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
            log_ns = stamp_ns(header)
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
