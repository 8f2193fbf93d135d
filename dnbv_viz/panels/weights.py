"""The Weights folder: w (eq. 15), α (eq. 13), m0 (eq. 7), the fit as a preview, presets, and the
live agreement with the compared label file."""

from __future__ import annotations

import numpy as np
import viser

from dnbv_viz.controllers.fitting import READINGS, FittingController, reading_text
from dnbv_viz.controllers.labelling import shown_case
from dnbv_viz.controllers.planning import PlanningController
from dnbv_viz.panels.common import Binder, ProgressBar, pct, set_prop
from dnbv_viz.state import AppState, Store
from planner.core.objective import WEIGHT_NAMES

WEIGHT_LABELS = {"nocc": "w_nocc", "vis": "w_vis", "dist": "w_dist", "jt": "w_jt"}
ALPHA_LABELS = ("α_s", "α_d", "α_θ")
NO_PRESET = "(load a preset)"


WEIGHT_STEP = 0.001  # the sliders' step: the weights they show are rounded to it
ROUNDING = 4 * WEIGHT_STEP / 2  # how far from 1 four weights rounded to the step may sum


def used_text(state: AppState, keep_total: bool = True) -> str:
    """The weights the planner uses (the sliders ÷ their sum) and, when the sliders do not sum
    to 1, that sum. With *keep Σw = 1* a sum within the sliders' rounding of 1 (the paper's w as
    printed, 3 decimals each, sum to 0.999) is 1: no note contradicts the ticked box."""
    used = state.inputs.weights()
    if used is None:
        return "⚠ the weights sum to 0: nothing to plan with"
    total = float(np.sum(state.inputs.weights_raw))
    text = "planner uses w = [" + ", ".join(f"{v:.3f}" for v in used.as_array()) + "]"
    off = abs(total - 1.0)
    if off > 1e-9 and (not keep_total or off > ROUNDING + 1e-12):
        text += f" (the sliders ÷ their sum Σ = {total:.3f}; the argmax is the same)"
    return f"<small>{text}</small>"


def agreement_text(state: AppState) -> str:
    lab = state.labelling
    if lab.truth is None or lab.truth_path is None:
        return "<small>no label file to compare with (Labelling folder)</small>"
    if lab.agreement_error:
        return f"<small>⚠ {lab.agreement_error}</small>"
    if lab.agreement is None:
        return "<small>agreement: computing …</small>"
    if lab.hides_choices:
        return "<small>planner vs labels: hidden while blind labelling</small>"
    here, compared_here, agree, compared = lab.agreement
    case = shown_case(state)
    name = "–" if case is None else (f"{case.name} frame {case.frame}" if case.is_sequence else case.name)
    frames = " and sequence frames" if lab.truth.sequence_labels else ""
    return (
        f"<small>planner vs `{lab.truth_path.name}` (current w, m0):  \n{name}: {pct(here, compared_here)}"
        f"  \ndataset scenes loaded{frames}: {pct(agree, compared)}</small>"
    )


