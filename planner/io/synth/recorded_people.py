"""People from motion-capture recordings in the simulated workcell: placed at a station of the
table, their body and arms as capsules, their trials chained into one long recording.

The recording's motion is never edited beyond placing it (one rigid transform per person, or per
handover for its two people), resampling it (`planner.io.mocap.JointTracks.resampled`, 30 Hz) and
joining trials at rest (`chain_trials`). Frames: world = the workcell's (table top z = 0, +z up,
metres; `planner.io.synth.kinect_simulator.TABLE_MIN/MAX`); every array of joints is (T, 3).

**Person frame** (`person_frame`): first each source's joints are put in one frame, x the
person's right, y forward, z up with z = 0 at our table top:

* UE-ADL: the Vicon lab frame as it is (x right, y forward, z up, origin on its table top: its
  table top is ours);
* KTH handovers (standing): Motive's z up with the floor at z = 0 → our floor, ``FLOOR_Z``
  (0.75 m below the table top); x, y as recorded (the handover's two people keep their places);
* LEGO (camera frame, up = −y, tilt unknown): rotated so the shoulder line (the median R − L
  shoulder, fixed in that data) is level and the person's right, up = the camera's −y made
  perpendicular to it (the camera's unknown pitch is left as it is), forward = up × right; then
  raised so the wrists' 5th percentile of height lies one forearm radius above the table top
  (the forearms rest on it, as seated table work does).

**Placement** (`place_people`): a rotation about z and a translation. A seated person (UE-ADL,
LEGO) sits at a `Station` (a point on the table's edge and the direction into the table): the
person's forward turned onto the station's facing, the median shoulder mid-point (xy) on the
station's line, moved back from the edge just as far as the trunk (head, neck, shoulders, torso)
clears the table by `TRUNK_CLEARANCE` over every frame. The KTH handover is placed whole across
a table corner (`CORNERS`: "near" the target or "far" from it): the giver → taker line (their
median hips) turned onto the corner's diagonal, their mid-point on the corner's bisector, moved in as far as both trunks
clear the table. Recorded 1.25 m apart, they cannot stand at opposite long sides (1.2 m of
table + two bodies) without being moved apart, so they stand at the two sides of a corner and
meet over it. Then, if any capsule would go into the table (a hand or forearm resting on it
with our capsule radii), the whole placement is lifted by the least amount that clears it
(`lift_m`, never the motion edited). Shoulder height is the recording's.

**Body** (`person_capsules`): the trunk is the "person" obstacle's
(`planner.io.synth.synth_spec.body_segments`) on the recorded shoulders, scaled by the
person's height / `REFERENCE_HEIGHT_M` (UE-ADL: the participant sheet's height; KTH: the head
bone's height above the floor / `HEAD_BONE_FRACTION`; LEGO: upper arm + forearm / `ARM_FRACTION`,
Drillis & Contini's proportions); its torso ends at the recorded hip (KTH) or, seated, at a seat
point fixed under the median shoulders, `TRUNK_FRACTION` of the height below them. The arms'
capsules join the recorded joints at every frame (shoulder → elbow → wrist → hand → fingertip
where the source has them; their lengths are the recording's, whose medians are the person's
segment lengths, `PlacedPerson.segment_lengths`), radii `ARM_RADII`. A source without a hand
joint (KTH, LEGO) gets a hand capsule of `HAND_LENGTH_M` (scaled) along the forearm.

**Chaining** (`chain_trials`): trials of one participant, each played from its own first frame
to its last, joined by holding the last frame (a rest) for ``hold_s``. A join is made only where
the next trial's first pose is within ``max_jump_m`` (3 cm, every arm joint) of the last one;
trials that end elsewhere (UE-ADL's reaches end on their target) are used only as the last
trial. Without any join left the last frame is held to the end.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from planner.base.errors import InputError
from planner.io.mocap.joint_tracks import ARM_JOINTS, JointTracks, joint_name
from planner.io.synth.primitives import Capsule, Sphere, as_point
from planner.io.synth.synth_spec import HEAD_RADIUS, body_segments
from planner.io.synth.workcell import FLOOR_Z

TABLE_MIN = np.array([-0.8, -0.6, -0.05])  # the same table as kinect_simulator.TABLE_MIN/MAX
TABLE_MAX = np.array([0.8, 0.6, 0.0])
RATE_HZ = 30.0
REFERENCE_HEIGHT_M = 1.75  # the "person" obstacle's proportions are a person of this height
HEAD_BONE_FRACTION = 0.87  # Motive's head bone (top of the neck) ≈ chin height, 0.870 H (Drillis & Contini 1966)
ARM_FRACTION = 0.186 + 0.146  # upper arm + forearm / height (Drillis & Contini 1966)
TRUNK_FRACTION = 0.288  # shoulder to hip (0.818 H − 0.530 H, Drillis & Contini 1966)
#: m: upper arm, forearm, hand (wrist → hand centre), fingers (hand centre → fingertip).
ARM_RADII: Mapping[str, float] = {"upper_arm": 0.045, "forearm": 0.035, "hand": 0.04, "fingers": 0.02}
HAND_LENGTH_M = 0.08  # a hand along the forearm where the source has no hand joint, at scale 1
TRUNK_CLEARANCE = 0.01  # m the trunk keeps from the table's edge
SEGMENTS = (("shoulder", "elbow", "upper_arm"), ("elbow", "wrist", "forearm"))
JOIN_MAX_JUMP_M = 0.03
HOLD_S = 1.0


@dataclass(frozen=True)
class Station:
    """Where a seated person works: ``edge`` (2,) m a point on the table's edge, ``facing`` (2,)
    unit, into the table."""

    name: str
    edge: tuple[float, float]
    facing: tuple[float, float]


#: The recorded-people cell's target (`planner.io.mocap_benchmark`): the workpiece where the
#: seated people's hands work — `WORK_DISTANCE_M` in front of the south and the east edge, on
#: each station's mid-line. Seated table work is done 0.1–0.45 m in front of the edge (UE-ADL's
#: reaches end 0.17–0.43 m forward, ../shared/mocap/README.md); a target 0.65 m in, as the
#: datasets' (0.25, 0.05), is out of every seated person's reach, and with views ≥ 45° above
#: the table a hand occludes only within about its height of the target.
WORK_DISTANCE_M = 0.25
MOCAP_TARGET = (0.8 - WORK_DISTANCE_M - 0.1, -0.6 + WORK_DISTANCE_M, 0.03)  # (0.45, -0.35, 0.03)

STATIONS: Mapping[str, Station] = {
    "south": Station("south", (MOCAP_TARGET[0], -0.6), (0.0, 1.0)),  # the target 0.25 m ahead
    "east": Station("east", (0.8, MOCAP_TARGET[1]), (-1.0, 0.0)),  # the target 0.35 m ahead
    "north": Station("north", (MOCAP_TARGET[0], 0.6), (0.0, -1.0)),  # across the table: 0.95 m
}
#: Table corners a handover is placed across: (x, y) m; the outward bisector is (sign x, sign y)/√2.
CORNERS: Mapping[str, tuple[float, float]] = {"near": (0.8, -0.6), "far": (0.8, 0.6)}


# ---------------------------------------------------------------- the person frame


def person_frame(tracks: JointTracks) -> dict[str, np.ndarray]:
    """Joint name → (T, 3) m in the person frame (module docstring): x right, y forward, z up,
    z = 0 at our table top."""
    joints = {name: np.asarray(values, dtype=np.float64) for name, values in tracks.joints.items()}
    if tracks.source == "ue_adl":
        return joints
    if tracks.source == "kth_handovers":
        return {name: values + [0.0, 0.0, FLOOR_Z] for name, values in joints.items()}
    if tracks.source == "lego_assembly":
        rotation = lego_levelling(tracks)
        level = {name: values @ rotation.T for name, values in joints.items()}
        wrists = np.concatenate([level[joint_name(s, "wrist")][:, 2] for s in tracks.sides])
        rise = ARM_RADII["forearm"] - float(np.nanpercentile(wrists, 5))
        return {name: values + [0.0, 0.0, rise] for name, values in level.items()}
    raise InputError(f"{tracks.participant} {tracks.trial}: no placement for motion-capture source {tracks.source!r}")


def lego_levelling(tracks: JointTracks) -> np.ndarray:
    """(3, 3) rotation camera → person frame of a LEGO trial (rows: right, forward, up in camera
    coordinates): right = the median R − L shoulder, up = the camera's −y made perpendicular to
    it, forward = up × right."""
    right = np.nanmedian(tracks.joint("R_shoulder") - tracks.joint("L_shoulder"), axis=0)
    right /= np.linalg.norm(right)
    up = np.array([0.0, -1.0, 0.0]) - np.dot([0.0, -1.0, 0.0], right) * right
    up /= np.linalg.norm(up)
    forward = np.cross(up, right)
    return np.stack([right, forward, up])


def height_of(tracks: JointTracks, sheet_height_m: float | None = None) -> tuple[float, str]:
    """(height m, where it came from) of a recorded person (module docstring)."""
    if sheet_height_m is not None and math.isfinite(sheet_height_m) and sheet_height_m > 0:
        return float(sheet_height_m), "participant sheet"
    if "head" in tracks.joints:
        return float(np.nanmedian(tracks.joint("head")[:, 2])) / HEAD_BONE_FRACTION, "head bone height"
    lengths = segment_lengths(tracks.joints, tracks.sides)
    arm = np.mean([lengths[f"{s}_upper_arm"] + lengths[f"{s}_forearm"] for s in tracks.sides])
    return float(arm) / ARM_FRACTION, "arm segment lengths"


def segment_lengths(joints: Mapping[str, np.ndarray], sides: Sequence[str]) -> dict[str, float]:
    """``"R_upper_arm"``, ``"R_forearm"`` … → the median over the frames of the joints' distance (m)."""
    out = {}
    for side in sides:
        for a, b, name in SEGMENTS:
            distance = np.linalg.norm(joints[joint_name(side, a)] - joints[joint_name(side, b)], axis=1)
            out[f"{side}_{name}"] = float(np.nanmedian(distance))
    return out


