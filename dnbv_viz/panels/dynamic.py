"""The Dynamic folder: frames, keyframes, play / pause, speed, and the tracked paths' legend."""

from __future__ import annotations

import math

import viser

from dnbv_viz.controllers.playback import PlaybackController
from dnbv_viz.controllers.policies import PoliciesController
from dnbv_viz.layers import PATH_COLOURS
from dnbv_viz.panels.common import Binder, ProgressBar, set_prop
from dnbv_viz.state import AppState, Store
from planner.tracking.policies import POLICIES

KEYFRAMES = ("a", "b", "c", "d", "e")
CHOOSE_A_SEQUENCE = "choose **dynamic** (or a **mocap-…** sequence of recorded people) in the Scene folder"


def legend_html(state: AppState) -> str:
    playback = state.playback
    if not playback.tracks:
        return f"<small>{playback.paths_note or 'tracked paths: computing …'}</small>"
    rows, k = [], state.shown.frame_index
    for i, (start, track) in enumerate(playback.tracks.items()):
        r, g, b = PATH_COLOURS[i % len(PATH_COLOURS)]
        now = int(track.path[min(k, len(track.path) - 1)]) + 1
        rows.append(
            f"<span style='color:rgb({r},{g},{b})'>■</span> from {start + 1}: {track.jumps} jumps, "
            f"{track.distance_cm:.0f} cm, {int(track.occluded.sum())} occluded frames; now at {now}"
        )
    if playback.paths_note:
        rows.append(f"⚠ {playback.paths_note}")
    return "<small>" + "<br>".join(rows) + "</small>"


def status_markdown(state: AppState) -> str:
    """The frame shown, the rate and keyframes; while playing, the frames drawn per second of
    those the clock asks (rate × speed), the frames skipped because planning fell behind, and
    how long planning the frame drawn took."""
    sequence, playback, k = state.shown.sequence, state.playback, state.shown.frame_index
    assert sequence is not None, "the Dynamic status is for a sequence"
    key_at = [key for key, v in sequence.keyframes.items() if v == k]
    playing = ""
    if playback.playing:
        asked = sequence.rate_hz * playback.speed
        drawn = f"{playback.fps:.1f}" if math.isfinite(playback.fps) else "–"
        playing = f", playing at {playback.speed:g}×: {drawn} of {asked:g} frames a second drawn"
        if playback.skipped:
            playing += f", **{playback.skipped} skipped** (planning falls behind the clock)"
        if math.isfinite(state.shown.label_ms):
            playing += f"; frame planned from its depth images in {state.shown.label_ms:.0f} ms"
    keyframes = ", ".join(f"{key} = {v}" for key, v in sorted(sequence.keyframes.items()))
    about = getattr(sequence, "description", "")  # a recorded people's sequence says who is where
    return (
        f"frame **{k}** of {sequence.n_frames - 1}"
        + (f" (keyframe **{key_at[0]}**)" if key_at else "")
        + f" · {sequence.rate_hz:g} Hz{playing}  \n"
        + (f"keyframes: {keyframes}" if keyframes else "no keyframes")
        + (f"  \n{about}" if about else "")
    )


STRIP_COLOURS = {  # (occluded, moving) → colour of a frame's cell in a policy's timeline
    (False, False): "#c7e9c0",
    (True, False): "#d62728",
    (False, True): "#6baed6",
    (True, True): "#7b3294",
}
STRIP_MEANINGS = {  # (occluded, moving) → what the key says of that colour
    (False, False): "target seen, arm at rest",
    (True, False): "occluded",
    (False, True): "moving",
    (True, True): "both",
}


def strip_key_html() -> str:
    """The timeline's key: every colour a cell can have, with what it means."""
    return " ".join(
        f"<span style='color:{STRIP_COLOURS[cell]}'>■</span> {meaning}" for cell, meaning in STRIP_MEANINGS.items()
    )


