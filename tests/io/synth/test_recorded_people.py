"""People from recordings in the workcell: chaining at rest, station placement (shoulder height
from the recording), capsule sizes from the participant's segment lengths and sheet height, and
no capsule ever inside the table. Uses the shared motion-capture folder; skips without it."""

import numpy as np
import pytest

from planner.io.mocap import (
    DEFAULT_MOCAP_DIR,
    find_mocap,
    load_kth_handover,
    load_mocap_trial,
    read_ue_adl_participants,
)
from planner.io.mocap.joint_tracks import JointTracks
from planner.io.synth import recorded_people as rp
from planner.io.synth.synth_spec import HEAD_RADIUS, TORSO_RADIUS

needs_mocap = pytest.mark.skipif(not DEFAULT_MOCAP_DIR.is_dir(), reason="the shared mocap folder is not here")


def tracks_of(points: dict, rate: float = 30.0, trial: str = "T") -> JointTracks:
    return JointTracks("ue_adl", "P", trial, rate, "test", points)


def still(position, frames: int) -> np.ndarray:
    return np.repeat(np.asarray(position, dtype=float)[None, :], frames, axis=0)


def test_chained_trials_play_whole_from_their_own_start_joined_by_holding_the_rest():
    """Trial A moves the wrist 10 cm and back (ends 1 cm from its start); B starts 2 cm away; C
    ends 30 cm away (a reach ending on its target): A → hold → B → hold → … C only last."""
    n = 30
    out_and_back = np.concatenate([np.linspace(0, 0.1, n // 2), np.linspace(0.1, 0.01, n - n // 2)])
    base = {"R_shoulder": still([0, -0.2, 0.35], n), "R_elbow": still([0, 0, 0.1], n)}
    a = tracks_of({**base, "R_wrist": np.stack([out_and_back, np.zeros(n), np.zeros(n)], 1)}, trial="A")
    b = tracks_of({**base, "R_wrist": still([0.03, 0, 0], n)}, trial="B")
    c = tracks_of({**base, "R_wrist": np.stack([np.linspace(0.03, 0.33, n), np.zeros(n), np.zeros(n)], 1)}, trial="C")
    chain = rp.chain_trials([a, b, c], duration_s=5.0, hold_s=0.5)
    assert chain.n_frames == 150
    names = [p[0] for p in chain.parts]
    assert names[:3] == ["A", "hold", "B"] and "C" in names
    assert names.index("C") == len(names) - 1 or names[names.index("C") + 1 :] == ["hold"]
    for name, start, frames in chain.parts:  # each trial's frames are its own, unedited
        wrist = chain.joints["R_wrist"][start : start + frames]
        if name == "hold":
            assert frames == 15 or start + frames == chain.n_frames
            assert np.all(wrist == chain.joints["R_wrist"][start - 1])  # the last frame held
        else:
            source = {"A": a, "B": b, "C": c}[name].joint("R_wrist")[:frames]
            assert np.array_equal(wrist, source)
    assert all(jump < rp.JOIN_MAX_JUMP_M for jump in chain.jumps_m)


def test_a_chain_with_no_join_within_3_cm_holds_its_last_frame_to_the_end():
    n = 30
    base = {"R_shoulder": still([0, -0.2, 0.35], n), "R_elbow": still([0, 0, 0.1], n)}
    reach = tracks_of({**base, "R_wrist": np.stack([np.linspace(0, 0.3, n), np.zeros(n), np.zeros(n)], 1)})
    chain = rp.chain_trials([reach], duration_s=3.0)
    assert [p[0] for p in chain.parts] == ["T", "hold"] and chain.jumps_m == ()
    assert np.all(chain.joints["R_wrist"][n:] == chain.joints["R_wrist"][n - 1])


def test_segment_box_distance_is_exact_for_known_segments():
    lo, hi = np.zeros(3), np.ones(3)
    starts = np.array([[2.0, 0.5, 0.5], [0.5, 0.5, 3.0], [-1.0, -1.0, 0.5], [0.5, 0.5, 0.5]])
    ends = np.array([[2.0, 0.5, 4.0], [0.5, 0.5, 2.0], [2.0, -1.0, 0.5], [3.0, 3.0, 3.0]])
    distance = rp.segment_box_distance(starts, ends, lo, hi)
    np.testing.assert_allclose(distance, [1.0, 1.0, 1.0, 0.0], atol=1e-9)


@pytest.fixture(scope="module")
def folder():
    if not DEFAULT_MOCAP_DIR.is_dir():
        pytest.skip("the shared mocap folder is not here")
    return find_mocap()


@pytest.fixture(scope="module")
def seated(folder):
    """ADL004 chained over 12 s at the south station."""
    sheet = read_ue_adl_participants(folder.participant_sheet)
    trials = [load_mocap_trial(t).resampled(rp.RATE_HZ) for t in folder.select("ue_adl", "ADL004")]
    chain = rp.chain_trials(trials, 12.0)
    height = rp.height_of(trials[0], sheet["ADL004"].height_m)
    person = rp.unplaced_person("ADL004", "ue_adl", chain.joints, height, trials[0].sides, chain.parts)
    return trials, chain, rp.place_at_station(person, rp.STATIONS["south"])


@needs_mocap
def test_ue_adl_chains_join_at_rest_within_3_cm(seated):
    trials, chain, _ = seated
    assert chain.n_frames == 360
    assert chain.jumps_m and max(chain.jumps_m) < rp.JOIN_MAX_JUMP_M
    by_name = {t.trial: t for t in trials}
    for name, start, frames in chain.parts:
        if name != "hold":
            np.testing.assert_array_equal(
                chain.joints["R_wrist"][start : start + frames], by_name[name].joint("R_wrist")[:frames]
            )


@needs_mocap
def test_a_seated_person_keeps_the_recordings_shoulder_height_and_faces_the_station(seated):
    trials, chain, person = seated
    mid = 0.5 * (person.joints["R_shoulder"] + person.joints["L_shoulder"])
    recorded = 0.5 * (chain.joints["R_shoulder"] + chain.joints["L_shoulder"])
    # the shoulders stay where the recording has them above its table top (plus the lift), never 0.45 m
    np.testing.assert_allclose(mid[:, 2], recorded[:, 2] + person.lift_m, atol=1e-12)
    assert 0.30 < np.median(mid[:, 2]) < 0.40 and 0.0 <= person.lift_m < 0.03
    # rigid: every distance between joints is the recording's
    for a, b in (("R_shoulder", "R_wrist"), ("L_elbow", "R_fingertip")):
        np.testing.assert_allclose(
            np.linalg.norm(person.joints[a] - person.joints[b], axis=1),
            np.linalg.norm(chain.joints[a] - chain.joints[b], axis=1),
            atol=1e-12,
        )
    # at the south station: behind the table's edge, facing +y, across the station's x
    assert np.median(mid[:, 0]) == pytest.approx(rp.STATIONS["south"].edge[0], abs=1e-9)
    assert np.all(mid[:, 1] < rp.TABLE_MIN[1])
    across = np.median(person.joints["R_shoulder"] - person.joints["L_shoulder"], axis=0)
    assert across[0] > 0.3  # facing +y, the person's right is +x


@needs_mocap
def test_capsules_are_sized_from_the_participants_own_segments_and_height(seated):
    _, chain, person = seated
    starts, ends, radii, names = rp.person_capsules(person)
    lengths = np.linalg.norm(ends - starts, axis=2)
    for side in ("R", "L"):
        for segment in ("upper_arm", "forearm"):
            column = names.index(f"{side}_{segment}")
            assert np.median(lengths[:, column]) == pytest.approx(
                person.segment_lengths[f"{side}_{segment}"], abs=1e-12
            )
            assert radii[column] == rp.ARM_RADII[segment]
    assert person.height_from == "participant sheet" and person.height_m == pytest.approx(1.524)
    scale = 1.524 / rp.REFERENCE_HEIGHT_M
    assert radii[names.index("head")] == pytest.approx(HEAD_RADIUS * scale)
    assert radii[names.index("torso")] == pytest.approx(TORSO_RADIUS * scale)
    # the seat: a trunk length (a share of the height) below the median shoulders
    torso_bottom = ends[:, names.index("torso")]
    mid = 0.5 * (person.joints["R_shoulder"] + person.joints["L_shoulder"])
    assert np.median(mid[:, 2]) - torso_bottom[0, 2] == pytest.approx(rp.TRUNK_FRACTION * 1.524)


@needs_mocap
def test_no_placed_person_ever_penetrates_the_table(folder, seated):
    """Every capsule of every frame: its lowest point over the table is at or above the table
    top (the segment's distance to the table box is at least its radius)."""
    people = [seated[2]]
    handover = load_kth_handover(folder.root / "kth_handovers" / "P4_S3_handover_10").resampled(rp.RATE_HZ)
    pair = [
        rp.unplaced_person(t.participant, t.source, rp.person_frame(t), rp.height_of(t), t.sides)
        for t in (handover.giver, handover.taker)
    ]
    people += rp.place_handover(*pair)
    lego = load_mocap_trial(folder.select("lego_assembly", "LEGO-Human2")[0], 30.0).resampled(rp.RATE_HZ)
    unplaced = rp.unplaced_person(lego.participant, lego.source, rp.person_frame(lego), rp.height_of(lego), lego.sides)
    people.append(rp.place_at_station(unplaced, rp.STATIONS["east"]))
    for person in people:
        starts, ends, radii, names = rp.person_capsules(person)
        assert rp.table_clearance((starts, ends, radii, names)).min() >= -1e-9, person.participant
        # where a capsule's axis is over the table top, its lowest point is above it
        over = np.all((starts[..., :2] >= rp.TABLE_MIN[:2]) & (starts[..., :2] <= rp.TABLE_MAX[:2]), axis=-1)
        lowest = starts[..., 2] - radii
        assert np.all(lowest[over] >= rp.TABLE_MAX[2] - 1e-9), person.participant
    # the handover is one rigid placement: the two people keep their recorded distance
    giver, taker = people[1], people[2]
    recorded = np.linalg.norm(handover.giver.joint("hip") - handover.taker.joint("hip"), axis=1)
    np.testing.assert_allclose(np.linalg.norm(giver.joints["hip"] - taker.joints["hip"], axis=1), recorded, atol=1e-12)
    assert giver.lift_m == taker.lift_m
    # standing: the floor is the workcell's, lifted only as far as the table needs
    assert np.median(giver.joints["hip"][:, 2]) == pytest.approx(
        np.median(handover.giver.joint("hip")[:, 2]) - 0.75 + giver.lift_m
    )


@needs_mocap
def test_the_cells_target_is_where_a_seated_persons_hands_work(seated):
    """The recorded-people cell's target lies in the seated person's work: the hands come within
    0.25 m of it (horizontally), and over the 12 s a hand rises into the cone of the views
    (≥ 45° above the table, seen from the target), where a hand can occlude one. Station,
    target and table agree: the target on the table top, the station's edge on the table's."""
    *_, person = seated
    target = np.asarray(rp.MOCAP_TARGET)
    assert rp.TABLE_MIN[0] < target[0] < rp.TABLE_MAX[0] and rp.TABLE_MIN[1] < target[1] < rp.TABLE_MAX[1]
    south = rp.STATIONS["south"]
    assert south.edge[1] == rp.TABLE_MIN[1] and target[1] - south.edge[1] == pytest.approx(rp.WORK_DISTANCE_M)
    hands = np.concatenate([person.joints[f"{side}_hand"] for side in person.sides])
    offset = hands - target
    horizontal = np.linalg.norm(offset[:, :2], axis=1)
    assert horizontal.min() < 0.25
    assert np.any(offset[:, 2] >= horizontal)  # elevation ≥ 45°: inside the views' cone