# ---------------------------------------------------------------- chaining


@dataclass(frozen=True)
class Chain:
    """Trials joined at rest: ``joints`` name → (T, 3) m at ``rate_hz``; ``parts``: (trial or
    "hold", first frame, frames) in order; ``jumps_m``: the largest joint move at each join."""

    joints: Mapping[str, np.ndarray]
    rate_hz: float
    parts: tuple[tuple[str, int, int], ...]
    jumps_m: tuple[float, ...]

    @property
    def n_frames(self) -> int:
        return len(next(iter(self.joints.values())))


def pose_jump(a: Mapping[str, np.ndarray], b: Mapping[str, np.ndarray], names: Sequence[str]) -> float:
    """m: the largest distance between a's last and b's first position over the joints ``names``."""
    return float(max(np.linalg.norm(a[n][-1] - b[n][0]) for n in names))


def chain_trials(
    trials: Sequence[JointTracks],
    duration_s: float,
    hold_s: float = HOLD_S,
    max_jump_m: float = JOIN_MAX_JUMP_M,
    lead_s: float = 0.0,
) -> Chain:
    """``trials`` (one participant, one rate) chained into ``duration_s`` (module docstring):
    from the first trial, each join to the least used trial within ``max_jump_m`` (then the
    smallest jump); a trial that no trial can follow only as the last one. ``lead_s``: the
    first frame held that long first. Cut at ``duration_s``; the last frame held to fill it."""
    if not trials:
        raise InputError("chaining: no trials")
    rate = trials[0].rate_hz
    if any(abs(t.rate_hz - rate) > 1e-9 for t in trials):
        raise InputError(f"chaining {trials[0].participant}: trials at different rates")
    names = [n for n in trials[0].joints if all(n in t.joints for t in trials)]
    arm = [n for n in names if n.split("_", 1)[-1] in ARM_JOINTS and n[:2] in ("R_", "L_")]
    tracks = [{n: np.asarray(t.joints[n]) for n in names} for t in trials]
    jump = np.array([[pose_jump(a, b, arm) for b in tracks] for a in tracks])
    dead_end = np.asarray(~(jump <= max_jump_m).any(axis=1), dtype=bool)
    total = int(round(duration_s * rate))
    hold = int(round(hold_s * rate))
    pieces: list[dict[str, np.ndarray]] = []
    parts: list[tuple[str, int, int]] = []
    jumps: list[float] = []
    used = np.zeros(len(trials), dtype=np.int64)
    count = 0

    def add(name: str, piece: dict[str, np.ndarray]) -> None:
        nonlocal count
        pieces.append(piece)
        n = len(next(iter(piece.values())))
        parts.append((name, count, n))
        count += n

    def held(source: dict[str, np.ndarray], index: int, frames: int) -> dict[str, np.ndarray]:
        """The frame ``index`` (0 or −1) of ``source`` repeated ``frames`` times."""
        return {n: np.repeat(source[n][[index]], frames, axis=0) for n in names}

    first = int(np.flatnonzero(~dead_end)[0]) if (~dead_end).any() else 0
    lead = int(round(lead_s * rate))
    if lead:
        add("hold", held(tracks[first], 0, lead))
    current = first
    add(trials[current].trial, tracks[current])
    used[current] += 1
    while count < total:
        remaining = total - count - hold
        n_frames = np.array([t.n_frames for t in trials])
        fits = (jump[current] <= max_jump_m) & (~dead_end | (n_frames >= remaining))
        if dead_end[current] or not fits.any() or remaining <= 0:
            add("hold", held(tracks[current], -1, total - count))
            break
        order = sorted(np.flatnonzero(fits), key=lambda j: (used[j], jump[current, j], j))
        nxt = int(order[0])
        add("hold", held(tracks[current], -1, hold))
        jumps.append(float(jump[current, nxt]))
        add(trials[nxt].trial, tracks[nxt])
        used[nxt] += 1
        current = nxt
    joints = {n: np.concatenate([p[n] for p in pieces])[:total] for n in names}
    cut = []
    for name, start, n in parts:
        if start < total:
            cut.append((name, start, min(n, total - start)))
    return Chain(joints, rate, tuple(cut), tuple(jumps))


