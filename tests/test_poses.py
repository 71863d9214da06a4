"""Named poses (handcapture.hand.poses): the paper's Figure 11 to the printed digit, the ASL letters,
the J and Z motions and fingerspelling."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from handcapture.errors import InputError
from handcapture.hand import constraints as C
from handcapture.hand import poses as P
from handcapture.hand.model import (
    ANGLE_INDEX,
    ANGLE_NAMES,
    FINGERS,
    JOINT_INDEX,
    forward,
    subject_from_size,
)

# Lee & Kunii 1995, Figure 11, as printed (ASL "N"; "small" is the little finger).
FIGURE11_TEXT = """
hand[0]
position 0.000000 -80.000000 0.000000
orientation -15.625000 26.875000 9.534454
angle(thumb, W) 0.000000 0.000000 -24.285713
angle(thumb, W1) 78.571434 0.000000 -65.714287
angle(thumb, MP) 38.571426 -45.000000 0.000000
angle(thumb, DIP) 8.571426 0.000000 0.000000
angle(index, MP) 0.000000 0.000000 20.000000
angle(index, PIP) 72.000000 0.000000 0.000000
angle(index, DIP) 54.000000 0.000000 0.000000
angle(middle, MP) 0.000000 0.000000 0.000000
angle(middle, PIP) 81.000000 0.000000 0.000000
angle(middle, DIP) 60.750000 0.000000 0.000000
angle(ring, MP) 27.000000 0.000000 -7.000000
angle(ring, PIP) 90.000000 0.000000 0.000000
angle(ring, DIP) 67.500000 0.000000 0.000000
angle(little, MP) 36.000000 0.000000 6.000000
angle(little, PIP) 72.000000 0.000000 0.000000
angle(little, DIP) 54.000000 0.000000 0.000000
angle(wrist) 180.000000 0.000000 0.000000
loc(thumb.tip) 13.288818 -67.524338 -19.453569
loc(index.tip) 53.241577 21.177095 -36.654503
loc(middle,tip) 37.136475 16.749365 -32.839592
loc(ring,tip) 19.905762 -21.597826 -12.802109
loc(small,tip) -3.130005 -74.665726 -34.014271
"""


def figure11() -> dict:
    """The printed numbers: {"position": (3,), "orientation": (3,), "angles": {channel: (3,)},
    "tips": {joint: (3,)}}, parsed from the text above (not from the module under test)."""
    out: dict = {"angles": {}, "tips": {}}
    num = r"(-?\d+\.\d+)"
    for line in FIGURE11_TEXT.strip().splitlines()[1:]:
        m = re.fullmatch(rf"(\S+(?:\([^)]*\))?) {num} {num} {num}", line.strip())
        assert m, line
        key, v = m.group(1), tuple(float(m.group(i)) for i in (2, 3, 4))
        if key in ("position", "orientation"):
            out[key] = v
        elif key.startswith("angle("):
            parts = [p.strip() for p in key[6:-1].split(",")]
            out["angles"][".".join(parts) if len(parts) == 2 else parts[0]] = v
        else:
            digit = re.split(r"[.,]", key[4:-1])[0].replace("small", "little")
            out["tips"][f"{digit}_tip"] = v
    return out


# --------------------------------------------------------------------------------------------------
# Figure 11


def test_figure11_reproduces_every_printed_number():
    fig = figure11()
    assert set(fig["angles"]) == set(ANGLE_NAMES)
    p = P.pose("figure11-N", subject_from_size())
    assert len(p) == 1
    assert tuple(p.position[0]) == fig["position"]
    assert tuple(p.orientation[0]) == fig["orientation"]
    for name, v in fig["angles"].items():
        assert tuple(p.angles[0, ANGLE_INDEX[name]]) == v, name
    # the tips are the paper's own model's (its segment lengths are unknown): kept as printed
    assert {k: tuple(v) for k, v in P.FIGURE11_N["tips"].items()} == fig["tips"]


def test_figure11_breaks_exactly_constraint2_and_the_thumb_couplings():
    fig = figure11()
    a = fig["angles"]
    v = C.violations(P.pose("figure11-N").angles)
    broken = {k for k, x in v.items() if x[0] > 1e-9}
    assert broken == {"2", "thumb"}
    # constraint 2 (DIP = 2/3 PIP): Figure 11 uses 0.75; the worst finger is off by 7.5 degrees
    c2 = max(abs(a[f"{f}.DIP"][0] - 2 / 3 * a[f"{f}.PIP"][0]) for f in FINGERS)
    assert c2 == pytest.approx(7.5)
    assert v["2"][0] == pytest.approx(c2)
    for f in FINGERS:
        assert a[f"{f}.DIP"][0] == pytest.approx(0.75 * a[f"{f}.PIP"][0])
    assert (
        C.violations(P.pose("figure11-N").angles, C.default_table().with_ratio(0.75))["2"][0] < 1e-9
    )
    # the thumb couplings MP.x = 2 (W1.x - 30), MP.y = 1.4 W1.z, both broken
    ex = abs(a["thumb.MP"][0] - 2 * (a["thumb.W1"][0] - 30))
    ey = abs(a["thumb.MP"][1] - 1.4 * a["thumb.W1"][2])
    assert min(ex, ey) > 10
    assert v["thumb"][0] == pytest.approx(max(ex, ey))
    # and the mounting is Figure 11's thumb.W: the default subject's
    assert subject_from_size().thumb_mount == pytest.approx(a["thumb.W"])
    assert "0.75" in P.describe("figure11-N")


# --------------------------------------------------------------------------------------------------
# The other named poses


STATIC = [n for n in P.names() if n not in P.MOTIONS and n != "figure11-N"]

#: Fingers straight at the PIP/DIP (tip-to-MP distance is the finger's length), per ASL letter.
EXTENDED = {
    "open": set(FINGERS),
    "fist": set(),
    "asl-A": set(),
    "asl-B": set(FINGERS),
    "asl-C": set(),
    "asl-D": {"index"},
    "asl-E": set(),
    "asl-F": {"middle", "ring", "little"},
    "asl-G": {"index"},
    "asl-H": {"index", "middle"},
    "asl-I": {"little"},
    "asl-K": {"index", "middle"},
    "asl-L": {"index"},
    "asl-M": set(),
    "asl-N": set(),
    "asl-O": set(),
    "asl-P": {"index", "middle"},
    "asl-Q": {"index"},
    "asl-R": {"index", "middle"},
    "asl-S": set(),
    "asl-T": set(),
    "asl-U": {"index", "middle"},
    "asl-V": {"index", "middle"},
    "asl-W": {"index", "middle", "ring"},
    "asl-X": set(),
    "asl-Y": {"little"},
}


def test_the_names_are_the_contract():
    names = P.names()
    letters = [chr(c) for c in range(ord("A"), ord("Z") + 1)]
    assert {"open", "fist", "figure11-N"} <= set(names)
    assert {f"asl-{c}" for c in letters} <= set(names)
    assert set(P.MOTIONS) == {"asl-J", "asl-Z"}
    assert set(STATIC) == set(EXTENDED)
    assert len(set(names)) == len(names)
    for n in names:
        assert P.describe(n)
    with pytest.raises(InputError, match="unknown pose 'asl-Ä'"):
        P.pose("asl-Ä")


@pytest.mark.parametrize("side", ["right", "left"])
def test_every_other_named_pose_is_feasible(side):
    s = subject_from_size(side=side)
    s = dataclasses.replace(s, thumb_mount=(0.0, 0.0, -20.0))  # the subject's own mounting is used
    a = np.concatenate([P.pose(n, s).angles for n in STATIC])
    assert C.is_feasible(a, subject=s, tol=1e-9).all(), C.report(a, subject=s)
    assert np.allclose(a[:, ANGLE_INDEX["thumb.W"]], s.thumb_mount)


def test_named_poses_are_all_different():
    s = subject_from_size()
    keys = {}
    for n in STATIC:
        p = P.pose(n, s)
        keys[n] = np.concatenate([p.angles.ravel(), p.orientation.ravel()])
    for i, a in enumerate(STATIC):
        for b in STATIC[i + 1 :]:
            assert np.abs(keys[a] - keys[b]).max() > 1.0, (a, b)


@pytest.mark.parametrize("name", STATIC)
def test_named_pose_shows_its_fingers(name):
    s = subject_from_size()
    j = forward(s, P.pose(name, s)).joints[0]
    straight = set()
    for f in FINGERS:
        reach = np.linalg.norm(j[JOINT_INDEX[f"{f}_tip"]] - j[JOINT_INDEX[f"{f}_mp"]])
        if reach > 0.97 * sum(s.digits[f].lengths):
            straight.add(f)
    assert straight == EXTENDED[name]


def test_fist_closes_and_open_opens():
    s = subject_from_size()
    tips = [JOINT_INDEX[f"{f}_tip"] for f in FINGERS]
    fist = forward(s, P.pose("fist", s)).joints[0]
    opened = forward(s, P.pose("open", s)).joints[0]
    # the fist's fingertips come back to the palm, in front of it (+z palmar)
    assert np.all(fist[tips, 1] < fist[JOINT_INDEX["middle_mp"], 1] + 10)
    assert np.all(fist[tips, 2] > 15)
    assert fist[JOINT_INDEX["thumb_tip"], 2] > 20, "the thumb wraps over the front"
    # the open hand's fingers lie straight in the palm plane
    assert np.allclose(opened[tips, 2], 0.0)
    assert np.all(opened[tips, 1] > opened[JOINT_INDEX["middle_mp"], 1] + 50)


# --------------------------------------------------------------------------------------------------
# Motions and fingerspelling


def test_j_motion():
    s = subject_from_size()
    m = P.motion("asl-J", 40, s)
    i = P.pose("asl-I", s)
    assert len(m) == 40
    assert np.array_equal(m.angles, np.repeat(i.angles, 40, axis=0)), "the I hand throughout"
    assert C.is_feasible(m.angles).all()
    assert np.allclose(m.position[0], 0) and np.allclose(m.orientation[0], i.orientation[0])
    tip = forward(s, m).joints[:, JOINT_INDEX["little_tip"]]
    # a J: the little finger draws a stroke, then hooks while the hand turns about its long axis
    assert np.ptp(tip[:, 1]) > 40
    assert abs(m.orientation[-1, 1] - m.orientation[0, 1]) > 60
    assert np.abs(np.diff(m.position, axis=0)).max() < 5, "smooth: a few mm per frame"


def test_z_motion_traces_a_z():
    s = subject_from_size()
    m = P.motion("asl-Z", 31, s)
    assert np.array_equal(m.angles, np.repeat(P.pose("asl-D", s).angles, 31, axis=0))
    tip = forward(s, m).joints[:, JOINT_INDEX["index_tip"]]
    rel = tip - tip[0]
    c = rel[[0, 10, 20, 30], :2]  # the corners, a third of the way each
    # stroke 1 goes across, stroke 2 back diagonally, stroke 3 across again, in one plane
    assert abs(c[1, 0] - c[0, 0]) > 40 and abs(c[1, 1] - c[0, 1]) < 1
    assert np.sign(c[2, 0] - c[1, 0]) == -np.sign(c[1, 0] - c[0, 0]) and abs(c[2, 1] - c[1, 1]) > 40
    assert np.allclose(c[3] - c[2], c[1] - c[0])
    assert np.allclose(rel[:, 2], 0)
    with pytest.raises(InputError, match="unknown motion"):
        P.motion("asl-Q", 10)
    assert len(P.motion("asl-Z", 0)) == 1


def test_motion_as_a_pose_is_its_first_frame():
    assert np.array_equal(P.pose("asl-J").angles, P.motion("asl-J", 5).angles[:1])


def test_spell_a_word():
    s = subject_from_size()
    hold, move = 3, 4
    w = P.spell("hi j", s, hold=hold, move=move)
    assert len(w) == hold + move + hold + move + 2 * hold  # H, I, then J (a motion of 2 x hold)
    assert C.is_feasible(w.angles, subject=s, tol=1e-9).all()
    assert np.allclose(w.angles[:hold], P.pose("asl-H", s).angles)
    assert np.allclose(w.angles[hold + move : 2 * hold + move], P.pose("asl-I", s).angles)
    # the transition eases: every step smaller than the jump from H to I
    jump = np.abs(P.pose("asl-I", s).angles - P.pose("asl-H", s).angles).max()
    steps = np.abs(np.diff(w.angles[: 2 * hold + move], axis=0)).max(axis=(1, 2))
    assert steps.max() < 0.6 * jump
    with pytest.raises(InputError, match="empty"):
        P.spell("  ")
    with pytest.raises(InputError, match="'1'"):
        P.spell("a1")
