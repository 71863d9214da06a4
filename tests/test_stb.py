"""Real data: STB B1Counting labels (tests/data/stb-B1Counting-stereo, first 300 frames) -> our joints,
a subject measured from them, and the fast fit of the 7 characteristic points checked on the 14
joints that were not goals.  bench/bench_stb.py runs all 1500 frames and writes docs/bench/stb.md."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from handcapture.errors import InputError
from handcapture.fit import fit_take
from handcapture.hand.measure import hand_frames, subject_from_joints
from handcapture.hand.model import (
    FINGERS,
    JOINT_INDEX,
    JOINT_NAMES,
    POINT_NAMES,
    Pose,
    forward,
)
from handcapture.io import stb
from handcapture.io.files import read_subject

CSV = "stb-B1Counting-stereo/B1Counting_BB_joints_mm_first300.csv"
OTHERS = [n for n in JOINT_NAMES if n not in POINT_NAMES]  # the 14 joints that are not goals


@pytest.fixture(scope="module")
def take(data_dir):
    return stb.read_stb_csv(data_dir / CSV)


@pytest.fixture(scope="module")
def joints(take):
    return stb.joints_from_stb(take.labels)


def _chain(d):
    names = (
        ("thumb_cmc", "thumb_mp", "thumb_ip", "thumb_tip")
        if d == "thumb"
        else tuple(f"{d}_{k}" for k in ("mp", "pip", "dip", "tip"))
    )
    return [JOINT_INDEX[n] for n in names]


def test_read(take, data_dir):
    assert len(take) == 300 and take.frames.tolist() == list(range(300))
    assert take.labels.shape == (300, 21, 3)
    assert np.all(take.labels[..., 2] > 300), "in front of the camera (z forward, mm)"
    assert len(stb.read_stb_csv(data_dir / CSV, max_frames=7)) == 7


def test_mapping_onto_our_joints(take, joints):
    # every label lands on one of our joints, the derived wrist on the 21st
    assert sorted(stb.JOINT_FROM_STB) == sorted(n for n in JOINT_NAMES if n != "wrist")
    assert sorted(stb.JOINT_FROM_STB.values()) == sorted(
        n for n in stb.STB_NAMES if n != "palm_center"
    )
    lengths = {d: np.linalg.norm(np.diff(joints[:, _chain(d)], axis=1), axis=2) for d in FINGERS}
    lengths["thumb"] = np.linalg.norm(np.diff(joints[:, _chain("thumb")], axis=1), axis=2)
    # the STB skeleton is fixed (SOURCE.txt: middle 40/25/21, thumb 30/28/26 mm): mapped in order
    for d, want in (("middle", (40, 25, 21)), ("index", (34, 22, 20)), ("thumb", (30, 28, 26))):
        assert np.allclose(lengths[d], want, atol=0.01), d


def test_wrist_lies_on_the_hand_axis(take, joints):
    lab = take.labels
    hl = stb.hand_length_from_labels(lab)
    assert 140 < hl < 175
    w = joints[:, JOINT_INDEX["wrist"]]
    mcp = joints[:, JOINT_INDEX["middle_mp"]]
    # Buchholz distance from the middle MP, in the palm plane
    assert np.allclose(np.linalg.norm(w - mcp, axis=1), 0.446 * hl, rtol=1e-3)
    n = stb.palm_frames(lab)[:, :, 2]
    assert np.abs(np.einsum("fi,fi->f", w - mcp, n)).max() < 1e-6
    # proximal of the palm centre, within a finger's width of the palm-centre line
    pc = lab[:, stb.STB_INDEX["palm_center"]]
    plain = stb.wrist_from_palm(lab, method="palm-line")
    assert np.allclose(np.linalg.norm(plain - mcp, axis=1), 0.446 * hl)
    assert np.all(np.linalg.norm(w - pc, axis=1) < np.linalg.norm(w - mcp, axis=1))
    assert 3 < np.linalg.norm(w - plain, axis=1).mean() < 20
    # and finger III now runs along the hand's axis (Postulate 2), as the paper's model needs
    r = hand_frames(joints, stb.SIDE)
    p1 = joints[:, JOINT_INDEX["middle_pip"]] - mcp
    loc = np.einsum("fji,fj->fi", r, p1)
    straight = np.hypot(loc[:, 0], loc[:, 1]) > 0.5 * np.linalg.norm(p1, axis=1)
    splay = np.degrees(np.arctan2(loc[straight, 0], loc[straight, 1]))
    assert abs(np.median(splay)) < 1.0
    rm = stb.wrist_from_palm(lab, method="ring-midpoint")
    assert np.allclose(rm, 2 * pc - lab[:, stb.STB_INDEX["ring_mcp"]])
    with pytest.raises(InputError, match="wrist method"):
        stb.wrist_from_palm(lab, method="guess")


def test_it_is_a_left_hand(joints):
    """Fingers flex palmar (+z of the hand frame) only when the labels are read as a left hand."""
    for side, sign in (("left", 1), ("right", -1)):
        r = hand_frames(joints, side)
        loc = np.einsum("fji,fkj->fki", r, joints - joints[:, :1])
        for f in ("index", "middle", "ring", "little"):
            tip = loc[:, JOINT_INDEX[f"{f}_tip"], 2]
            bent = np.abs(tip) > 20
            assert bent.sum() > 10, f
            assert np.mean(np.sign(tip[bent]) == sign) > 0.95, (side, f)


def test_subject_from_labels_cli(cli, tmp_path, joints):
    src = tmp_path / "stb_joints.json"
    frames = [
        {
            "frame": i,
            "joints": {
                n: [round(float(x), 4) for x in joints[i, k]] for k, n in enumerate(JOINT_NAMES)
            },
        }
        for i in range(0, 300, 10)
    ]
    src.write_text(json.dumps({"frames": frames}))
    out = tmp_path / "stb.toml"
    status, _, err = cli("subject", "--joints", src, "--side", "left", "-o", out)
    assert status == 0, err
    s = read_subject(out)
    ref = subject_from_joints(joints[::10], "left")
    assert s.side == "left" and s.length_mm == pytest.approx(ref.length_mm, abs=1e-3)
    for d in ref.digits:
        assert np.allclose(s.digits[d].lengths, ref.digits[d].lengths, atol=1e-3)
        assert np.allclose(s.digits[d].base, ref.digits[d].base, atol=1e-3)
    assert np.allclose(s.digits["middle"].lengths, (40, 25, 21), atol=1e-3)
    # the measured palm is the labels' palm: MPs exactly where STB puts them
    rest = forward(ref, Pose.zeros(1, ref)).joints[0]
    mp = [JOINT_INDEX[f"{f}_mp"] for f in ("index", "middle", "ring", "little")]
    d_rest = np.linalg.norm(rest[mp][:, None] - rest[mp][None], axis=2)
    d_lab = np.linalg.norm(joints[0, mp][:, None] - joints[0, mp][None], axis=2)
    assert np.allclose(d_rest, d_lab, atol=1e-6)


def test_fit_recovers_the_joints_that_were_not_goals(joints):
    frames = np.arange(0, 300, 10)  # 30 frames across the subset
    j = joints[frames]
    s = subject_from_joints(joints, stb.SIDE)
    s = dataclasses.replace(
        s, marker_offsets={k: (0.0, 0.0, 0.0) for k in POINT_NAMES}
    )  # joint centres
    goals = j[:, [JOINT_INDEX[n] for n in POINT_NAMES]]
    res = fit_take(s, goals, method="fast")
    assert res.status == ["ok"] * len(frames)
    err = np.linalg.norm(res.kin.joints - j, axis=2)
    others = err[:, [JOINT_INDEX[n] for n in OTHERS]]
    # loose bounds (the all-frames numbers are in docs/bench/stb.md)
    assert others.mean() < 8.0, others.mean(axis=0).round(1)
    assert np.median(others) < 6.0
    assert np.all(np.median(others, axis=0) < 16.0), dict(
        zip(OTHERS, np.median(others, axis=0).round(1))
    )
    assert np.median(res.residual_mm[:, POINT_NAMES.index("wrist")]) < 2.0
    assert np.median(res.er) < 0.03  # the paper reports ER(7) 0.023 on average
    # better than no fit of the fingers at all: the measured hand, open, on the fitted palm
    flat = res.pose.copy()
    flat.angles[:] = 0.0
    flat.angles[:, 0] = s.thumb_mount
    base = np.linalg.norm(forward(s, flat).joints - j, axis=2)[:, [JOINT_INDEX[n] for n in OTHERS]]
    assert others.mean() < 0.6 * base.mean()


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("frame,x\n0,1\n", "line 1: not an STB joints CSV"),
        ("{header}\n0," + ",".join(["1"] * 62) + "\n", "line 2: expected 64 values, got 63"),
        ("{header}\n0," + ",".join(["1"] * 62) + ",a\n", "line 2: not a number"),
        ("{header}\n0," + ",".join(["1"] * 62) + ",nan\n", "line 2: a value is not finite"),
        ("{header}\n", "no frames"),
    ],
)
def test_bad_csv(tmp_path, data_dir, text, pattern):
    header = (data_dir / CSV).read_text().splitlines()[0]
    f = tmp_path / "bad.csv"
    f.write_text(text.replace("{header}", header))
    with pytest.raises(InputError, match=pattern) as e:
        stb.read_stb_csv(f)
    assert str(e.value).startswith(str(f))
    with pytest.raises(InputError, match="no such file"):
        stb.read_stb_csv(tmp_path / "none.csv")