# ---------------------------------------------------------------- the body


@dataclass(frozen=True, eq=False)
class PlacedPerson:
    """One person in the workcell over a sequence: ``joints`` name → (T, 3) world m (placed,
    lifted); ``participant``, ``source``, ``trials`` (the chain's parts); ``height_m`` and
    ``height_from``; ``segment_lengths`` (m, median over the frames, `segment_lengths`);
    ``seated``; ``where``: the station, or the corner ("near", "far"); ``lift_m``: how far the placement was lifted
    to clear the table; ``sides``: the arms present."""

    participant: str
    source: str
    joints: Mapping[str, np.ndarray]
    height_m: float
    height_from: str
    seated: bool
    where: str
    sides: tuple[str, ...]
    trials: tuple[tuple[str, int, int], ...] = ()
    lift_m: float = 0.0
    segment_lengths: Mapping[str, float] = field(default_factory=dict)

    @property
    def scale(self) -> float:
        return self.height_m / REFERENCE_HEIGHT_M

    @property
    def n_frames(self) -> int:
        return len(self.joints[joint_name(self.sides[0], "shoulder")])


def person_capsules(person: PlacedPerson) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """The person's body over every frame: (starts (T, C, 3), ends (T, C, 3), radii (C,), names
    (C,)), world m; the head a sphere (start = end). The trunk as `body_segments`, the arms
    joining the recorded joints (module docstring)."""
    j, s = person.joints, person.scale
    right, left = j["R_shoulder"], j["L_shoulder"]
    across = right - left
    forward = np.stack([-across[:, 1], across[:, 0], np.zeros(len(across))], axis=1)  # up × right, horizontal
    forward /= np.maximum(np.linalg.norm(forward, axis=1, keepdims=True), 1e-9)
    centre = 0.5 * (left + right)
    if "hip" in j:
        hip = j["hip"]
    else:  # seated: a seat fixed under the median shoulders
        seat = np.nanmedian(centre, axis=0) - [0.0, 0.0, TRUNK_FRACTION * person.height_m]
        hip = np.broadcast_to(seat, centre.shape)
    starts_a, ends_a, trunk_radii = body_segments(left, right, forward, hip, HEAD_RADIUS * s, s)
    radii, names = list(trunk_radii), ["head", "neck", "shoulders", "torso"]
    arm_starts, arm_ends = [], []
    for side in person.sides:
        chain = [j[joint_name(side, "shoulder")], j[joint_name(side, "elbow")], j[joint_name(side, "wrist")]]
        kinds = ["upper_arm", "forearm"]
        if joint_name(side, "hand") in j:
            chain.append(j[joint_name(side, "hand")])
            kinds.append("hand")
            if joint_name(side, "fingertip") in j:
                chain.append(j[joint_name(side, "fingertip")])
                kinds.append("fingers")
        else:
            along = chain[2] - chain[1]
            along = along / np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-9)
            chain.append(chain[2] + HAND_LENGTH_M * s * along)
            kinds.append("hand")
        for a, b, kind in zip(chain[:-1], chain[1:], kinds, strict=True):
            arm_starts.append(a)
            arm_ends.append(b)
            radii.append(ARM_RADII[kind])
            names.append(f"{side}_{kind}")
    starts_a = np.concatenate([starts_a, np.stack(arm_starts, axis=1)], axis=1)
    ends_a = np.concatenate([ends_a, np.stack(arm_ends, axis=1)], axis=1)
    return starts_a, ends_a, np.array(radii), tuple(names)


