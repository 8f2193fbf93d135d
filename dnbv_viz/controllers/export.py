"""Export: the scene as shown, or the sequence's playback, as self-contained files (.viser and an
HTML page that opens offline) in the exports folder, with a caption saying what they show."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np

from dnbv_viz import recording
from dnbv_viz.controllers.context import Context
from dnbv_viz.controllers.planning import PlanningController, plan
from dnbv_viz.controllers.playback import PlaybackController
from dnbv_viz.sources import export_path, write_atomic
from dnbv_viz.state import AppState
from planner.base.errors import InputError
from planner.cell.motion_timing import time_path, write_csv, write_ros2_bag
from planner.tracking.sequence_tracking import SequenceFrames, track, track_trajectory


class ExportController:
    def __init__(self, ctx: Context, planning: PlanningController, playback: PlaybackController):
        self.ctx = ctx
        self.store = ctx.store
        self.planning = planning
        self.playback = playback

    @property
    def exports_dir(self) -> Path:
        return self.ctx.library.exports_dir

    def export_scene(self, name: str, camera: tuple | None = None) -> list[Path]:
        """``name``.html and ``name``.viser of the state shown. camera: (eye, look-at), world, of
        the browser that exported (the files open on its viewpoint)."""
        html_path = export_path(name, ".html", self.exports_dir)
        viser_path = export_path(name, ".viser", self.exports_dir)
        state = self.store.snapshot()
        if state.shown.frame is None:
            raise InputError("export: nothing is shown yet")
        data, html = recording.export_scene(state, camera)
        write_atomic(viser_path, data)
        write_atomic(html_path, html.encode("utf-8"))
        self._done(f"saved `{html_path.name}` and `{viser_path.name}`")
        return [html_path, viser_path]

    def frames(self, state: AppState) -> Iterator[AppState]:
        """The sequence's frames tracked from the start at the state's w and m0, as states."""
        sequence = state.shown.sequence
        path = self.planning.tracked_path(
            replace(state, playback=replace(state.playback, path=())), sequence.n_frames - 1
        )
        progress = self.ctx.progress("export")
        for k in range(sequence.n_frames):
            progress(f"recording frame {k + 1} of {sequence.n_frames}", k / sequence.n_frames)
            prepared, clouds = self.playback.frame_prepared(state, k, fast=True)
            decision, error = plan(prepared, path[k], state.inputs)
            yield replace(
                state,
                shown=replace(
                    state.shown,
                    prepared=prepared,
                    frame_index=k,
                    view=path[k],
                    decision=decision,
                    plan_error=error,
                    display_clouds=clouds,
                ),
            )

    def export_recording(self, name: str, camera: tuple | None = None) -> list[Path]:
        """The playback of the shown sequence (every frame, tracked from the start, clouds thinned
        as in playback) as ``name``.viser and an HTML page playing it."""
        state = self.store.snapshot()
        if state.shown.sequence is None:
            raise InputError("recording needs a sequence: choose one (e.g. dynamic) in the Scene folder first")
        html_path = export_path(name, ".html", self.exports_dir)
        viser_path = export_path(name, ".viser", self.exports_dir)
        try:
            data, html, n = recording.export_recording(self.frames(state), state.shown.sequence.rate_hz, camera)
        finally:
            self.ctx.set_progress("export", "", None)
        write_atomic(viser_path, data)
        write_atomic(html_path, html.encode("utf-8"))
        self._done(f"recorded {n} frames: `{html_path.name}`, `{viser_path.name}`")
        return [html_path, viser_path]

    def trajectory(self, state: AppState):
        """The UR10 trajectory of what is shown (`planner.cell.motion_timing.Trajectory`): in a sequence, the
        track from the start at the current w and m0 over every frame, moves leaving when decided;
        in a scene, the planned move start → next."""
        inputs, shown = state.inputs, state.shown
        weights = inputs.weights()
        if shown.frame is None or inputs.start is None or weights is None:
            raise InputError("trajectory: nothing is planned (no frame, start or weights)")
        if shown.sequence is None:
            decision = shown.decision
            if decision is None:
                raise InputError(f"trajectory: not planned ({shown.plan_error})")
            views = [decision.start] if decision.next == decision.start else [decision.start, decision.next]
            return time_path(shown.frame.kinematics.joints[views])
        name, sequence = str(inputs.scene), shown.sequence
        progress = self.ctx.progress("export")
        light = []
        for k in range(sequence.n_frames):
            progress(f"planning frame {k + 1} of {sequence.n_frames}", k / sequence.n_frames)
            light.append(self.ctx.library.light_frame(name, sequence, k).frame)
        self.ctx.set_progress("export", "", None)
        frames = SequenceFrames(
            str(name),
            "full",
            float(sequence.rate_hz),
            np.arange(sequence.n_frames),
            tuple(light),
            dict(sequence.keyframes),
            tuple(sequence.starts),
        )
        result = track(light, inputs.start, weights, inputs.m0, frames.frame_indices)
        return track_trajectory(result, frames)

    def export_trajectory(self, name: str, kind: str = "csv") -> Path:
        """``name``.csv (time, positions, velocities at 125 Hz) or the ROS 2 bag folder ``name``
        (one trajectory_msgs/JointTrajectory) of `trajectory`, in the exports folder."""
        if kind not in ("csv", "bag"):
            raise InputError(f"trajectory format {kind!r}: expected csv or bag")
        path = export_path(name, ".csv" if kind == "csv" else "", self.exports_dir)
        trajectory = self.trajectory(self.store.snapshot())
        if kind == "csv":
            write_csv(path, trajectory)
        else:
            write_ros2_bag(path, trajectory, overwrite=True)
        self._done(f"UR10 trajectory: `{path.name}` ({trajectory.n_waypoints} waypoints, {trajectory.duration:.2f} s)")
        return path

    def _done(self, text: str) -> None:
        """The Export folder's line and a notification: what was written, and the folder it is in."""
        folder = self.exports_dir.resolve()
        self.store.edit("status", export=f"{text} in `{folder}`")
        self.ctx.notify("Exported", f"{text.replace('`', '')} in {folder}", "success")
