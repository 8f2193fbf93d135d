"""The Labelling folder: the labeller, labelling mode (blind by default), progress, undo, the
file to compare with, and the agreement between this labeller and that file (Cohen's κ)."""

from __future__ import annotations

import math

import viser

from dnbv_viz.controllers.labelling import LabellingController, label_progress, shown_case
from dnbv_viz.panels.common import Binder, set_prop
from dnbv_viz.sources import Library
from dnbv_viz.state import AppState, Store
from planner.learning.evaluation import KAPPA_MIN_CASES

NO_TRUTH = "(none)"


def notes_markdown(state: AppState) -> str:
    lab, notes = state.labelling, []
    if lab.error:
        notes.append(f"⚠ {lab.error}")
    if lab.truth_error:
        notes.append(f"⚠ {lab.truth_error}")
    if lab.enabled:
        notes.append(
            "**labelling mode**: click the facet you would move to from the blue start view"
            + (
                " (blind: the planner's and the compared file's choices are hidden — arrows, frustum, P curves, "
                "tracked and policy paths; the UR10 too)"
                if lab.blind
                else " (the UR10 is hidden so it catches no click)"
            )
        )
        if lab.path is None:
            notes.append("⚠ no labeller yet: type your name above")
        if lab.blind and lab.show_disagreements:
            notes.append("*draw disagreements* is off while blind")
    return "  \n".join(notes)


def progress_markdown(state: AppState, library: Library) -> str:
    lab = state.labelling
    if lab.path is None:
        return "<small>no labeller yet</small>"
    done, total, all_done, all_total, loaded = label_progress(state, library.loaded_cases())
    scenes = len(library.catalog.case_names())  # the dataset's: the demo's starts are no cases
    case = shown_case(state)
    if case is not None and case.is_sequence:
        own = lab.file.next_of(case) if lab.file is not None else None
        in_sequence = sum(x.sequence == case.name for x in lab.file.sequence_labels) if lab.file is not None else 0
        here = (
            f"{case.describe()}: "
            + (f"**labelled** (next {own})" if own is not None else "**not labelled**")
            + f" · {in_sequence} label(s) in {case.name}"
        )
    else:
        here = f"{case.name if case is not None else '–'}: **{done} of {total}** starts labelled"
    return f"file `{lab.path.name}`  \n{here}  \ndataset scenes: **{all_done} of {all_total}**" + (
        f" ({loaded} of {scenes} scenes loaded)" if loaded < scenes else ""
    )


def between_markdown(state: AppState) -> str:
    """This labeller's file against the compared one over the dataset's cases both labelled:
    percent agreement, n and, from `planner.learning.evaluation.KAPPA_MIN_CASES` common cases on, κ."""
    lab = state.labelling
    if lab.path is None or lab.truth is None or lab.truth_path is None:
        return ""
    if lab.truth_path == lab.path:
        return "<small>comparing your file with itself</small>"
    between = lab.between
    if between is None:
        return "<small>labeller agreement: no labels yet</small>" if lab.file is None else ""
    n = between.n_common
    if n == 0:
        return f"<small>you and `{lab.truth_path.name}`: no case labelled by both</small>"
    if n < KAPPA_MIN_CASES:  # κ of a few cases says little (of one, always 1)
        kappa = f"Cohen's κ from {KAPPA_MIN_CASES} common cases on (n = {n})"
    else:
        kappa = "Cohen's κ " + ("undefined" if math.isnan(between.kappa) else f"= {between.kappa:.3f}") + f" (n = {n})"
    return (
        f"<small>you vs `{lab.truth_path.name}`: {between.n_agree} of {n} cases agree "
        f"({between.percent:.1f} %), {kappa}; {len(between.disagreements)} disagree</small>"
    )


class LabellingPanel:
    def __init__(
        self, gui: viser.GuiApi, binder: Binder, store: Store, labelling: LabellingController, library: Library
    ):
        self.binder, self.library, self.labelling = binder, library, labelling
        with gui.add_folder("Labelling", expand_by_default=False):
            self.status = gui.add_markdown("")
            self.labeller = binder.on_update(
                gui.add_text("labeller", "", hint="your name: 1-64 of A-Z a-z 0-9 _ -"),
                lambda e: labelling.set_labeller(self.labeller.value),
                "Labeller",
            )
            self.mode = binder.on_update(
                gui.add_checkbox(
                    "labelling mode", False, hint="a click on a facet records it as your next view for this start"
                ),
                lambda e: labelling.set_enabled(self.mode.value),
                "Labelling mode",
            )
            self.blind = binder.on_update(
                gui.add_checkbox(
                    "blind", True, hint="hide the planner's choice and the compared file's label while you label"
                ),
                lambda e: labelling.set_blind(self.blind.value),
                "Blind labelling",
            )
            self.progress = gui.add_markdown("")
            self.undo = binder.on_click(gui.add_button("undo last label"), lambda e: labelling.undo(), "Undo")
            self.truth = binder.on_update(
                gui.add_dropdown(
                    "compare with",
                    labelling.truth_options(),
                    hint="the label file drawn as the green arrow and scored against",
                ),
                lambda e: labelling.set_truth(self.truth.value),
                "Compare with",
            )
            self.between = gui.add_markdown("")
            self.disagreements = binder.on_update(
                gui.add_checkbox(
                    "draw disagreements",
                    False,
                    hint="this scene's cases where you and the compared file disagree: your arrow blue, theirs green",
                ),
                lambda e: labelling.set_show_disagreements(self.disagreements.value),
                "Disagreements",
            )
        store.subscribe(("labelling", "shown", "inputs"), self.render)

    def render(self, state: AppState, changed: frozenset[str]) -> None:
        lab = state.labelling
        set_prop(self.status, "content", notes_markdown(state))
        set_prop(self.progress, "content", progress_markdown(state, self.library))
        set_prop(self.between, "content", between_markdown(state))
        if "labelling" not in changed:
            return
        with self.binder.quiet():
            set_prop(self.mode, "value", lab.enabled)
            set_prop(self.blind, "value", lab.blind)
            set_prop(self.truth, "options", self.labelling.truth_options())
            set_prop(self.truth, "value", lab.truth_path.name if lab.truth_path is not None else NO_TRUTH)
            set_prop(self.disagreements, "disabled", lab.hides_choices)
            set_prop(
                self.disagreements,
                "label",
                "draw disagreements (off while blind)" if lab.hides_choices else "draw disagreements",
            )
