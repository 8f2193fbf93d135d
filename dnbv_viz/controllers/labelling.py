"""Labelling: the supervisor's next view per case — a static scene's start view, or the view
held in a frame of a sequence (`planner.learning.labels.Case`) — saved at once to the labeller's own file
(`planner.learning.labels.add_case_label`: locked, atomic), undo, the file to compare with, and the
agreements — planner vs that file, and this labeller vs that file (Cohen's κ)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import planner.learning.labels as labels
from dnbv_viz.controllers.context import Context
from dnbv_viz.controllers.planning import PlanningController, reachable_views
from dnbv_viz.sources import describe_error, label_files, person_labels_path, read_labels
from dnbv_viz.state import AppState
from planner.base.errors import InputError
from planner.core.decision import next_view
from planner.learning.evaluation import label_agreement
from planner.learning.labels import Case

NO_TRUTH = "(none)"


def shown_case(state: AppState) -> Case | None:
    """The case on screen: the held view of the shown frame of a sequence (its name and frame
    number), else the start view of the shown static scene; None while nothing is shown. The
    identity comes from what is shown, never from the frame's scene: a sequence's frames share
    their cell, and a frame planned live carries no scene of its own."""
    shown = state.shown
    if shown.frame is None or shown.view is None:
        return None
    if shown.sequence is not None:
        return Case(str(shown.sequence.name), shown.view + 1, int(shown.frame_index))
    return Case(shown.frame.scene.name, shown.view + 1)


def label_progress(state: AppState, loaded: dict) -> tuple[int, int, int, int, int]:
    """(labelled cases here, cases here, labelled over the loaded static scenes, their reachable
    starts, loaded static scenes) for the labeller's file. Here: the shown scene's reachable
    starts, or — on a sequence frame — its held view (one case).
    loaded: scene name → Prepared of the static scenes loaded so far."""
    file = state.labelling.file
    lookup = file.lookup() if file is not None else {}
    done = total = 0
    case = shown_case(state)
    if case is not None and case.is_sequence:
        total, done = 1, int(file is not None and file.next_of(case) is not None)
    elif case is not None:
        reachable = reachable_views(state.shown.prepared)
        total = len(reachable)
        done = sum((case.name, v + 1) in lookup for v in reachable)
    all_done = all_total = 0
    for name, prepared in loaded.items():
        reachable = reachable_views(prepared)
        all_total += len(reachable)
        all_done += sum((name, v + 1) in lookup for v in reachable)
    return done, total, all_done, all_total, len(loaded)


def truth_next(state: AppState) -> int | None:
    """0-based label of the compared file for the shown case, or None."""
    truth, frame, case = state.labelling.truth, state.shown.frame, shown_case(state)
    if truth is None or frame is None or case is None:
        return None
    value = truth.next_of(case)
    return int(value) - 1 if value is not None and 1 <= value <= frame.dome.n_views else None


def planner_agreement(
    truth, frames: dict, weights, m0: int, here: Case | None, sequence_frames: dict | None = None, counted=None
) -> tuple[int, int, int, int]:
    """(agreeing, compared) here and overall: the planner's next view (eq. 15 at w, m0) against
    each label whose start is reachable. frames: scene name → Frame (the scenes' labels);
    sequence_frames: (sequence, frame) → Frame (the sequence labels of those frames). Here: the
    shown scene's labels, or the shown sequence frame's. Overall: the sequence labels and the
    labels of the scenes ``counted`` (None: every scene; the app counts the dataset's,
    `Library.case_scene_names`, never the built-in demo's)."""
    agree = compared = agree_here = compared_here = 0
    cases = [(label, frames.get(label.scene)) for label in truth.labels]
    cases += [(label, (sequence_frames or {}).get((label.sequence, label.frame))) for label in truth.sequence_labels]
    for label, frame in cases:
        if (
            frame is None
            or not 1 <= label.start <= frame.dome.n_views
            or not frame.kinematics.reachable[label.start - 1]
        ):
            continue
        case = label.case
        is_here = here is not None and (
            case == here if here.is_sequence else case.name == here.name and not case.is_sequence
        )
        overall = counted is None or case.is_sequence or case.name in counted
        if not (overall or is_here):
            continue
        ours = next_view(frame, label.start - 1, weights, m0).next + 1
        if overall:
            compared += 1
            agree += ours == label.next
        if is_here:
            compared_here += 1
            agree_here += ours == label.next
    return agree_here, compared_here, agree, compared


class LabellingController:
    def __init__(self, ctx: Context, planning: PlanningController):
        self.ctx = ctx
        self.store = ctx.store
        self.planning = planning
        self.dataset_dir = ctx.library.dataset_dir
        self._agreement = ctx.worker("agreement", settle_s=0.05)
        self.store.subscribe(("inputs", "shown", "labelling"), self._maybe_agree)
        self._agreement_key: tuple | None = None
        files = label_files(self.dataset_dir)
        self.store.edit("labelling", files=tuple(p.name for p in files))
        if files:
            self._set_truth_path(files[0])
        self._unsubscribe = ctx.library.on_label_files_changed(self.refresh_files)

    def refresh_files(self) -> None:
        """Re-read which label files the labels folder holds (another session created one)."""
        names = tuple(p.name for p in label_files(self.dataset_dir))
        if names != self.store.snapshot().labelling.files:
            self.store.edit("labelling", files=names)

    def stop(self) -> None:
        self._unsubscribe()

    # ------------------------------------------------------------------ the labeller
    def set_labeller(self, name: str) -> bool:
        """Use ``name``'s own file (planner.learning.labels.person_labels_path checks the name; the file
        must lie in the dataset's labels folder). The compared file stays as chosen."""
        name = name.strip()
        if not name:
            self.store.edit("labelling", labeller="", path=None, file=None, error=None)
            return False
        try:
            path = person_labels_path(name, self.dataset_dir)
        except InputError as error:
            self.store.edit("labelling", labeller="", path=None, file=None, error=str(error))
            self.ctx.notify("Labeller name", str(error), "error")
            return False
        file, error = self._read_own(path)
        self.store.edit("labelling", labeller=name, path=path, file=file, error=error)
        return True

    def _read_own(self, path: Path):
        try:
            return read_labels(path), None
        except InputError as error:
            text = f"{error} — the file is kept unchanged; labelling to it is disabled until it is fixed"
            self.ctx.notify("Corrupt label file", text, "error")
            return None, text

    def set_enabled(self, enabled: bool) -> None:
        if enabled and self.store.snapshot().labelling.path is None:
            self.ctx.notify("Labelling", "type your labeller name first (A-Z a-z 0-9 _ -)", "warning")
        self.store.edit("labelling", enabled=bool(enabled))

    def set_blind(self, blind: bool) -> None:
        self.store.edit("labelling", blind=bool(blind))

    def set_show_disagreements(self, show: bool) -> None:
        self.store.edit("labelling", show_disagreements=bool(show))

    # ------------------------------------------------------------------ labels
    def click(self, view0: int) -> bool:
        """Record ``view0`` as the labeller's next view for the shown case (a scene's start, or a
        sequence frame's held view), then, in a scene, go to the next unlabelled start."""
        with self.store as state:
            lab = state.labelling
            if lab.path is None or lab.error:
                self.ctx.notify("Labelling", lab.error or "type your labeller name first", "warning")
                return False
            case = shown_case(state)
            if case is None:
                return False
            next1 = int(view0) + 1
            previous = lab.file.next_of(case) if lab.file is not None else None
            created = not lab.path.exists()
            try:
                file = labels.add_case_label(lab.path, case, next1, lab.labeller)
            except InputError as error:
                self.store.edit("labelling", error=f"{error} — the file is kept unchanged")
                self.ctx.notify("Label not saved", str(error), "error")
                return False
            self._saved(lab.path, file, lab.undo + ((lab.path, case, previous),))
            self.ctx.notify("Label saved", f"{case.describe()} → next {next1}", "success")
            if created:
                self.ctx.library.label_files_changed()
            self._advance_to_unlabelled()
            return True

    def _saved(self, path: Path, file, undo) -> None:
        with self.store as state:
            lab = state.labelling
            changes = {"undo": undo}
            if path == lab.path:
                changes["file"] = file
            if path == lab.truth_path:
                changes["truth"] = file
            self.store.edit("labelling", **changes)

    def undo(self) -> bool:
        with self.store as state:
            lab = state.labelling
            if not lab.undo:
                self.ctx.notify("Undo", "nothing to undo", "warning")
                return False
            path, case, previous = lab.undo[-1]
            try:
                if previous is None:
                    file = labels.remove_case_label(path, case)
                else:
                    file = labels.add_case_label(path, case, previous, lab.labeller)
            except InputError as error:
                self.ctx.notify("Undo failed", str(error), "error")
                return False
            self._saved(path, file, lab.undo[:-1])
            shown = shown_case(state)
            if shown is not None and not case.is_sequence and not shown.is_sequence and shown.name == case.name:
                self.planning.set_start(case.start - 1)
            self.ctx.notify("Undone", case.describe() + (f" back to {previous}" if previous else " unlabelled"))
            return True

    def _advance_to_unlabelled(self) -> None:
        """The next reachable start of this scene without a label (after the current one,
        wrapping); when the scene is done, the first unlabelled start of the next static scene."""
        state = self.store.snapshot()
        lookup = state.labelling.file.lookup() if state.labelling.file is not None else {}
        frame = state.shown.frame
        if frame is None or state.shown.sequence is not None:
            return  # a sequence frame is labelled at the view tracking holds there
        name = frame.scene.name
        reachable = reachable_views(state.shown.prepared)
        if reachable:
            i = reachable.index(state.inputs.start) if state.inputs.start in reachable else -1
            for v in reachable[i + 1 :] + reachable[: i + 1]:
                if (name, v + 1) not in lookup:
                    self.planning.set_start(v)
                    return
        statics = self.ctx.library.catalog.static_names()
        here = statics.index(state.inputs.scene) if state.inputs.scene in statics else -1
        errors = self.ctx.library.errors()
        for other in statics[here + 1 :] + statics[:here]:
            if other in errors or not self.planning.select_scene(other):
                continue
            now = self.store.snapshot()
            shown_name = now.shown.frame.scene.name if now.shown.frame is not None else other
            for v in reachable_views(now.shown.prepared):
                if (shown_name, v + 1) not in lookup:
                    self.planning.set_start(v)
                    self.ctx.notify("Labelling", f"{name} is done; on to {other}")
                    return
        self.ctx.notify("Labelling", "every start of every scene is labelled", "success")

    # ------------------------------------------------------------------ the file compared with
    def truth_options(self) -> tuple[str, ...]:
        state = self.store.snapshot()
        names = list(state.labelling.files)
        for path in (state.labelling.path, state.labelling.truth_path):
            if path is not None and path.name not in names:
                names.append(path.name)
        return (*names, NO_TRUTH)

    def set_truth(self, file_name: str) -> None:
        if file_name in ("", NO_TRUTH):
            self.store.edit("labelling", truth_path=None, truth=None, truth_error=None)
            return
        state = self.store.snapshot()
        candidates = {p.name: p for p in label_files(self.dataset_dir)}
        if state.labelling.path is not None:
            candidates[state.labelling.path.name] = state.labelling.path
        if file_name not in candidates:
            raise InputError(f"compare with: no label file {file_name!r} (known: {', '.join(candidates) or 'none'})")
        self._set_truth_path(candidates[file_name])

    def _set_truth_path(self, path: Path) -> None:
        try:
            truth, error = read_labels(path), None
        except InputError as problem:
            truth, error = None, f"{problem} (kept unchanged)"
            self.ctx.notify("Corrupt label file", error, "error")
        self.store.edit("labelling", truth_path=path, truth=truth, truth_error=error)

    # ------------------------------------------------------------------ agreement
    def _maybe_agree(self, state: AppState, changed: frozenset[str]) -> None:
        lab = state.labelling
        key = (
            state.inputs.weights_raw,
            state.inputs.m0,
            state.inputs.scene,
            # a sequence frame's own labels are compared only when the file has sequence labels
            state.shown.frame_index
            if state.shown.sequence is not None and getattr(lab.truth, "sequence_labels", ())
            else None,
            id(lab.truth),
            id(lab.file),
            len(self.ctx.library.scenes.values()),
        )
        if key != self._agreement_key:
            self._agreement_key = key
            self._agreement.submit(self._agree)

    def _sequence_frames(self, state: AppState, truth) -> dict:
        """(sequence, frame) → Frame for the compared file's labels on the shown sequence: the
        frames planned so far (the library's light frames) and the one on screen."""
        shown = state.shown
        if shown.sequence is None or shown.frame is None or not truth.sequence_labels:
            return {}
        name = str(shown.sequence.name)
        entry = state.inputs.scene or name  # the library keys a sequence's frames by its catalogue entry
        library = self.ctx.library
        out = {(name, int(shown.frame_index)): shown.frame}
        for label in truth.sequence_labels:
            key = (label.sequence, label.frame)
            if label.sequence == name and key not in out and library.has_light_frame(entry, label.frame):
                out[key] = library.light_frame(entry, shown.sequence, label.frame).frame
        return out

    def _agree(self) -> None:
        state = self.store.snapshot()
        lab, weights = state.labelling, state.inputs.weights()
        agreement, error, between = None, None, None
        counted = self.ctx.library.case_scene_names()  # over all scenes: the dataset's cases, not the demo's
        if lab.truth is not None and weights is not None:
            frames = {name: p.frame for name, p in self.ctx.library.loaded_static().items()}
            here = shown_case(state)
            sequence_frames = self._sequence_frames(state, lab.truth)
            if here is not None and not here.is_sequence and state.shown.frame is not None:
                frames[here.name] = state.shown.frame
            try:
                agreement = planner_agreement(
                    lab.truth, frames, weights, state.inputs.m0, here, sequence_frames, counted
                )
            except Exception as problem:
                error = f"agreement not computed: {describe_error(problem)}"
        if lab.truth is not None and lab.file is not None and lab.truth_path != lab.path:
            between = label_agreement(lab.file, lab.truth, counted)
        with self.store as now:
            if (
                now.labelling.truth is lab.truth
                and now.labelling.file is lab.file
                and now.inputs.weights_raw == state.inputs.weights_raw
                and now.inputs.m0 == state.inputs.m0
            ):
                self.store.update(
                    labelling=replace(now.labelling, agreement=agreement, agreement_error=error, between=between)
                )


def disagreement_moves(state: AppState) -> list[tuple[int, int, int]]:
    """(start, own next, compared next), 0-based, of the shown scene's cases where the labeller's
    file and the compared file disagree."""
    between, frame = state.labelling.between, state.shown.frame
    if between is None or frame is None or state.shown.sequence is not None:
        return []  # the compared files' disagreements are over the static scenes' cases
    n = frame.dome.n_views
    return [
        (s - 1, a - 1, b - 1)
        for scene, s, a, b in between.disagreements
        if scene == frame.scene.name and max(s, a, b) <= n and min(s, a, b) >= 1
    ]