def frame_primitives(capsules, k: int) -> list:
    """Frame k of `person_capsules`' arrays as primitives (a Sphere for the head, Capsules)."""
    starts, ends, radii, names = capsules
    out: list = []
    for c, name in enumerate(names):
        a, b, r = as_point(starts[k, c]), as_point(ends[k, c]), float(radii[c])
        out.append(Sphere(a, r) if name == "head" else Capsule(a, b, r))
    return out


# ---------------------------------------------------------------- the table


def segment_box_distance(starts: np.ndarray, ends: np.ndarray, lo=TABLE_MIN, hi=TABLE_MAX) -> np.ndarray:
    """(...) m: the distance from each segment (starts, ends: (..., 3)) to the box lo..hi (0
    where it touches or enters it). The distance to a convex box along a segment is convex in
    the segment's parameter: golden-section search, 48 steps (to ≈ 1e-10 of the segment)."""
    a, d = np.asarray(starts, float), np.asarray(ends, float) - np.asarray(starts, float)

    def dist(t):
        p = a + t[..., None] * d
        return np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=-1)

    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    low, high = np.zeros(a.shape[:-1]), np.ones(a.shape[:-1])
    for _ in range(48):
        x1, x2 = high - ratio * (high - low), low + ratio * (high - low)
        left = dist(x1) < dist(x2)
        high = np.where(left, x2, high)
        low = np.where(left, low, x1)
    return np.minimum.reduce([dist(0.5 * (low + high)), dist(np.zeros_like(low)), dist(np.ones_like(low))])


