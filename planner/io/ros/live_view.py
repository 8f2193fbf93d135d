"""A live cell watched by the app (`dnbv serve --live`): the cell's sensors and the node's
decisions, as a growing sequence the app plays at its live edge. No ROS in it: a transport
(`planner.io.ros.ros2_transport.watch`) feeds it decoded messages.

The node (`dnbv live`) runs in its own process; the watcher subscribes to what it subscribes to
(the sensors, tf, the joint states: synchronised and decoded by the same `LiveNode` code, without
a tracker) and to its decisions topic, so the app never blocks the node and plans nothing the
node decides. Frames are numbered as the node numbers them when both see the same first
messages; a decision is matched to a frame by its stamp. Only the last `KEEP` frames' messages
are kept (0.4 MB an image): an older frame is a `FrameNotKept` (an InputError). A frame's images are decoded when
the app asks for it (it draws about one in three), not as they come.

The sequence interface (`planner.io.datasets.Sequence`'s, as `planner.io.ros.replay.BagSequence`):
``name``, ``n_frames`` (grows), ``rate_hz``, ``keyframes``, ``starts``, ``cell``, ``frame(k)``,
``sensor_frame(k)``; plus ``live`` (True), ``decision(k)`` (the node's, or None) and ``joints``
(the arm's latest configuration, rad).
"""

from __future__ import annotations

import collections
import json
import threading
import time

import numpy as np

from planner.base.errors import FrameNotKept, InputError
from planner.cell.scene_spec import Scene, sequence_frame_name
from planner.io.ros.frame_sync import SyncedFrame
from planner.io.ros.live_node import LiveNode, NodeSettings
from planner.io.ros.replay import scene_of
from planner.perception.live_planner import SensorFrame

KEEP = 90  # frames whose sensor data are kept (3 s at 30 Hz)
DECISIONS_KEPT = 100_000  # the node's decisions kept (the policy's timeline): about an hour at 30 Hz


class LiveView:
    """A live cell as a growing sequence (module docstring)."""

    live = True

    def __init__(self, settings: NodeSettings, name: str = "live", keep: int = KEEP):
        self.settings, self.name = settings, name
        self.rate_hz = float(settings.rate_hz)
        self.keyframes: dict = {}
        self.starts = ((settings.start or 0) + 1,)
        self.n_frames = 0
        self._keep = int(keep)
        self._frames: collections.OrderedDict[int, tuple[int, tuple, np.ndarray | None]] = collections.OrderedDict()
        self._decoded: tuple[int, SensorFrame] | None = None  # the last frame asked for
        self._decisions: collections.OrderedDict[int, dict] = collections.OrderedDict()  # stamp ms → decision
        self._lock = threading.Lock()
        self.node = LiveNode(settings, lambda topic, kind, message: None, on_frame=self._on_frame)
        self.period_ms = 1e3 / self.rate_hz

    # ------------------------------------------------------------ messages in (the transport's thread)

    def topics(self) -> dict[str, str]:
        """topic → role of everything watched: the node's inputs and its decisions ("decision")."""
        return {**self.settings.subscriptions(), self.settings.decisions_topic: "decision"}

    def on_message(self, topic: str, message, received: float | None = None) -> None:
        if topic == self.settings.decisions_topic:
            try:
                decision = json.loads(message.data)
            except (ValueError, AttributeError, TypeError):
                return
            if isinstance(decision, dict) and decision.get("frame") is not None and "stamp" in decision:
                with self._lock:
                    self._decisions[round(float(decision["stamp"]) * 1e3)] = decision
                    while len(self._decisions) > DECISIONS_KEPT:
                        self._decisions.popitem(last=False)
            return
        self.node.on_message(topic, message, received)

    def _on_frame(self, synced: SyncedFrame, arm: np.ndarray | None) -> None:
        with self._lock:
            self._frames[synced.index] = (synced.time_ns, synced.items, arm)
            while len(self._frames) > self._keep:
                self._frames.popitem(last=False)
            self.n_frames = synced.index + 1

    # ------------------------------------------------------------ the sequence (the app's threads)

    @property
    def cell(self) -> Scene | None:
        return self.node.cell

    @property
    def joints(self) -> np.ndarray | None:
        """(6,) rad: the arm's latest configuration on the joint states topic (None before one)."""
        positions = self.node.joint_positions
        return np.array(positions[-1]) if positions else None

    def wait(self, timeout_s: float, progress=None) -> LiveView:
        """Block until the cell is known and one frame has come (the app's loader); InputError
        naming what is still missing after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while self.n_frames == 0:
            if time.monotonic() > deadline:
                missing = self.node.waiting_for() or ["a frame from every sensor"]
                raise InputError(f"live cell: nothing after {timeout_s:g} s; waiting for {'; '.join(missing)}")
            if progress:
                progress("waiting for the live cell: " + ("; ".join(self.node.waiting_for()) or "a frame"), 0.1)
            time.sleep(0.05)
        return self

    def _kept(self, k: int) -> tuple[int, tuple, np.ndarray | None]:
        with self._lock:
            found = self._frames.get(int(k))
            first = next(iter(self._frames), None)
        if found is None:
            raise FrameNotKept(
                f"live {self.name}: frame {k!r} not kept (frames {first}..{self.n_frames - 1} are; "
                f"the last {self._keep})"
            )
        return found

    def sensor_frame(self, k: int) -> SensorFrame:
        """Frame k as the sensors gave it, decoded now (the last one asked for is kept)."""
        decoded = self._decoded
        if decoded is not None and decoded[0] == int(k):
            return decoded[1]
        time_ns, items, arm = self._kept(k)
        depths, clouds = self.node.decode(items)
        frame = SensorFrame(time_ns / 1e9, depths, clouds, arm_joints=arm)
        self._decoded = (int(k), frame)
        return frame

    def frame(self, k: int) -> Scene:
        cell = self.cell
        if cell is None:
            raise InputError(f"live {self.name}: the cell is not known yet")
        return scene_of(cell, self.sensor_frame(k), sequence_frame_name(self.name, int(k)))

    def decision(self, k: int) -> dict | None:
        """The node's decision for frame k (matched by stamp within half a period), None if none
        came (yet) or the frame is no longer kept."""
        try:
            time_ns = self._kept(k)[0]
        except InputError:
            return None
        key = round(time_ns / 1e6)
        half = max(int(self.period_ms / 2), 1)  # ms: the node's and the watcher's frame times may differ
        with self._lock:
            for offset in range(half + 1):  # the nearest first
                for at in (key - offset, key + offset):
                    if at in self._decisions:
                        return self._decisions[at]
        return None

    def newest_decided(self) -> int | None:
        """The newest kept frame the node's decision has come for (None: none yet)."""
        with self._lock:
            kept = list(reversed(self._frames))
        return next((k for k in kept if self.decision(k) is not None), None)

    def decisions(self) -> list[dict]:
        """The node's decisions so far, in order (the policy's timeline)."""
        with self._lock:
            return list(self._decisions.values())
