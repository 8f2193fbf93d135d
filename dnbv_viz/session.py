"""One browser's session: its state, controllers, 3D view and GUI folders.

A session is drawn on a target: one client (``dnbv serve``: each browser has its own scene,
start view, selection, labeller and labelling mode) or the server itself (every browser sees
the same; the server-side tests and the benchmark). The dataset, the prepared frames and the
label files are shared through the `Library`; the label files' lock keeps concurrent writes
safe."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import viser

from dnbv_viz.controllers import (
    Context,
    ExportController,
    InspectController,
    LabellingController,
    PlanningController,
    PlaybackController,
)
from dnbv_viz.controllers.display import DisplayController
from dnbv_viz.controllers.fitting import FittingController
from dnbv_viz.controllers.policies import PoliciesController
from dnbv_viz.panels.common import Binder
from dnbv_viz.panels.dynamic import DynamicPanel
from dnbv_viz.panels.export import ExportPanel
from dnbv_viz.panels.inspect import InspectPanel
from dnbv_viz.panels.labelling import LabellingPanel
from dnbv_viz.panels.scene import ScenePanel
from dnbv_viz.panels.weights import WeightsPanel
from dnbv_viz.scene_view import SceneView
from dnbv_viz.sources import Library, describe_error
from dnbv_viz.state import AppState, Display, Status, Store

COLOURS: dict[str, Literal["red", "yellow", "green", "blue"]] = {
    "error": "red",
    "warning": "yellow",
    "success": "green",
    "info": "blue",
}


@dataclass(frozen=True)
class Panels:
    scene: ScenePanel
    inspect: InspectPanel
    weights: WeightsPanel
    dynamic: DynamicPanel
    labelling: LabellingPanel
    export: ExportPanel


class Session:
    def __init__(
        self,
        target: viser.ViserServer | viser.ClientHandle,
        library: Library,
        display: Display | None = None,
        verbose: bool = False,
    ):
        self.target = target
        self.library = library
        self.store = Store(
            AppState(
                display=display if display is not None else Display(), status=Status(catalog=library.catalog.status)
            )
        )
        self.ctx = Context(self.store, library, self._notify_browser, verbose=verbose)
        self.planning = PlanningController(self.ctx)
        self.display = DisplayController(self.ctx)
        self.fitting = FittingController(self.ctx, self.planning)
        self.playback = PlaybackController(self.ctx, self.planning)
        self.policies = PoliciesController(self.ctx)
        self.labelling = LabellingController(self.ctx, self.planning)
        self.inspect = InspectController(self.ctx, self.planning)
        self.export = ExportController(self.ctx, self.planning, self.playback)
        self.view = SceneView(target, self.store, on_click=self._facet_clicked)
        gui = target.gui
        # No share button: it opens a public tunnel, which a local labelling tool must not offer.
        gui.configure_theme(control_width="large", show_share_button=False)
        binder = Binder(self.ctx.notify)
        self.binder = binder
        self.panels = Panels(
            scene=ScenePanel(
                gui, binder, self.store, library.catalog.names, self.planning, self.display, self.inspect, self.view
            ),
            inspect=InspectPanel(gui, binder, self.store, self.inspect),
            weights=WeightsPanel(gui, binder, self.store, self.planning, self.fitting),
            dynamic=DynamicPanel(gui, binder, self.store, self.playback, self.policies),
            labelling=LabellingPanel(gui, binder, self.store, self.labelling, library),
            export=ExportPanel(gui, binder, self.store, self.export),
        )
        self._opener = self.ctx.worker("open")

    @property
    def log(self):
        return self.ctx.log

    @property
    def state(self) -> AppState:
        return self.store.snapshot()

    def open(self, scene: str | None = None, wait: bool = True) -> None:
        """Show ``scene`` (or the catalogue's first; if it fails, the next that loads), in this
        thread if ``wait``, else in the background."""
        names = self.library.catalog.names
        first = scene or names[0]
        order = [first] + [n for n in names if n != first]

        def run() -> None:
            any(self.planning.select_scene(name) for name in order)
            self.store.publish_all()

        if wait:
            run()
        else:
            self._opener.submit(run)

    def _facet_clicked(self, view0: int, event) -> None:
        try:
            if self.store.snapshot().labelling.enabled:
                self.labelling.click(view0)
            else:
                self.inspect.select(view0)
        except Exception as error:
            self.ctx.notify("Click", describe_error(error), "error")

    def _notify_browser(self, title: str, body: str, level: str) -> None:
        target = self.target
        clients = list(target.get_clients().values()) if isinstance(target, viser.ViserServer) else [target]
        for client in clients:
            try:
                client.add_notification(
                    title, body, color=COLOURS.get(level, "blue"), auto_close_seconds=None if level == "error" else 6.0
                )
            except Exception:
                pass  # a browser that just disconnected

    def stop(self) -> None:
        self.labelling.stop()
        self.ctx.stop()
        self.view.stop()