def policy_timeline_html(state: AppState) -> str:
    """Per policy: its figures and a strip of the sequence's frames — target occluded in the
    camera (red), arm moving (blue), both (purple), target seen with the arm at rest (green) — the
    shown frame outlined; the key names every colour (`strip_key_html`)."""
    playback = state.playback
    if not playback.policy_runs:
        return f"<small>policies: {playback.policy_note or 'computing …'}</small>"
    k = -1 if playback.playing else state.shown.frame_index  # no per-frame resend while playing
    rows = []
    for policy, run in playback.policy_runs.items():
        moving = run.held < 0
        for decided, *_ in run.moves:
            moving[decided] = True
        cells = "".join(
            f"<span style='flex:1;height:9px;background:{STRIP_COLOURS[bool(o), bool(m)]};"
            + ("outline:2px solid #000;z-index:1;" if i == k else "")
            + "'></span>"
            for i, (o, m) in enumerate(zip(run.occluded, moving, strict=True))
        )
        figures = run.metrics()
        collisions = "–" if figures["collisions"] is None else figures["collisions"]
        name = f"<b>{policy}</b>" if policy == playback.policy else policy
        rows.append(
            f"{name}: {100 * figures['occluded_fraction']:.0f} % occluded, {figures['moves']} moves, "
            f"{figures['path_m']:.2f} m, {figures['transit_frames']} in transit, {collisions} collisions, "
            f"{figures['plan_ms_per_frame']:.1f} ms"
            f"<div style='display:flex;gap:0;margin:1px 0 5px 0'>{cells}</div>"
        )
    return f"<small>arm in real time, from the start view ({strip_key_html()}):<br>" + "".join(rows) + "</small>"


class DynamicPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        binder: Binder,
        store: Store,
        playback: PlaybackController,
        policies: PoliciesController,
    ):
        self.binder = binder
        with gui.add_folder("Dynamic", expand_by_default=False):
            self.status = gui.add_markdown(CHOOSE_A_SEQUENCE)
            self.play = binder.on_click(
                gui.add_button("▶ play", disabled=True),
                lambda e: playback.set_playing(not store.snapshot().playback.playing),
                "Play",
            )
            self.frame = binder.on_update(
                gui.add_slider("frame", min=0, max=1, step=1, initial_value=0, disabled=True),
                lambda e: playback.show_frame(int(self.frame.value)),
                "Frame",
            )
            self.keyframes = binder.on_click(
                gui.add_button_group("keyframe", KEYFRAMES, visible=False),
                lambda e: playback.jump_to_keyframe(self.keyframes.value),
                "Keyframe",
            )
            self.speed = binder.on_update(
                gui.add_slider("speed (× rate)", min=0.1, max=2.0, step=0.1, initial_value=1.0),
                lambda e: playback.set_speed(float(self.speed.value)),
                "Speed",
            )
            self.track_from = binder.on_click(
                gui.add_button_group("track from", ("–",), visible=False),
                lambda e: self.track_from.value.isdigit() and playback.track_from(int(self.track_from.value)),
                "Track from",
            )
            self.show_paths = binder.on_update(
                gui.add_checkbox("tracked paths (Fig. 7f)", True),
                lambda e: playback.set_show_paths(self.show_paths.value),
                "Paths",
            )
            self.policy = binder.on_update(
                gui.add_dropdown("policy (path drawn)", POLICIES, initial_value=store.snapshot().playback.policy),
                lambda e: policies.set_policy(str(self.policy.value)),
                "Policy",
            )
            self.progress = ProgressBar(gui, "dynamic")
            self.legend = gui.add_html("")
            self.timeline = gui.add_html("")
        store.subscribe(("shown", "playback", "status", "labelling"), self.render)

    def render(self, state: AppState, changed: frozenset[str]) -> None:
        sequence, playback = state.shown.sequence, state.playback
        active = sequence is not None
        self.progress.render(state)
        set_prop(self.play, "disabled", not active)
        set_prop(self.keyframes, "visible", sequence is not None and bool(sequence.keyframes))
        set_prop(self.track_from, "visible", active)
        set_prop(self.frame, "disabled", not active)
        set_prop(self.play, "label", "❚❚ pause" if playback.playing else "▶ play")
        if not active:
            with self.binder.quiet():  # no frame of the sequence shown before stays on the slider
                set_prop(self.frame, "value", 0)
            set_prop(self.status, "content", CHOOSE_A_SEQUENCE)
            set_prop(self.legend, "content", "")
            set_prop(self.timeline, "content", "")
            return
        k = state.shown.frame_index
        with self.binder.quiet():
            set_prop(self.frame, "max", max(1, sequence.n_frames - 1))
            set_prop(self.frame, "value", k)
            set_prop(self.track_from, "options", tuple(str(s) for s in sequence.starts) or ("–",))
            set_prop(
                self.keyframes, "options", tuple(key for key in KEYFRAMES if key in sequence.keyframes) or KEYFRAMES
            )
        set_prop(self.status, "content", status_markdown(state))
        if state.labelling.hides_choices:  # the tracked views and the policies' runs are the planner's choices
            set_prop(self.legend, "content", "<small>tracked paths and policies: hidden while blind labelling</small>")
            set_prop(self.timeline, "content", "")
        else:
            set_prop(self.legend, "content", legend_html(state))
            set_prop(self.timeline, "content", policy_timeline_html(state))
        with self.binder.quiet():
            set_prop(self.policy, "value", playback.policy)
