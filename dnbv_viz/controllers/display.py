"""Display options: how things are drawn, never what is planned."""

from __future__ import annotations

from dnbv_viz.controllers.context import Context
from planner.base.errors import InputError

COLOUR_MODES = ("state", "p_total", "occluders")
ROBOT_MESHES = ("light", "detailed")


class DisplayController:
    def __init__(self, ctx: Context):
        self.store = ctx.store

    def set_colour_mode(self, mode: str) -> None:
        if mode not in COLOUR_MODES:
            raise InputError(f"dome colour {mode!r}: expected one of {', '.join(COLOUR_MODES)}")
        self.store.edit("display", colour_mode=mode)

    def set_point_size(self, size: float) -> None:
        if not 0.0 < float(size) <= 0.1:
            raise InputError(f"point size {size!r}: expected metres in (0, 0.1]")
        self.store.edit("display", point_size=float(size))

    def set_max_points(self, points: int) -> None:
        if int(points) < 1000:
            raise InputError(f"points shown {points!r}: expected at least 1000")
        self.store.edit("display", max_points=int(points))

    def set_sensor_visible(self, name: str, visible: bool) -> None:
        hidden = set(self.store.snapshot().display.hidden_sensors)
        (hidden.discard if visible else hidden.add)(name)
        self.store.edit("display", hidden_sensors=frozenset(hidden))

    def set_labels_visible(self, visible: bool) -> None:
        self.store.edit("display", show_labels=bool(visible))

    def set_robot_visible(self, visible: bool) -> None:
        self.store.edit("display", show_robot=bool(visible))

    def set_robot_meshes(self, meshes: str) -> None:
        if meshes not in ROBOT_MESHES:
            raise InputError(f"UR10 meshes {meshes!r}: expected one of {', '.join(ROBOT_MESHES)}")
        self.store.edit("display", robot_meshes=meshes)

    def set_animate(self, animate: bool) -> None:
        self.store.edit("display", animate=bool(animate))
