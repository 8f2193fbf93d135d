"""The Inspect folder: one facet's planner terms, the P curves over the views, the camera preview."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from dnbv_viz.controllers.inspect import PREVIEW_SIZE, InspectController
from dnbv_viz.controllers.labelling import truth_next
from dnbv_viz.panels.common import Binder, set_prop
from dnbv_viz.sources import prescribed_column
from dnbv_viz.state import AppState, Store

# Plain dicts of uPlot options (viser passes them through), typed loosely for that reason.
SERIES: tuple[Any, ...] = (
    {"label": "view"},
    {"label": "P_total", "stroke": "black", "width": 2, "points": {"show": True, "size": 4}},
    {"label": "w·P_nocc", "stroke": "#8434aa", "width": 1},
    {"label": "w·P_vis", "stroke": "#1e6eff", "width": 1},
    {"label": "w·P_dist", "stroke": "#e08000", "width": 1},
    {"label": "w·P_jt", "stroke": "#19aa46", "width": 1},
    {"label": "P̃ (α)", "stroke": "#e02323", "width": 1, "dash": (4, 3), "scale": "p"},
    # Markers along the top of the chart, on their own fixed scale: a NaN (a gap) would break
    # uPlot's automatic ranges (the chart then draws no curve and no x axis), so the views not
    # marked sit outside the scale's range, where uPlot clips them.
    {
        "label": "next",
        "stroke": "#e12323",
        "width": 0,
        "scale": "mark",
        "points": {"show": True, "size": 11, "fill": "#e12323"},
    },
    {
        "label": "selected",
        "stroke": "#141414",
        "width": 0,
        "scale": "mark",
        "points": {"show": True, "size": 11, "fill": "#ffffff"},
    },
    {
        "label": "label",
        "stroke": "#19aa46",
        "width": 0,
        "scale": "mark",
        "points": {"show": True, "size": 11, "fill": "#19aa46"},
    },
)
MARK_HEIGHTS = (0.96, 0.90, 0.84)  # next, selected, label: heights on the "mark" scale [0, 1]
OFF_CHART = -1.0


def marker(n: int, view: int | None, height: float) -> np.ndarray:
    """(n,) a point at ``height`` for ``view``, the other views off the chart (never NaN)."""
    out = np.full(n, OFF_CHART)
    if view is not None:
        out[view] = height
    return out


def chart_data(state: AppState) -> tuple[np.ndarray, ...] | None:
    """The chart's columns for the shown decision: one finite value per view in every column
    (unreachable views drawn at 0)."""
    frame, decision = state.shown.frame, state.shown.decision
    if frame is None or decision is None:
        return None
    n = frame.dome.n_views
    terms, w = decision.terms, decision.weights
    p_total = np.nan_to_num(np.asarray(terms.p_total, dtype=np.float64))
    try:
        column = np.nan_to_num(
            prescribed_column(frame, state.inputs.alphas, state.inputs.m0, decision.start, state.fit.reading.theta)
        )
    except Exception:  # the prescribed score is a guide here; the plan does not depend on it
        column = np.zeros(n)
    columns = [
        np.arange(1, n + 1, dtype=np.float64),
        p_total,
        w.nocc * terms.p_nocc,
        w.vis * terms.p_vis,
        w.dist * terms.p_dist,
        w.jt * terms.p_jt,
        column,
    ]
    columns = [np.nan_to_num(np.asarray(c, dtype=np.float64)) for c in columns]
    blind = state.labelling.hides_choices
    if blind:  # every P curve (and P̃) peaks near a choice: blind labelling shows none of them
        columns = [columns[0]] + [np.zeros(n) for _ in columns[1:]]
    marked = (None if blind else decision.next, state.selection.view, None if blind else truth_next(state))
    columns += [marker(n, view, height) for view, height in zip(marked, MARK_HEIGHTS, strict=False)]
    return tuple(columns)


def chart_scales(n_views: int) -> dict:
    """uPlot scales: x fixed to the views 1..n (an automatic x range kept the first, empty data's
    0..100), P and P̃ automatic, the markers' scale fixed to [0, 1]."""
    return {
        "x": {"time": False, "auto": False, "range": (0.5, n_views + 0.5)},
        "y": {"auto": True},
        "p": {"auto": True},
        "mark": {"auto": False, "range": (0.0, 1.0)},
    }


