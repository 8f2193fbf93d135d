""" "Fit w from α" (`planner.learning.weight_training.fit_weights`, eq. 14) as a preview with an explicit apply,
and named weight presets saved to the dataset's ``presets/weights.json``."""

from __future__ import annotations

import json
import re
import sys
from dataclasses import replace
from pathlib import Path

from dnbv_viz.controllers.context import Context
from dnbv_viz.controllers.planning import PlanningController
from dnbv_viz.sources import DEFAULT_DATASET_DIR, EXPORT_NAME, describe_error, fit_weights, write_atomic
from planner.base.errors import InputError
from planner.learning.weight_training import DEFAULT_READING, Reading, paper_ordering, weight_distance

PRESETS_SCHEMA = "dnbv-weight-presets/1"
READINGS = Reading.all()  # the choices of "fit w from α", the default (affine/current) first


def subscripts_html(text: str) -> str:
    """The planner's ``x_{...}`` subscripts (θ_{t+1}) as HTML subscripts (θ<sub>t+1</sub>), which
    the GUI's markdown renders; a one-letter ``x_t`` is kept, as the app writes s_t, m_i, w_dist."""
    return re.sub(r"_\{([^{}]*)\}", r"<sub>\1</sub>", text)


def reading_text(reading: Reading) -> str:
    """What the Weights folder says about the reading the fit uses (markdown with HTML)."""
    default = " — the default: the one reading that reproduces the paper" if reading == DEFAULT_READING else ""
    return subscripts_html(f"fit w from α compares P̃ with {reading.text}{default}")


def presets_path(dataset_dir: Path | None) -> Path:
    return (Path(dataset_dir) if dataset_dir is not None else DEFAULT_DATASET_DIR) / "presets" / "weights.json"


def read_presets(path: Path) -> dict[str, dict]:
    """name → {"weights": [nocc, vis, dist, jt], "alphas": [3], "m0": int}; {} if no file.
    InputError naming the file for anything else than that shape."""
    if not path.exists():
        return {}
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as error:
        raise InputError(f"{path}: not a presets file ({type(error).__name__})") from None
    if not isinstance(document, dict) or document.get("schema") != PRESETS_SCHEMA:
        raise InputError(f"{path}: expected a JSON object with schema {PRESETS_SCHEMA!r}")
    presets = document.get("presets")
    if not isinstance(presets, dict):
        raise InputError(f"{path}: field 'presets': expected an object of name → preset")
    for name, preset in presets.items():
        ok = (
            isinstance(preset, dict)
            and _numbers(preset.get("weights"), 4)
            and _numbers(preset.get("alphas"), 3)
            and isinstance(preset.get("m0"), int)
            and not isinstance(preset["m0"], bool)
            and 1 <= preset["m0"] <= 10_000
        )
        if not ok:
            raise InputError(
                f"{path}: preset {name!r}: expected weights (4 finite numbers ≥ 0), alphas (3 finite "
                f"numbers ≥ 0), m0 (integer 1..10000)"
            )
    return presets


def _numbers(values, n: int) -> bool:
    """A list of n finite numbers ≥ 0 (what `PlanningController.set_weights` / `set_alphas` take)."""
    return (
        isinstance(values, list)
        and len(values) == n
        and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= sys.float_info.max for v in values
        )
    )  # NaN, ±inf and integers too large for a float fail the comparison