def table_clearance(capsules) -> np.ndarray:
    """(T, C) m: each capsule's clearance from the table (its segment's distance minus its
    radius; < 0: inside the table)."""
    starts, ends, radii, _ = capsules
    return segment_box_distance(starts, ends) - radii


# ---------------------------------------------------------------- placing


def _transform(joints: Mapping[str, np.ndarray], yaw: float, shift: np.ndarray) -> dict[str, np.ndarray]:
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return {name: values @ rotation.T + shift for name, values in joints.items()}


def _yaw_onto(direction: np.ndarray, target: np.ndarray) -> float:
    return math.atan2(target[1], target[0]) - math.atan2(direction[1], direction[0])


def _bisect(clear, low: float, high: float, steps: int = 20) -> float:
    """The smallest x in [low, high] with clear(x) (assumed monotone: False below, True above)."""
    if clear(low):
        return low
    if not clear(high):
        raise InputError(f"placing a recorded person: no placement in {low:.2f}..{high:.2f} m clears the table")
    for _ in range(steps):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if clear(mid) else (mid, high)
    return high


def _trunk_clear(people: list[PlacedPerson]) -> bool:
    for person in people:
        caps = person_capsules(person)
        trunk = [i for i, n in enumerate(caps[3]) if n in ("head", "neck", "shoulders", "torso")]
        clearance = table_clearance((caps[0][:, trunk], caps[1][:, trunk], caps[2][trunk], ()))
        if np.nanmin(clearance) < TRUNK_CLEARANCE:
            return False
    return True


