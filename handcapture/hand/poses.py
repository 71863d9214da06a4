"""Named poses of CONTRACT.md: ``open``, ``fist``, ``figure11-N`` and the ASL letters.

Each static pose is written as a few anatomical numbers (MP flexion, PIP flexion and MP abduction per
finger; CMC flexion/abduction and IP flexion for the thumb) and then brought inside the constraints
by `constraints.project`, so that DIP, the thumb's coupled MP and constraint-3/5 ranges follow the
model's own rules: every named pose is feasible, except ``figure11-N``, which reproduces the paper's
printed numbers exactly (and so breaks the paper's own DIP ratio and thumb couplings).

J and Z are motions (ASL traces them in the air): `motion("asl-J", n)` gives n frames.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import InputError
from . import constraints as C
from .model import ANGLE_INDEX, FINGERS, Pose, Subject

# Figure 11 (ASL "N"), every printed number.
FIGURE11_N = {
    "position": (0.0, -80.0, 0.0),
    "orientation": (-15.625, 26.875, 9.534454),
    "angles": {
        "thumb.W": (0.0, 0.0, -24.285713),
        "thumb.W1": (78.571434, 0.0, -65.714287),
        "thumb.MP": (38.571426, -45.0, 0.0),
        "thumb.DIP": (8.571426, 0.0, 0.0),
        "index.MP": (0.0, 0.0, 20.0),
        "index.PIP": (72.0, 0.0, 0.0),
        "index.DIP": (54.0, 0.0, 0.0),
        "middle.MP": (0.0, 0.0, 0.0),
        "middle.PIP": (81.0, 0.0, 0.0),
        "middle.DIP": (60.75, 0.0, 0.0),
        "ring.MP": (27.0, 0.0, -7.0),
        "ring.PIP": (90.0, 0.0, 0.0),
        "ring.DIP": (67.5, 0.0, 0.0),
        "little.MP": (36.0, 0.0, 6.0),
        "little.PIP": (72.0, 0.0, 0.0),
        "little.DIP": (54.0, 0.0, 0.0),
        "wrist": (180.0, 0.0, 0.0),
    },
    # loc(<finger>.tip) as printed: the paper's own model's tips (its segment lengths are unknown).
    "tips": {
        "thumb_tip": (13.288818, -67.524338, -19.453569),
        "index_tip": (53.241577, 21.177095, -36.654503),
        "middle_tip": (37.136475, 16.749365, -32.839592),
        "ring_tip": (19.905762, -21.597826, -12.802109),
        "little_tip": (-3.130005, -74.665726, -34.014271),
    },
}

_STRAIGHT = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Shape:
    """Anatomical shorthand for a static hand shape (degrees).

    fingers: finger -> (MP flexion, PIP flexion, MP abduction z; +z ulnar on a right hand).
    thumb: (CMC flexion W1.x, CMC abduction W1.z, IP flexion); its MP follows the couplings.
    orientation: XYZ Euler of the hand in the world (degrees), for letters told apart by it.
    """

    description: str
    fingers: dict
    thumb: tuple[float, float, float]
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _f(index=_STRAIGHT, middle=_STRAIGHT, ring=_STRAIGHT, little=_STRAIGHT) -> dict:
    return {"index": index, "middle": middle, "ring": ring, "little": little}


_CURL = (85.0, 100.0, 0.0)  # a finger closed into the fist
_HOOK = (20.0, 95.0, 0.0)  # PIP and DIP bent, MP nearly straight
_CURVE = (40.0, 50.0, 0.0)  # the C/O curve

SHAPES: dict[str, Shape] = {
    "open": Shape(
        "flat open hand, fingers slightly spread, thumb out",
        _f(index=(0, 0, -10), ring=(0, 0, 6), little=(0, 0, 14)),
        (30.0, -25.0, 0.0),
    ),
    "fist": Shape(
        "closed fist, thumb wrapped over the middle phalanges",
        _f(_CURL, _CURL, _CURL, _CURL),
        (62.0, 15.0, 30.0),
    ),
    "asl-A": Shape(
        "A: fist, thumb straight against the side of the index",
        _f(_CURL, _CURL, _CURL, _CURL),
        (32.0, 18.0, 5.0),
    ),
    "asl-B": Shape(
        "B: fingers straight and together, thumb folded across the palm", _f(), (70.0, 21.0, 35.0)
    ),
    "asl-C": Shape(
        "C: fingers and thumb curved as if holding a cup",
        _f(_CURVE, _CURVE, _CURVE, _CURVE),
        (40.0, -20.0, 20.0),
    ),
    "asl-D": Shape(
        "D: index up, the other fingers curved to meet the thumb",
        _f(_STRAIGHT, (55, 70, 0), (55, 75, 0), (55, 75, 0)),
        (55.0, 10.0, 25.0),
    ),
    "asl-E": Shape(
        "E: fingertips bent down onto the thumb, which lies across the palm",
        _f((35, 100, 0), (35, 100, 0), (35, 100, 0), (35, 100, 0)),
        (70.0, 20.0, 40.0),
    ),
    "asl-F": Shape(
        "F: thumb and index touch in a circle, the other three up and spread",
        _f((45, 60, 0), _STRAIGHT, (0, 0, 8), (0, 0, 16)),
        (50.0, 0.0, 20.0),
    ),
    "asl-G": Shape(
        "G: index points sideways, thumb parallel above it, others closed",
        _f(_STRAIGHT, _CURL, _CURL, _CURL),
        (34.0, 0.0, 0.0),
        (0.0, 0.0, 90.0),
    ),
    "asl-H": Shape(
        "H: index and middle point sideways together, others closed",
        _f((0, 0, 4), _STRAIGHT, _CURL, _CURL),
        (60.0, 15.0, 30.0),
        (0.0, 0.0, 90.0),
    ),
    "asl-I": Shape(
        "I: little finger up, others in a fist, thumb over them",
        _f(_CURL, _CURL, _CURL, _STRAIGHT),
        (62.0, 15.0, 30.0),
    ),
    "asl-K": Shape(
        "K: index and middle up in a V, thumb against the middle finger",
        _f((0, 0, -12), (15, 0, 0), _CURL, _CURL),
        (45.0, 5.0, 0.0),
    ),
    "asl-L": Shape(
        "L: index up, thumb out to the side, others closed",
        _f(_STRAIGHT, _CURL, _CURL, _CURL),
        (28.0, -35.0, 0.0),
    ),
    "asl-M": Shape(
        "M: index, middle and ring folded over the thumb",
        _f((70, 80, 0), (70, 80, 0), (70, 80, 0), _CURL),
        (68.0, 18.0, 20.0),
    ),
    "asl-N": Shape(
        "N: index and middle folded over the thumb (see figure11-N for the paper's fit)",
        _f((70, 80, 0), (70, 80, 0), _CURL, _CURL),
        (66.0, 12.0, 20.0),
    ),
    "asl-O": Shape(
        "O: all fingertips meet the thumb tip in a ring",
        _f((50, 65, 0), (50, 65, 0), (50, 65, 0), (50, 65, 0)),
        (55.0, 0.0, 30.0),
    ),
    "asl-P": Shape(
        "P: K pointing down",
        _f((0, 0, -12), (15, 0, 0), _CURL, _CURL),
        (45.0, 5.0, 0.0),
        (-90.0, 0.0, 0.0),
    ),
    "asl-Q": Shape(
        "Q: G pointing down",
        _f(_STRAIGHT, _CURL, _CURL, _CURL),
        (34.0, 0.0, 0.0),
        (-90.0, 0.0, 0.0),
    ),
    "asl-R": Shape(
        "R: index and middle up and pressed together (crossed in real ASL; no collisions in the model)",
        _f((0, 0, 10), (0, 0, 0), _CURL, _CURL),
        (62.0, 15.0, 30.0),
    ),
    "asl-S": Shape(
        "S: fist, thumb across the front of the fingers",
        _f(_CURL, _CURL, _CURL, _CURL),
        (68.0, 20.0, 15.0),
    ),
    "asl-T": Shape(
        "T: fist, thumb tucked between index and middle",
        _f((75, 95, 0), _CURL, _CURL, _CURL),
        (55.0, 18.0, 25.0),
    ),
    "asl-U": Shape(
        "U: index and middle up together, others closed",
        _f((0, 0, 5), _STRAIGHT, _CURL, _CURL),
        (62.0, 15.0, 30.0),
    ),
    "asl-V": Shape(
        "V: index and middle up in a V, others closed",
        _f((0, 0, -15), _STRAIGHT, _CURL, _CURL),
        (62.0, 15.0, 30.0),
    ),
    "asl-W": Shape(
        "W: index, middle and ring up and spread, little held by the thumb",
        _f((0, 0, -14), _STRAIGHT, (0, 0, 12), _CURL),
        (62.0, 15.0, 30.0),
    ),
    "asl-X": Shape(
        "X: index hooked, others closed", _f(_HOOK, _CURL, _CURL, _CURL), (60.0, 15.0, 25.0)
    ),
    "asl-Y": Shape(
        "Y: thumb and little finger out, others closed",
        _f(_CURL, _CURL, _CURL, (0, 0, 20)),
        (28.0, -40.0, 0.0),
    ),
}

MOTIONS = {
    "asl-J": "J: the I hand traces a J (little finger draws down and hooks towards the body)",
    "asl-Z": "Z: the index (D/1 hand) traces a Z in the air",
}


def names() -> list[str]:
    return [
        "open",
        "fist",
        "figure11-N",
        *sorted(k for k in SHAPES if k.startswith("asl-")),
        *MOTIONS,
    ]


def describe(name: str) -> str:
    if name == "figure11-N":
        return (
            "the paper's Figure 11 (ASL N) exactly; it breaks the paper's own rules: DIP = 0.75 PIP "
            "(constraint 2 says 2/3) and the thumb couplings"
        )
    if name in SHAPES:
        return SHAPES[name].description
    if name in MOTIONS:
        return MOTIONS[name] + " (a motion)"
    raise InputError(f"unknown pose {name!r}; `handcapture poses` lists them")


def _raw(shape: Shape, subject: Subject | None) -> np.ndarray:
    a = Pose.zeros(1, subject).angles[0]
    for f in FINGERS:
        mp, pip, abd = shape.fingers[f]
        a[ANGLE_INDEX[f"{f}.MP"]] = (mp, 0.0, abd)
        a[ANGLE_INDEX[f"{f}.PIP"], 0] = pip
    w1x, w1z, ip = shape.thumb
    a[ANGLE_INDEX["thumb.W1"]] = (w1x, 0.0, w1z)
    a[ANGLE_INDEX["thumb.DIP"], 0] = ip
    return a


def pose(name: str, subject: Subject | None = None, table: C.ConstraintTable | None = None) -> Pose:
    """One frame of a named pose (hand at the world origin unless the pose says otherwise)."""
    if name == "figure11-N":
        return Pose.from_dicts(
            [FIGURE11_N["angles"]],
            [FIGURE11_N["position"]],
            [FIGURE11_N["orientation"]],
            subject,
        )
    if name in MOTIONS:
        return motion(name, 1, subject, table)
    if name not in SHAPES:
        describe(name)  # raises the one-line error
    shape = SHAPES[name]
    a = C.project(_raw(shape, subject)[None], table, subject)
    return Pose(np.zeros((1, 3)), np.array([shape.orientation]), a)


def motion(
    name: str, frames: int, subject: Subject | None = None, table: C.ConstraintTable | None = None
) -> Pose:
    """The ASL motions J and Z as `frames` frames (the hand's shape fixed, its wrist moving)."""
    frames = max(int(frames), 1)
    u = np.linspace(0.0, 1.0, frames)
    if name == "asl-J":
        base = pose("asl-I", subject, table)
        # a J: straight down, then a hook, turning the hand (about its long axis) as it goes, mm/deg
        pos = np.stack(
            [-25 * np.clip(u - 0.6, 0, None) / 0.4, -60 * np.minimum(u, 0.7) / 0.7, 0 * u], 1
        )
        ori = np.stack([0 * u, -90 * np.clip(u - 0.5, 0, None) / 0.5, 0 * u], 1)
    elif name == "asl-Z":
        base = pose("asl-D", subject, table)
        # three strokes: right, down-left, right (mm in the world x/y plane)
        corners = np.array([[0, 0], [60, 0], [0, -60], [60, -60]], dtype=float)
        s = u * 3
        k = np.minimum(s.astype(int), 2)
        t = (s - k)[:, None]
        xy = corners[k] * (1 - t) + corners[k + 1] * t
        pos = np.column_stack([xy, np.zeros(frames)])
        ori = np.zeros((frames, 3))
    else:
        raise InputError(f"unknown motion {name!r}; motions are {', '.join(MOTIONS)}")
    return Pose(pos, base.orientation + ori, np.repeat(base.angles, frames, axis=0))


def interpolate(a: Pose, b: Pose, n: int) -> Pose:
    """n frames easing from pose a to pose b (smoothstep on every parameter), feasible throughout.

    Angles are interpolated then projected; constraint sets are not convex in general (constraint 5),
    so the projection keeps each in-between frame inside the constraints.
    """
    u = np.linspace(0.0, 1.0, n)
    w = (u * u * (3 - 2 * u))[:, None]
    pos = a.position[-1] * (1 - w) + b.position[0] * w
    ori = a.orientation[-1] * (1 - w) + b.orientation[0] * w
    ang = a.angles[-1] * (1 - w[:, :, None]) + b.angles[0] * w[:, :, None]
    return Pose(pos, ori, ang)


def spell(
    word: str, subject: Subject | None = None, hold: int = 8, move: int = 10, table=None
) -> Pose:
    """Fingerspell `word` through the ASL poses with eased transitions (J and Z as motions)."""
    parts: list[Pose] = []
    prev: Pose | None = None
    letters = [c for c in word.upper() if not c.isspace()]
    if not letters:
        raise InputError("spell: the word is empty")
    for c in letters:
        name = f"asl-{c}"
        if name not in SHAPES and name not in MOTIONS:
            raise InputError(f"spell: no ASL pose for letter {c!r}")
        cur = (
            motion(name, hold * 2, subject, table)
            if name in MOTIONS
            else pose(name, subject, table)
        )
        if name not in MOTIONS:
            cur = Pose(
                np.repeat(cur.position, hold, 0),
                np.repeat(cur.orientation, hold, 0),
                np.repeat(cur.angles, hold, 0),
            )
        if prev is not None:
            tr = interpolate(prev, cur, move + 2)[1:-1]
            tr.angles[:] = C.project(tr.angles, table, subject)
            parts.append(tr)
        parts.append(cur)
        prev = cur
    return Pose.concat(parts)
