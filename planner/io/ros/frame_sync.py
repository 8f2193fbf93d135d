"""Frames at a fixed rate from the sensors' streams: for each frame the message of every sensor nearest
its time, within the tolerance, or the last one held (reported per frame)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from planner.base.errors import InputError

if TYPE_CHECKING:
    pass


JOINT_STATE_GAP_S = 0.1  # s: a longer gap between joint states is reported (UR drivers publish at 125-500 Hz)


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


def plan_frames(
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


def hold_stale(streams: list[SensorStream], times: np.ndarray, choice: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(served (K, S) int64: the message each frame serves of each sensor, fresh (K, S) bool):
    a sensor without a fresh message at a frame — none within the tolerance (−1 in ``choice``),
    or the message the previous frame served — holds its last one: the previous frame's; at frame
    0, its latest message at or before the frame's time (its first, if none: not in a `plan`,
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
