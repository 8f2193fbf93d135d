"""Self-contained exports: a session's state drawn by the same `SceneView` onto a private,
loopback-only Viser server, serialised as a .viser file and an HTML page that plays it offline.

Each browser session has its own 3D scene, so an export cannot read "the" scene of the shared
server: it draws the snapshot it is given, once (a scene) or frame after frame (a recording)."""

from __future__ import annotations

import base64
import contextlib
import io
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

import viser
from viser.theme import TitlebarButton, TitlebarConfig

from dnbv_viz.scene_view import SceneView, framing
from dnbv_viz.state import AppState, Store


def caption_parts(state: AppState) -> list[str]:
    """What an export shows: scene (and frame), start → next, w, m0."""
    shown, inputs = state.shown, state.inputs
    parts = [f"{inputs.scene}" + (f" · frame {shown.frame_index}" if shown.sequence is not None else "")]
    decision = shown.decision
    if decision is not None:
        parts.append(f"start {decision.start + 1} → next {decision.next + 1}")
        w = decision.weights
        parts.append(f"w = [{w.nocc:.3f}, {w.vis:.3f}, {w.dist:.3f}, {w.jt:.3f}] (nocc, vis, dist, jt)")
        parts.append(f"m0 = {decision.m0}")
    return parts


def caption(state: AppState) -> str:
    """One line saying what an export shows: scene, frame, start → next, w, m0."""
    return " · ".join(caption_parts(state))


def caption_titlebar(state: AppState) -> TitlebarConfig:
    """The caption as the page's title bar, one item per part: a bar above the 3D view, so it
    covers nothing of it from any viewpoint (a 3D label over the dome hid facet indices)."""
    return TitlebarConfig(
        buttons=tuple(TitlebarButton(text=part, icon=None, href=None) for part in caption_parts(state)), image=None
    )


def embed_html(viser_bytes: bytes, dark_mode: bool = False) -> str:
    """A self-contained page of Viser's bundled client playing ``viser_bytes`` (a .viser
    recording), as `viser.infra.StateSerializer.as_html` does for a serializer."""
    client_html = (Path(str(viser.__file__)).parent / "client" / "build" / "index.html").read_text()
    data = base64.b64encode(viser_bytes).decode("ascii")
    inject = (
        f'<script>window.__VISER_EMBED_DATA__="{data}";'
        f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};</script>"
    )
    head_end = client_html.index("</head>")
    return client_html[:head_end] + inject + client_html[head_end:]


class _Private:
    """A Viser server on a free loopback port, with the view drawn from a private store."""

    def __init__(self, state: AppState, camera: tuple | None):
        with contextlib.redirect_stdout(io.StringIO()):  # Viser prints a banner per server
            self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.server.scene.set_up_direction("+z")
        state = replace(state, display=replace(state.display, animate=False))
        self.store = Store(state)
        self.view = SceneView(self.server, self.store, robot_thread=False)
        self.store.publish_all()
        frame = state.shown.frame
        if frame is None:
            raise ValueError("nothing to export: no frame is shown")
        eye, look_at = camera[:2] if camera is not None else framing(frame.dome)
        self.server.initial_camera.position, self.server.initial_camera.look_at = tuple(eye), tuple(look_at)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self._caption(state)

    def _caption(self, state: AppState) -> None:
        """The caption in the page's title bar (Viser records the theme in .viser files)."""
        self.server.gui.configure_theme(titlebar_content=caption_titlebar(state), show_share_button=False)

    def show(self, state: AppState) -> None:
        self.store.update(shown=state.shown)
        self._caption(state)

    def close(self) -> None:
        self.view.stop()
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()


def export_scene(state: AppState, camera: tuple | None = None) -> tuple[bytes, str]:
    """(.viser bytes, HTML page) of the state as drawn. camera: (eye, look-at) of the page's
    opening viewpoint, world (default: the app's framing of the dome)."""
    private = _Private(state, camera)
    try:
        serializer = private.server.get_scene_serializer()
        data = serializer.serialize()
        return data, private.server.scene.as_html()
    finally:
        private.close()


def export_recording(states: Iterable[AppState], rate_hz: float, camera: tuple | None = None) -> tuple[bytes, str, int]:
    """(.viser bytes, HTML page playing it, frames) of the states drawn one after another at
    ``rate_hz``."""
    iterator = iter(states)
    first = next(iterator)
    private = _Private(first, camera)
    try:
        serializer = private.server.get_scene_serializer()
        count = 1
        serializer.insert_sleep(1.0 / rate_hz)
        for state in iterator:
            private.show(state)
            serializer.insert_sleep(1.0 / rate_hz)
            count += 1
        data = serializer.serialize()
        return data, embed_html(data), count
    finally:
        private.close()
