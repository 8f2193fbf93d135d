"""The recorded people's benchmark sequences: who is in each, where, and in which split.

**Sequences** (`SEQUENCES`, 30 s each at 30 Hz): UE-ADL table work chained from real trials at
one or two stations (south; south and east), a KTH handover across the table's corner nearest
the target with a seated person across the table, and the LEGO assembly trials, continuous.
**Split by participant** (`TUNING`, `HELD_OUT`): tuning ADL001, ADL003, KTH pairs 1 and 2,
LEGO Human1; held out ADL004, ADL005, KTH pair 4, LEGO Human2. A sequence holds people of one
split only (`check_split`); nothing is fitted here, and what is tuned on this benchmark must
read the tuning split only. `place_actors` places a sequence's people in the cell
(`planner.io.synth.recorded_people`: chaining, placement)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from planner.base.errors import InputError
from planner.io.mocap import load_kth_handover, load_mocap_trial, read_ue_adl_participants
from planner.io.synth import recorded_people as rp
from planner.io.synth.recorded_people import person_frame

RATE_HZ = 30.0
DURATION_S = 30.0
STARTS = (11, 3, 22)  # 1-based, the paper's, as the random benchmark
LEGO_RATE_HZ = 30.0  # the LEGO data state no rate: the D415's usual one (docs/mocap.md)
HANDOVER_LEAD_S = 3.0  # the handover's first frame held this long before it starts

TUNING = ("ADL001", "ADL003", "KTH-P1-giver", "KTH-P1-taker", "KTH-P2-giver", "KTH-P2-taker", "LEGO-Human1")
HELD_OUT = ("ADL004", "ADL005", "KTH-P4-giver", "KTH-P4-taker", "LEGO-Human2")


@dataclass(frozen=True)
class Actor:
    """One recorded part of a sequence: ``kind`` "ue_adl" (``who`` a participant, chained at
    ``station``), "lego" (``who`` the participant, ``trial`` the trial, at ``station``) or
    "handover" (``trial`` the handover's folder; across the corner ``station``, "near" the
    target or "far")."""

    kind: str
    who: str = ""
    trial: str = ""
    station: str = ""


@dataclass(frozen=True)
class MocapSequence:
    """A benchmark sequence: ``name``, ``split`` ("tuning" / "held-out"), its ``actors``."""

    name: str
    split: str
    actors: tuple[Actor, ...]

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "split": self.split,
            "actors": [a.__dict__ for a in self.actors],
        }


def _adl(who, station):
    return Actor("ue_adl", who=who, station=station)


def _lego(who, trial, station):
    return Actor("lego", who=who, trial=trial, station=station)


def _handover(trial, corner="near"):
    return Actor("handover", trial=trial, station=corner)


SEQUENCES: tuple[MocapSequence, ...] = (
    MocapSequence("adl001-south", "tuning", (_adl("ADL001", "south"),)),
    MocapSequence("adl001-adl003", "tuning", (_adl("ADL001", "south"), _adl("ADL003", "east"))),
    MocapSequence("kth-p1-adl003", "tuning", (_handover("P1_S1_handover_2"), _adl("ADL003", "north"))),
    MocapSequence(
        "kth-p2-lego1", "tuning", (_handover("P2_S1_handover_27"), _lego("LEGO-Human1", "Task3-trial1", "north"))
    ),
    MocapSequence("lego1-task1", "tuning", (_lego("LEGO-Human1", "Task1-trial1", "south"),)),
    MocapSequence("lego1-task3", "tuning", (_lego("LEGO-Human1", "Task3-trial1", "east"),)),
    MocapSequence("adl004-south", "held-out", (_adl("ADL004", "south"),)),
    MocapSequence("adl005-east", "held-out", (_adl("ADL005", "east"),)),
    MocapSequence("adl004-adl005", "held-out", (_adl("ADL004", "south"), _adl("ADL005", "east"))),
    MocapSequence("kth-p4-adl004", "held-out", (_handover("P4_S3_handover_10"), _adl("ADL004", "north"))),
    MocapSequence("lego2-task1", "held-out", (_lego("LEGO-Human2", "Task1-trial1", "south"),)),
    MocapSequence("lego2-task5", "held-out", (_lego("LEGO-Human2", "Task5-trial1", "east"),)),
)


def actor_trials(actor: Actor, folder) -> list:
    """The `planner.io.mocap.MocapTrial`s an actor reads from ``folder`` (a `MocapFolder`); []
    where the folder lacks them."""
    if actor.kind == "ue_adl":
        return list(folder.select("ue_adl", actor.who))
    if actor.kind == "lego":
        return [t for t in folder.select("lego_assembly", actor.who) if t.trial == actor.trial]
    return [t for t in folder.select("kth_handovers") if t.trial == actor.trial]


def participants_of(sequence: MocapSequence, folder) -> tuple[str, ...]:
    """The participant ids a sequence shows, each once."""
    return tuple(dict.fromkeys(t.participant for a in sequence.actors for t in actor_trials(a, folder)))


def check_split(sequences: Sequence[MocapSequence], folder) -> None:
    """InputError when a tuning sequence shows a held-out participant or the reverse, or a
    participant of neither list (the split must be decided, never leak)."""
    for sequence in sequences:
        for who in participants_of(sequence, folder):
            mine, other = (TUNING, HELD_OUT) if sequence.split == "tuning" else (HELD_OUT, TUNING)
            if who in other or who not in mine:
                raise InputError(f"mocap benchmark sequence {sequence.name} ({sequence.split}): participant {who}")


def usable_sequences(folder) -> list[MocapSequence]:
    """The sequences whose every actor's trials ``folder`` holds."""
    return [s for s in SEQUENCES if all(actor_trials(a, folder) for a in s.actors)]


def place_actors(sequence: MocapSequence, folder, duration_s: float) -> list:
    """The sequence's `planner.io.synth.recorded_people.PlacedPerson`s over ``duration_s`` at
    `RATE_HZ` (module docstrings: chaining, placement)."""

    people = []
    for actor in sequence.actors:
        trials = actor_trials(actor, folder)
        if actor.kind == "handover":
            handover = load_kth_handover(trials[0].path).resampled(RATE_HZ)
            pair = []
            for tracks in (handover.giver, handover.taker):
                chain = rp.chain_trials([_in_person_frame(tracks)], duration_s, lead_s=HANDOVER_LEAD_S)
                pair.append(
                    rp.unplaced_person(
                        tracks.participant, tracks.source, chain.joints, rp.height_of(tracks), tracks.sides, chain.parts
                    )
                )
            corner = actor.station or "near"
            people += rp.place_handover(pair[0], pair[1], rp.CORNERS[corner], corner)
            continue
        tracks = [load_mocap_trial(t, LEGO_RATE_HZ).resampled(RATE_HZ) for t in trials]
        sheet = read_ue_adl_participants(folder.participant_sheet) if folder.participant_sheet else {}
        height = rp.height_of(tracks[0], sheet[actor.who].height_m if actor.who in sheet else None)
        chain = rp.chain_trials([_in_person_frame(t) for t in tracks], duration_s)
        person = rp.unplaced_person(actor.who, tracks[0].source, chain.joints, height, tracks[0].sides, chain.parts)
        people.append(rp.place_at_station(person, rp.STATIONS[actor.station]))
    return people


def _in_person_frame(tracks):

    return replace(tracks, joints=person_frame(tracks))