def view_markdown(state: AppState, view: int) -> str:
    frame, decision = state.shown.frame, state.shown.decision
    assert frame is not None, "a view is inspected only on a shown frame"
    kin, dome = frame.kinematics, frame.dome
    reachable = bool(kin.reachable[view])
    counts = decision.occluders if decision is not None else frame.occluders
    occluded = " — occluded" if decision is not None and decision.occluded[view] else ""
    rows = [
        f"**view {view + 1}** — " + ("reachable" if reachable else f"unreachable ({kin.reasons[view]})"),
        "| | |",
        "|---|---|",
        f"| m_i (occluders) | {int(counts[view])}{occluded} |",
        f"| θ (to the normal) | {math.degrees(dome.theta[view]):.1f}° |",
    ]
    s = state.shown.view
    if s is not None:
        rows.append(
            f"| geodesic from {s + 1} | {math.degrees(frame.geodesic[s, view]):.1f}° = "
            f"{frame.geodesic[s, view] * dome.radius * 100:.1f} cm |"
        )
        jd = kin.joint_distance_from(s)[view]
        rows.append(f"| joint distance from {s + 1} | " + (f"{jd:.3f} rad" if np.isfinite(jd) else "—") + " |")
    if decision is not None and not state.labelling.hides_choices:
        t = decision.terms
        for label, values in (("P_nocc", t.p_nocc), ("P_vis", t.p_vis), ("P_dist", t.p_dist), ("P_jt", t.p_jt)):
            rows.append(f"| {label} | {values[view]:.4f} |")
        ranking = list(decision.ranking())
        rank = f" (rank {ranking.index(view) + 1} of {len(ranking)})" if view in ranking else ""
        rows.append(f"| **P_total** | **{t.p_total[view]:.4f}**{rank} |")
    return "\n".join(rows)


def preview_label(state: AppState) -> str:
    """What the camera preview shows: from which view (the selected one, else the one held) and,
    in a sequence, at which frame; and, when that is not the view and frame asked for now, why
    (rendering, or playing: rendered again when paused)."""
    selection, shown = state.selection, state.shown
    wanted = selection.view if selection.view is not None else shown.view
    if wanted is None:
        return "camera preview"
    which = "the selected view" if selection.view is not None else "the current view"
    if selection.preview_view is None:
        return f"camera preview of {which} {wanted + 1}: rendering …"
    at = f" at frame {selection.preview_frame}" if shown.sequence is not None else ""
    if selection.preview is None:
        text = f"camera preview from view {selection.preview_view + 1}{at}: no cloud to render in this frame"
    else:
        text = (
            f"camera preview from view {selection.preview_view + 1}{at} (the cloud seen by a Kinect-like camera there)"
        )
    if (selection.preview_view, selection.preview_frame) != (wanted, shown.frame_index):
        now = f"{which} {wanted + 1}" + (f" at frame {shown.frame_index}" if shown.sequence is not None else "")
        text += f" — {now}: " + ("rendered when paused" if state.playback.playing else "rendering …")
    return text


class InspectPanel:
    def __init__(self, gui: viser.GuiApi, binder: Binder, store: Store, inspect: InspectController):
        width, height = PREVIEW_SIZE
        with gui.add_folder("Inspect", expand_by_default=True) as self.folder:
            self.details = gui.add_markdown("click a facet of the dome")
            empty = tuple(np.zeros(2) for _ in SERIES)
            axes: tuple[Any, ...] = (
                {"label": "view"},
                {"scale": "y", "label": "P"},
                {"scale": "p", "side": 1, "label": "P̃", "grid": {"show": False}},
            )
            scales = chart_scales(44)
            self.plot = gui.add_uplot(
                empty,
                SERIES,
                title="P over the views from the start",
                scales=scales,
                axes=axes,
                legend={"show": True},
                aspect=1.4,
                padding=(18, 8, 0, 0),
            )
            self._blank = np.full((height, width, 3), 255, np.uint8)
            self.preview = gui.add_image(self._blank, label="camera preview", format="jpeg", jpeg_quality=85)
            self.make_start = binder.on_click(
                gui.add_button("make this the start view", disabled=True), lambda e: inspect.make_start(), "Start view"
            )
        self._preview_shown: object = self._blank
        store.subscribe(
            ("shown", "selection", "labelling", "inputs", "playback", "fit"), self.render
        )  # fit: P̃ follows its θ

    def render(self, state: AppState, changed: frozenset[str]) -> None:
        frame = state.shown.frame
        if frame is None:
            return
        selection = state.selection
        if not state.playback.playing:  # a chart redrawn at 30 Hz only costs the browser
            data = chart_data(state)
            if data is not None:
                set_prop(self.plot, "scales", chart_scales(frame.dome.n_views))
                set_prop(self.plot, "data", data)
                decision = state.shown.decision
                set_prop(
                    self.plot,
                    "title",
                    f"P over the views from {decision.start + 1} (next {decision.next + 1})"
                    if not state.labelling.hides_choices
                    else f"P over the views from {decision.start + 1}: hidden while blind labelling",
                )
        view = selection.view
        set_prop(self.make_start, "disabled", view is None or not bool(frame.kinematics.reachable[view]))
        set_prop(
            self.details,
            "content",
            "click a facet of the dome (outside labelling mode) to inspect it"
            if view is None
            else view_markdown(state, view),
        )
        image = selection.preview if selection.preview is not None else self._blank
        if image is not self._preview_shown:
            self._preview_shown = image
            self.preview.image = image  # pyright: ignore[reportAttributeAccessIssue]  (viser's setter takes an array)
        set_prop(self.preview, "label", preview_label(state))