def _all_clear(people: list[PlacedPerson]) -> bool:
    return all(np.nanmin(table_clearance(person_capsules(p))) >= 0.0 for p in people)


def _people(templates: Sequence[PlacedPerson], yaw, shift, lift, where) -> list[PlacedPerson]:
    """The people ``templates`` (person frame) turned by ``yaw``, moved by ``shift`` and lifted by
    ``lift`` (m): their joints, segment lengths, place and lift those of the placement."""
    out = []
    for template in templates:
        placed = _transform(template.joints, yaw, shift + [0.0, 0.0, lift])
        lengths = segment_lengths(placed, template.sides)
        out.append(replace(template, joints=placed, where=where, lift_m=lift, segment_lengths=lengths))
    return out


def unplaced_person(
    participant: str,
    source: str,
    joints: Mapping[str, np.ndarray],
    height: tuple[float, str],
    sides: Sequence[str],
    trials=(),
) -> PlacedPerson:
    """A person in the person frame, not placed yet (`place_at_station`, `place_handover`)."""
    return PlacedPerson(
        participant=participant,
        source=source,
        joints=dict(joints),
        height_m=height[0],
        height_from=height[1],
        seated=source != "kth_handovers",
        where="",
        sides=tuple(sides),
        trials=tuple(trials),
    )


def place_at_station(person: PlacedPerson, station: Station) -> PlacedPerson:
    """A seated person (person frame) at ``station`` (module docstring)."""
    j = person.joints
    centre = 0.5 * (j["R_shoulder"] + j["L_shoulder"])
    reference = np.nanmedian(centre, axis=0)
    facing = np.array([*station.facing, 0.0])
    yaw = _yaw_onto(np.array([0.0, 1.0]), facing)
    c, s = math.cos(yaw), math.sin(yaw)
    turned = np.array([c * reference[0] - s * reference[1], s * reference[0] + c * reference[1], 0.0])
    edge = np.array([*station.edge, 0.0])

    def at(back: float, lift: float = 0.0) -> list[PlacedPerson]:
        return _people([person], yaw, edge - back * facing - turned, lift, station.name)

    back = _bisect(lambda b: _trunk_clear(at(b)), 0.0, 1.5)
    lift = _bisect(lambda h: _all_clear(at(back, h)), 0.0, 0.5)
    return at(back, lift)[0]


def place_handover(
    giver: PlacedPerson, taker: PlacedPerson, corner: tuple[float, float] = CORNERS["near"], where: str = "near"
) -> tuple[PlacedPerson, PlacedPerson]:
    """A handover's two people (person frame, standing) across the table's ``corner`` (module
    docstring): one rigid transform for both; ``where`` names the corner."""
    hips = [np.nanmedian(p.joints["hip"], axis=0) for p in (giver, taker)]
    direction = hips[1] - hips[0]
    sx, sy = math.copysign(1.0, corner[0]), math.copysign(1.0, corner[1])
    out = np.array([sx, sy, 0.0]) / math.sqrt(2.0)
    along = np.array([-sx, sy, 0.0]) / math.sqrt(2.0)  # from the x side to the y side
    yaw = _yaw_onto(direction, along)
    c, s = math.cos(yaw), math.sin(yaw)
    mid = 0.5 * (hips[0] + hips[1])
    turned = np.array([c * mid[0] - s * mid[1], s * mid[0] + c * mid[1], 0.0])
    anchor = np.array([*corner, 0.0])

    def at(offset: float, lift: float = 0.0) -> list[PlacedPerson]:
        return _people([giver, taker], yaw, anchor + offset * out - turned, lift, where)

    offset = _bisect(lambda o: _trunk_clear(at(o)), -1.0, 1.0)
    lift = _bisect(lambda h: _all_clear(at(offset, h)), 0.0, 0.5)
    placed = at(offset, lift)
    return placed[0], placed[1]