class FittingController:
    def __init__(self, ctx: Context, planning: PlanningController):
        self.ctx = ctx
        self.store = ctx.store
        self.planning = planning
        self._worker = ctx.worker("fit")

    def fit(self) -> None:
        """Fit w on the dataset's static scenes (the demo scene alone when there is no dataset)
        at the current α and m0, in the background; the result waits for `apply_fit`."""
        state = self.store.snapshot()
        if state.fit.running:
            return
        alphas, m0, reading = state.inputs.alphas, state.inputs.m0, state.fit.reading
        self.store.edit("fit", running=True, result=None, text="", applied=False)
        self._worker.submit(lambda: self._fit(alphas, m0, reading))

    def set_reading(self, reading: Reading | str) -> None:
        """The reading of eqs. 13-14 the next fit uses (a Reading or its name, "affine/current");
        a preview fitted under another reading stays, and says which it was."""
        reading = reading if isinstance(reading, Reading) else Reading.parse(reading)
        self.store.edit("fit", reading=reading)

    def _fit(self, alphas, m0: int, reading: Reading = DEFAULT_READING) -> None:
        library, progress = self.ctx.library, self.ctx.progress("weights")
        names = library.catalog.case_names()
        frames = []
        try:
            for k, name in enumerate(names):
                progress(f"scene {name} ({k + 1} of {len(names)})", 0.5 * k / len(names))
                try:
                    frames.append(library.static(name).frame)
                except Exception as error:
                    self.ctx.notify(f"Fit: scene {name} skipped", describe_error(error), "warning")
            if not frames:
                raise InputError("no scene could be loaded")
            progress(f"fitting w (exact, {reading.name})", 0.5)
            result = fit_weights(
                frames, alphas, m0, progress=lambda message, f: progress(message, 0.5 + 0.5 * f), reading=reading
            )
        except Exception as error:
            self.store.edit("fit", running=False, text=f"⚠ fit failed: {describe_error(error)}")
            self.ctx.notify("Fit w from α failed", describe_error(error), "error")
            return
        finally:
            self.ctx.set_progress("weights", "", None)
        w = result.weights
        text = (
            f"fitted on {len(frames)} scene(s), {result.n_pairs} pairs, α = {', '.join(f'{a:g}' for a in alphas)}, "
            f"m0 = {m0}, reading {reading.name}: w = [{w.nocc:.3f}, {w.vis:.3f}, {w.dist:.3f}, {w.jt:.3f}], "
            f"residual {result.residual:.4g}; distance to the paper's w {weight_distance(w):.3f}, the paper's "
            f"ordering (w_dist > w_vis > w_nocc, w_jt) {'yes' if paper_ordering(w) else 'no'}"
        )
        self.store.edit("fit", running=False, result=result, text=text, applied=False)
        self.ctx.notify(
            "Fit w from α",
            f"w = [{w.nocc:.3f}, {w.vis:.3f}, {w.dist:.3f}, {w.jt:.3f}]: press apply to use it",
            "success",
        )

    def apply_fit(self) -> bool:
        """Put the fitted weights on the sliders (and plan with them)."""
        with self.store as state:
            result = state.fit.result
            if result is None:
                self.ctx.notify("Apply fit", "no fit to apply: press 'fit w from α' first", "warning")
                return False
            self.planning.set_weights(result.weights.as_array())
            self.store.edit("fit", applied=True)
            return True

    def discard_fit(self) -> None:
        self.store.edit("fit", result=None, text="", applied=False)

    # ------------------------------------------------------------------ presets
    @property
    def presets_file(self) -> Path:
        return presets_path(self.ctx.library.dataset_dir)

    def preset_names(self) -> list[str]:
        try:
            return sorted(read_presets(self.presets_file))
        except InputError:
            return []

    def save_preset(self, name: str) -> Path:
        """Save the current w, α and m0 as ``name`` (1-64 of A-Z a-z 0-9 _ -); the file is
        rewritten atomically, and a corrupt file is reported and kept, never overwritten."""
        name = name.strip() if isinstance(name, str) else name
        if not isinstance(name, str) or not EXPORT_NAME.fullmatch(name):
            raise InputError(f"preset name {name!r}: expected 1-64 characters from A-Z a-z 0-9 _ -")
        inputs = self.store.snapshot().inputs
        presets = read_presets(self.presets_file)
        presets[name] = {
            "weights": [round(float(v), 6) for v in inputs.weights_raw],
            "alphas": [float(a) for a in inputs.alphas],
            "m0": int(inputs.m0),
        }
        document = {"schema": PRESETS_SCHEMA, "presets": dict(sorted(presets.items()))}
        write_atomic(self.presets_file, (json.dumps(document, indent=1) + "\n").encode("utf-8"))
        self.ctx.notify("Preset saved", f"{name} in {self.presets_file}", "success")
        return self.presets_file

    def load_preset(self, name: str) -> None:
        presets = read_presets(self.presets_file)
        if name not in presets:
            raise InputError(
                f"no preset {name!r} in {self.presets_file} (known: {', '.join(sorted(presets)) or 'none'})"
            )
        preset = presets[name]
        with self.store as state:
            self.store.update(inputs=replace(state.inputs, alphas=tuple(float(a) for a in preset["alphas"])))
            self.planning.set_m0(int(preset["m0"]))
            self.planning.set_weights(preset["weights"])
