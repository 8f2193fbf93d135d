"""The tracking policies in the app: every policy of `planner.tracking.policies` through the shown
sequence from the input start, the arm moving in real time — the timelines of the Dynamic folder
and the chosen policy's camera path over the dome. The same `planner.tracking.policies.run_policy` as
`dnbv track --policy`; nothing is decided here."""

from __future__ import annotations

from dataclasses import replace
from types import MappingProxyType

import numpy as np

from dnbv_viz.controllers.context import Context
from dnbv_viz.sources import describe_error
from dnbv_viz.state import AppState
from planner.base.errors import InputError
from planner.tracking.arm_stepper import Occupancy
from planner.tracking.policies import POLICIES, PolicySettings, occluding_voxels, run_policy
from planner.tracking.sequence_tracking import SequenceFrames


def policy_settings(sequence, weights, m0: int) -> PolicySettings:
    """The policies' settings at the GUI's w and m0: the sequence's own where it has them (the
    recorded people's, `planner.io.mocap_benchmark.CachedSequence.policy_settings`: as
    `dnbv track --benchmark mocap` runs them), else the defaults."""
    own = getattr(sequence, "policy_settings", None)
    if not callable(own):
        return PolicySettings(weights=weights, m0=m0)
    settings = own(weights=weights, m0=m0)
    assert isinstance(settings, PolicySettings), f"{type(sequence).__name__}.policy_settings"
    return settings


class PoliciesController:
    def __init__(self, ctx: Context):
        self.ctx = ctx
        self.store = ctx.store
        self.library = ctx.library
        self._worker = ctx.worker("policies", settle_s=0.1)
        self._occluders: tuple[int, Occupancy] | None = None  # (generation, the frames' occupied space)
        self._submitted: tuple | None = None
        self.store.subscribe(("inputs", "shown"), self._maybe_run)

    def set_policy(self, policy: str) -> None:
        if policy not in POLICIES:
            raise InputError(f"policy {policy!r}: expected one of {', '.join(POLICIES)}")
        self.store.edit("playback", policy=policy)

    @staticmethod
    def key(state: AppState) -> tuple:
        return (state.generation, state.inputs.start, state.inputs.weights_raw, state.inputs.m0)

    def _maybe_run(self, state: AppState, changed: frozenset[str]) -> None:
        if state.shown.sequence is None or state.inputs.start is None or getattr(state.shown.sequence, "live", False):
            return  # a live cell's timeline is the node's decisions (planner.io.ros.live_view)
        key = self.key(state)
        if key != self._submitted:  # never edit the store from a subscriber: the worker does
            self._submitted = key
            self._worker.submit(lambda: self._run(state, key))

    def _run(self, state: AppState, key: tuple) -> None:
        """Light frames (cached by the library) and occluding voxels (once per shown sequence),
        then every policy from the start; dropped if the inputs changed meanwhile."""
        name, sequence, generation = state.inputs.scene, state.shown.sequence, state.generation
        with self.store as now:
            if self.key(now) != key:
                return
            self.store.edit("playback", policy_key=key, policy_runs=MappingProxyType({}), policy_note="computing …")
        weights, start = state.inputs.weights(), state.inputs.start
        if name is None or sequence is None or weights is None or start is None:
            return
        progress = self.ctx.progress("dynamic")
        try:
            frames = []
            for k in range(sequence.n_frames):
                if self._worker.stopped or self.store.snapshot().generation != generation:
                    return
                frames.append(self.library.light_frame(name, sequence, k).frame)
            if self._occluders is None or self._occluders[0] != generation:
                progress("occluding voxels (the predictor's input, the sweeps' obstacles)", 0.3)
                cached = getattr(sequence, "occupancy", None)  # a cache keeps them (planner.io.mocap_benchmark)
                occupancy = cached if cached is not None else occluding_voxels(sequence, np.arange(sequence.n_frames))
                self._occluders = (generation, occupancy)
            occluders = self._occluders[1]
            seq = SequenceFrames(name, "full", float(sequence.rate_hz), np.arange(len(frames)), tuple(frames), {})
            settings = policy_settings(sequence, weights, state.inputs.m0)
            runs = {}
            for i, policy in enumerate(POLICIES):
                progress(f"policy {policy}", 0.4 + 0.6 * i / len(POLICIES))
                runs[policy] = run_policy(policy, seq, int(start), settings, occluders)
            note = ""
        except (InputError, ValueError) as error:
            runs, note = {}, describe_error(error)
        finally:
            self.ctx.set_progress("dynamic", "", None)
        with self.store as now:
            if self.key(now) == key:
                self.store.update_if_current(
                    generation,
                    playback=replace(now.playback, policy_runs=MappingProxyType(runs), policy_note=note),
                )
