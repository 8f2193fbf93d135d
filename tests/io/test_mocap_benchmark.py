"""The mocap benchmark: the split by participant never leaks, the fast path reads what the live
planner reads on the full images, and a cache is built once. Uses the shared motion-capture
folder; skips without it."""

from pathlib import Path

import numpy as np
import pytest

from planner.base.errors import InputError
from planner.io import mocap_benchmark as mb
from planner.io.mocap import DEFAULT_MOCAP_DIR, find_mocap
from planner.io.synth.recorded_people import frame_primitives, person_capsules

needs_mocap = pytest.mark.skipif(not DEFAULT_MOCAP_DIR.is_dir(), reason="the shared mocap folder is not here")


def test_the_split_lists_are_disjoint_and_every_sequence_has_its_splits_people_only():
    assert not set(mb.TUNING) & set(mb.HELD_OUT)
    assert {s.split for s in mb.SEQUENCES} == {"tuning", "held-out"}
    assert len(mb.SEQUENCES) >= 12 and mb.DURATION_S >= 30


@needs_mocap
def test_no_held_out_participant_in_any_tuning_sequence_and_the_reverse():
    folder = find_mocap()
    assert mb.usable_sequences(folder) == list(mb.SEQUENCES)  # the shared folder has every trial
    for sequence in mb.SEQUENCES:
        people = set(mb.participants_of(sequence, folder))
        assert people, sequence.name
        mine, other = (mb.TUNING, mb.HELD_OUT) if sequence.split == "tuning" else (mb.HELD_OUT, mb.TUNING)
        assert people <= set(mine) and not people & set(other), sequence.name
    mb.check_split(mb.SEQUENCES, folder)
    leaking = mb.MocapSequence("leak", "tuning", (mb.Actor("ue_adl", who="ADL004", station="south"),))
    with pytest.raises(InputError, match="leak.*ADL004"):
        mb.check_split([leaking], folder)


@needs_mocap
def test_the_fast_path_reads_what_the_live_planner_reads_on_full_images():
    """Frames of two people (a handover and a seated person): the read pixels' depths equal the
    whole image's to the bit, and so the counts, the next views and every part of the occupancy."""
    from planner.core.decision import next_view

    folder = find_mocap()
    sequence = next(s for s in mb.SEQUENCES if s.name == "kth-p4-adl004")
    people = mb.place_actors(sequence, folder, 8.0)
    capsules = [person_capsules(p) for p in people]
    fast = mb.renderer()
    cell = fast.planner.cell
    for k in (100, 160, 220):
        people = [frame_primitives(c, k) for c in capsules]
        sparse, full = fast.depths(people, k), fast.depths(people, k, pixels=False)
        for name, mask in fast.pixels.items():
            np.testing.assert_array_equal(sparse[name][mask], full[name][mask])
            assert not sparse[name][~mask].any()
        a, b = fast.occupancy(sparse, k / 30), fast.occupancy(full, k / 30)
        np.testing.assert_array_equal(a.counts, b.counts)
        for part in ("cone", "watch", "beyond"):
            np.testing.assert_array_equal(getattr(a, part), getattr(b, part))
        for start in mb.STARTS:
            assert next_view(cell.frame(a.counts), start - 1).next == next_view(cell.frame(b.counts), start - 1).next
    assert fast.pixels["kinect_1"].mean() < 0.7  # a subset of the image


@needs_mocap
def test_the_exact_capsules_read_as_the_datasets_meshes_of_them_within_a_few_voxels():
    """The people as exact capsules against the datasets' 24-facet meshes of them (the stated
    tolerance): per frame, each view's count within 12 voxels or 20 % of it (measured: up to
    18 %: a standing body near the dome fills a view with hundreds of voxels, the facets move
    its silhouette by about a voxel and their flat normals change the Kinect model's noise
    there), and at most one view's occlusion (m0 = 3) different."""
    folder = find_mocap()
    sequence = next(s for s in mb.SEQUENCES if s.name == "kth-p4-adl004")
    capsules = [person_capsules(p) for p in mb.place_actors(sequence, folder, 8.0)]
    fast = mb.renderer()
    for k in (100, 160, 220):
        people = [frame_primitives(c, k) for c in capsules]
        exact = fast.occupancy(fast.depths(people, k), k / 30).counts
        meshed = fast.occupancy(fast.depths(people, k, meshes=True), k / 30).counts
        assert exact.sum() > 0 and np.all(np.abs(exact - meshed) <= np.maximum(12, 0.2 * np.maximum(exact, meshed)))
        assert ((exact >= 3) != (meshed >= 3)).sum() <= 1


@needs_mocap
def test_a_cache_is_built_once_read_back_exactly_and_rebuilt_when_stale(tmp_path):
    import shutil

    mocap = tmp_path / "mocap" / "lego_assembly"
    mocap.mkdir(parents=True)
    shutil.copy(DEFAULT_MOCAP_DIR / "data" / "lego_assembly" / "Task1_Human1_trial1.txt.gz", mocap)
    (path,) = [p for _, p in mb.ensure_built(tmp_path / "bench", tmp_path / "mocap", 0.5, workers=1)]
    built = path.stat().st_mtime_ns
    frames, occupancy, record = mb.load_sequence_cache(path)
    assert record["participants"] == ["LEGO-Human1"] and record["n_frames"] == 15 and len(frames.frames) == 15
    assert len(occupancy.cone) == len(occupancy.watch) == len(occupancy.beyond) == 15
    # what the live planner gave for frame 3, as cached
    folder = find_mocap(tmp_path / "mocap")
    people = mb.place_actors(next(s for s in mb.SEQUENCES if s.name == "lego1-task1"), folder, 0.5)
    fast = mb.renderer()
    read = fast.occupancy(fast.depths([frame_primitives(person_capsules(people[0]), 3)], 3), 0.1)
    np.testing.assert_array_equal(frames.frames[3].occluders, read.counts)
    for part in ("cone", "watch", "beyond"):
        np.testing.assert_array_equal(getattr(occupancy, part)[3], getattr(read, part))
    mb.ensure_built(tmp_path / "bench", tmp_path / "mocap", 0.5, workers=1)
    assert path.stat().st_mtime_ns == built  # fresh: not rebuilt
    mb.ensure_built(tmp_path / "bench", tmp_path / "mocap", 0.6, workers=1)
    assert path.stat().st_mtime_ns != built  # another duration: another digest


def test_a_folder_without_usable_trials_is_refused_naming_it(tmp_path):
    (tmp_path / "lego_assembly").mkdir()
    with pytest.raises(InputError, match=f"{tmp_path}: no usable trials"):
        mb.ensure_built(tmp_path / "bench", tmp_path)
    with pytest.raises(InputError, match="folder not found"):
        mb.ensure_built(tmp_path / "bench", tmp_path / "missing")


def test_the_caches_id_covers_every_build_module_and_not_the_runs():
    from planner.io.mocap_benchmark import sequence_cache

    package = Path(sequence_cache.__file__).parent
    readers = {"benchmark_runs.py", "cached_sequences.py"}  # the runs, and the caches read back for the app and report
    modules = {p.name for p in package.glob("*.py")} - {"__init__.py", *readers}
    assert set(sequence_cache.BUILD_MODULES) == modules  # a new build module must join the id
    assert not readers & set(sequence_cache.BUILD_MODULES)