class WeightsPanel:
    def __init__(
        self, gui: viser.GuiApi, binder: Binder, store: Store, planning: PlanningController, fitting: FittingController
    ):
        self.binder, self.store, self.fitting = binder, store, fitting
        inputs = store.snapshot().inputs
        self.sliders: dict[str, viser.GuiSliderHandle] = {}
        self.alphas: list[viser.GuiSliderHandle] = []
        with gui.add_folder("Weights", expand_by_default=True):
            for name, value in zip(WEIGHT_NAMES, inputs.weights_raw, strict=False):
                slider = gui.add_slider(
                    WEIGHT_LABELS[name], min=0.0, max=1.0, step=WEIGHT_STEP, initial_value=float(value)
                )
                self.sliders[name] = binder.on_update(
                    slider,
                    lambda e, name=name, slider=slider: planning.set_weight(
                        name, float(slider.value), bool(self.keep_sum.value)
                    ),
                    f"Weight {WEIGHT_LABELS[name]}",
                )
            self.keep_sum = binder.on_update(
                gui.add_checkbox("keep Σw = 1", True, hint="moving one weight rescales the other three"),
                lambda e: set_prop(self.used, "content", used_text(store.snapshot(), bool(self.keep_sum.value))),
                "keep Σw = 1",
            )
            self.normalise = binder.on_click(
                gui.add_button("normalise to 1"), lambda e: planning.normalise_weights(), "Normalise"
            )
            self.used = gui.add_markdown("")
            for k, label in enumerate(ALPHA_LABELS):
                slider = gui.add_slider(
                    label,
                    min=0.1,
                    max=3.0,
                    step=0.05,
                    initial_value=float(inputs.alphas[k]),
                    hint="the prescribed score P̃ of the training (eq. 13)",
                )
                self.alphas.append(
                    binder.on_update(slider, lambda e: planning.set_alphas([a.value for a in self.alphas]), label)
                )
            self.m0 = binder.on_update(
                gui.add_slider(
                    "m0",
                    min=1,
                    max=30,
                    step=1,
                    initial_value=inputs.m0,
                    hint="a view is occluded when m_i ≥ m0 voxels (eq. 7)",
                ),
                lambda e: planning.set_m0(int(self.m0.value)),
                "m0",
            )
            self.agreement = gui.add_markdown("")
            self.reading = binder.on_update(
                gui.add_dropdown(
                    "fit reading",
                    tuple(r.name for r in READINGS),
                    initial_value=store.snapshot().fit.reading.name,
                    hint="how 'fit w from α' reads eqs. 13-14: FIT/THETA, fit affine (s·P_total + b), scale "
                    "(s·P_total) or none (as printed); θ of the current view (θ_t, as printed) or of the next one",
                ),
                lambda e: fitting.set_reading(self.reading.value),
                "Fit reading",
            )
            self.reading_text = gui.add_markdown("")
            self.fit = binder.on_click(
                gui.add_button(
                    "fit w from α",
                    hint="planner.learning.weight_training.fit_weights (eq. 14) on the "
                    "dataset's scenes; the result is a preview until applied",
                ),
                lambda e: fitting.fit(),
                "Fit",
            )
            self.progress = ProgressBar(gui, "weights")
            self.fit_result = gui.add_markdown("")
            self.fit_apply = binder.on_click(
                gui.add_button_group("fitted w", ("apply", "discard"), visible=False),
                lambda e: fitting.apply_fit() if self.fit_apply.value == "apply" else fitting.discard_fit(),
                "Fit",
            )
            self.reset = binder.on_click(
                gui.add_button("reset to paper values"), lambda e: planning.reset_to_paper(), "Reset"
            )
            with gui.add_folder("presets", expand_by_default=False):
                self.preset_name = gui.add_text("preset name", "", hint="1-64 of A-Z a-z 0-9 _ -")
                self.preset_save = binder.on_click(
                    gui.add_button("save w, α, m0 as preset"), lambda e: self._save_preset(), "Preset"
                )
                self.preset_load = binder.on_update(
                    gui.add_dropdown("load preset", (NO_PRESET, *fitting.preset_names()), initial_value=NO_PRESET),
                    lambda e: self.preset_load.value != NO_PRESET and fitting.load_preset(self.preset_load.value),
                    "Preset",
                )
        store.subscribe(("inputs", "fit", "status", "labelling", "shown"), self.render)

    def _save_preset(self) -> None:
        self.fitting.save_preset(self.preset_name.value)
        with self.binder.quiet():
            self.preset_load.options = (NO_PRESET, *self.fitting.preset_names())

    def render(self, state: AppState, changed: frozenset[str]) -> None:
        inputs = state.inputs
        with self.binder.quiet():
            for name, value in zip(WEIGHT_NAMES, inputs.weights_raw, strict=False):
                set_prop(self.sliders[name], "value", float(np.clip(round(float(value), 3), 0.0, 1.0)))
            for handle, value in zip(self.alphas, inputs.alphas, strict=False):
                set_prop(handle, "value", float(value))
            set_prop(self.m0, "value", int(inputs.m0))
        set_prop(self.used, "content", used_text(state, bool(self.keep_sum.value)))
        set_prop(self.agreement, "content", agreement_text(state))
        self.progress.render(state)
        fit = state.fit
        with self.binder.quiet():
            set_prop(self.reading, "value", fit.reading.name)
        set_prop(self.reading_text, "content", f"<small>{reading_text(fit.reading)}</small>")
        text = fit.text
        if fit.result is not None:
            text += " — applied" if fit.applied else " — a preview: apply to plan with it"
        set_prop(self.fit_result, "content", f"<small>{text}</small>" if text else "")
        set_prop(self.fit_apply, "visible", fit.result is not None and not fit.applied)
        set_prop(self.fit, "disabled", fit.running)
