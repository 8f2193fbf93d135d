"""What every panel shares: binding a GUI event to a controller call, and a progress bar."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import viser

from dnbv_viz.sources import describe_error
from dnbv_viz.state import AppState
from planner.base.errors import InputError

Notify = Callable[[str, str, str], None]


def same(a: Any, b: Any) -> bool:
    """Equal values, arrays and tuples of arrays included (NaN equal to NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        try:
            return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))
        except TypeError:  # not numeric
            return a.shape == b.shape and bool(np.array_equal(a, b))
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=False))
    return bool(a == b)


def set_prop(handle: Any, name: str, value: Any) -> None:
    """Set a GUI property only when it changes (every assignment is a message to the browser)."""
    if not same(getattr(handle, name), value):
        setattr(handle, name, value)


class Binder:
    """Wires GUI events to actions. An action runs with the event; an `InputError` (or any other
    error) becomes a notification titled ``title``, never a traceback. Values a panel sets while
    rendering (inside `quiet`) fire no action: Viser calls on_update synchronously when the
    server sets a value."""

    def __init__(self, notify: Notify):
        self._notify = notify
        self._local = threading.local()

    @contextlib.contextmanager
    def quiet(self) -> Iterator[None]:
        self._local.depth = getattr(self._local, "depth", 0) + 1
        try:
            yield
        finally:
            self._local.depth -= 1

    @property
    def is_quiet(self) -> bool:
        return getattr(self._local, "depth", 0) > 0

    def _handler(self, action: Callable[[Any], Any], title: str):
        def handler(event) -> None:
            if self.is_quiet:
                return
            try:
                action(event)
            except InputError as error:
                self._notify(title, str(error), "error")
            except Exception as error:
                self._notify(title, describe_error(error), "error")

        return handler

    def on_update(self, handle, action: Callable[[Any], Any], title: str):
        handle.on_update(self._handler(action, title))
        return handle

    def on_click(self, handle, action: Callable[[Any], Any], title: str):
        handle.on_click(self._handler(action, title))
        return handle


class ProgressBar:
    """A bar and a one-line message under it, shown while ``status.progress`` has ``folder``."""

    def __init__(self, gui: viser.GuiApi, folder: str):
        self.folder = folder
        self.bar = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.text = gui.add_markdown("", visible=False)

    def render(self, state: AppState) -> None:
        shown = state.status.progress.get(self.folder)
        if shown is None:
            set_prop(self.bar, "visible", False)
            set_prop(self.text, "visible", False)
            return
        message, fraction = shown
        set_prop(self.bar, "value", float(np.clip(100.0 * fraction, 0.0, 100.0)))
        set_prop(self.bar, "visible", True)
        set_prop(self.text, "content", f"<small>{message}</small>" if message else "")
        set_prop(self.text, "visible", bool(message))


def fixed_height(html: str, lines: int) -> str:
    """HTML of a block ``lines`` lines high whatever its text, so the controls below never move."""
    return f'<div style="height:{1.45 * lines:.2f}em;overflow:hidden;font-size:0.85em;line-height:1.45">{html}</div>'


def pct(agree: int, compared: int) -> str:
    return f"{agree} of {compared} ({100.0 * agree / compared:.1f} %)" if compared else "no label yet"
