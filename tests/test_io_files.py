"""Points, track and subject files (handcapture.io.files, io.atomic): round trips, determinism,
atomic writes and one-line errors that name the file, frame and key."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

from handcapture.errors import InputError
from handcapture.hand import poses as P
from handcapture.hand.model import ANGLE_NAMES, JOINT_NAMES, POINT_NAMES, forward, subject_from_size
from handcapture.io.atomic import atomic_path, check_writable, read_json, write_json
from handcapture.io.files import (
    PointsTake,
    read_points,
    read_subject,
    read_track,
    subject_toml,
    track_dict,
    write_points,
    write_subject,
    write_track,
)


def _points_doc(frames: list[dict], **top) -> dict:
    return {"format": "handcapture.points/1", "units": "mm", "fps": 30, **top, "frames": frames}


def _write(path, obj) -> str:
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj), encoding="utf-8")
    return str(path)


def _one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    return msg


# --------------------------------------------------------------------------------------------------
# Points files


def test_points_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    goals = rng.uniform(-300, 300, size=(4, 7, 3)).round(4)
    goals[1, 3] = np.nan  # a point that was not seen
    conf = np.full((4, 7), np.nan)
    conf[2] = rng.uniform(0, 1, 7).round(4)
    take = PointsTake(np.array([3, 4, 7, 8]), goals, conf, fps=25.0)
    out = tmp_path / "p.json"
    write_points(out, take)
    doc = json.loads(out.read_text())
    assert doc["format"] == "handcapture.points/1" and doc["units"] == "mm"
    assert doc["frames"][1]["points"][POINT_NAMES[3]] is None, "unseen is null, never made up"
    back = read_points(out)
    assert back.frames.tolist() == [3, 4, 7, 8] and back.fps == 25.0
    assert np.array_equal(np.isnan(back.goals), np.isnan(goals))
    assert np.allclose(back.goals, goals, equal_nan=True)
    assert np.allclose(back.confidence, conf, equal_nan=True)
    # deterministic: the same take writes the same bytes
    out2 = tmp_path / "p2.json"
    write_points(out2, back)
    assert out2.read_bytes() == out.read_bytes()


def test_points_defaults_and_missing_points(tmp_path):
    f = _write(
        tmp_path / "p.json",
        {"frames": [{"points": {"wrist": [1, 2, 3]}}, {"points": {"wrist": None}}]},
    )
    t = read_points(f)
    assert t.frames.tolist() == [1, 2] and t.fps == 30.0
    assert np.allclose(t.goals[0, 0], [1, 2, 3]) and np.isnan(t.goals[0, 1:]).all()
    assert np.isnan(t.goals[1]).all()


GOOD = {"wrist": [0, 0, 0], "thumb_tip": [1, 2, 3]}

BAD_POINTS = [
    # (file text or object, pattern the message must contain after the file name)
    ("{not json", r"not valid JSON \(line 1"),
    ("[1, 2]", "expected a JSON object"),
    ({"format": "handcapture.points/1"}, "frames: missing 'frames'"),
    ({"frames": {"1": {}}}, "frames: missing 'frames'"),
    (
        _points_doc([{"frame": 1, "points": {"wrist": [1, 2]}}]),
        "frame 1, wrist: expected three numbers",
    ),
    (
        _points_doc(
            [{"frame": 1, "points": GOOD}, {"frame": 2, "points": {"index_tip": ["1", 2, 3]}}]
        ),
        "frame 2, index_tip: expected three numbers",
    ),
    (
        _points_doc([{"frame": 5, "points": {"wrist": [True, 1, 2]}}]),
        "frame 5, wrist: expected three numbers",
    ),
    (
        '{"frames": [{"frame": 1, "points": {"wrist": [0, 0, 0]}}, {"frame": 2, "points": {"ring_tip": [1, NaN, 3]}}]}',
        "frame 2, ring_tip: expected three finite numbers",
    ),
    (
        '{"frames": [{"frame": 9, "points": {"little_mp": [1e400, 0, 3]}}]}',
        "frame 9, little_mp: expected three finite",
    ),
    (
        '{"frames": [{"frame": 9, "points": {"wrist": Infinity}}]}',
        "frame 9, wrist: expected three numbers",
    ),
    (
        _points_doc([{"frame": 1, "points": {"pinky_tip": [1, 2, 3]}}]),
        "frame 1: unknown point 'pinky_tip'",
    ),
    (
        _points_doc([{"frame": 1, "points": GOOD}, {"frame": 1, "points": GOOD}]),
        "frame 1: duplicate frame number",
    ),
    (
        _points_doc([{"frame": "2", "points": GOOD}]),
        r"frames\[0\]\.frame: frame number must be an integer",
    ),
    (_points_doc([{"frame": 1}]), "frame 1: missing 'points'"),
    (
        _points_doc([{"frame": 1, "points": GOOD, "confidence": {"wrist": 1.5}}]),
        r"frame 1, wrist: confidence must be in \[0, 1\]",
    ),
    (
        '{"frames": [{"frame": 3, "points": {}, "confidence": {"wrist": NaN}}]}',
        r"frame 3, wrist: confidence must be in \[0, 1\]",
    ),
    (_points_doc([], format="handcapture.track/1"), "format: format is 'handcapture.track/1'"),
    (_points_doc([], fps=-1), "fps: fps must be a positive number"),
    ('{"fps": NaN, "frames": []}', "fps: fps must be a positive number"),
]


@pytest.mark.parametrize(("content", "pattern"), BAD_POINTS)
def test_points_bad_input_names_file_frame_and_key(tmp_path, content, pattern):
    f = _write(tmp_path / "take_points.json", content)
    with pytest.raises(InputError) as e:
        read_points(f)
    msg = _one_line(e)
    assert msg.startswith(f"{f}: "), msg
    assert re.search(pattern, msg), msg


def test_points_file_problems(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_points(tmp_path / "nope.json")
    with pytest.raises(InputError, match="is a folder"):
        read_points(tmp_path)
    (tmp_path / "latin1.json").write_bytes(b'{"frames": [], "x": "\xe9"}')
    with pytest.raises(InputError, match="not UTF-8"):
        read_points(tmp_path / "latin1.json")


def test_read_json_rejects_nan_unless_asked(tmp_path):
    f = _write(tmp_path / "a.json", '{"a": NaN}')
    with pytest.raises(InputError, match="a.json: NaN is not a finite number"):
        read_json(f)
    assert np.isnan(read_json(f, allow_nonfinite=True)["a"])


# --------------------------------------------------------------------------------------------------
# Track files


def _track(n: int = 3):
    s = subject_from_size()
    pose = P.motion("asl-Z", n, s)
    kin = forward(s, pose)
    return s, pose, kin


def test_track_round_trip_and_determinism(tmp_path):
    s, pose, kin = _track()
    goals = kin.points.copy()
    goals[1, 2] = np.nan
    d = track_dict(
        s, pose, kin, frames=[10, 11, 12], fps=24, goals=goals, er=np.array([0.0, 0.01, np.nan])
    )
    out = tmp_path / "t.json"
    write_track(out, d)
    doc = json.loads(out.read_text())
    fr = doc["frames"][1]
    assert list(fr["angles"]) == list(ANGLE_NAMES) and list(fr["joints"]) == list(JOINT_NAMES)
    assert fr["goals"][POINT_NAMES[2]] is None and fr["residual_mm"][POINT_NAMES[2]] is None
    assert doc["frames"][2]["er"] is None and doc["subject"]["side"] == "right"
    back = read_track(out)
    assert back.frames.tolist() == [10, 11, 12] and back.fps == 24 and back.status == ["ok"] * 3
    assert np.allclose(back.pose.angles, pose.angles, atol=5e-5)
    assert np.allclose(back.pose.position, pose.position, atol=5e-5)
    out2 = tmp_path / "t2.json"
    write_track(
        out2,
        track_dict(
            s, pose, kin, frames=[10, 11, 12], fps=24, goals=goals, er=np.array([0.0, 0.01, np.nan])
        ),
    )
    assert out2.read_bytes() == out.read_bytes()


@pytest.mark.parametrize(
    ("frame", "pattern"),
    [
        ({"angles": {"index.XP": [0, 0, 0]}}, "frame 1: unknown angle 'index.XP'"),
        ({"angles": {"index.MP": [0, 0]}}, "frame 1, angles.index.MP: expected three numbers"),
        ({"status": "great"}, "frame 1: status must be one of ok, predicted, failed"),
        ({"position": [0, 0, "x"]}, "frame 1, position: expected three numbers"),
        ({"angles": [1, 2, 3]}, "frame 1: 'angles' must be an object"),
    ],
)
def test_track_bad_input(tmp_path, frame, pattern):
    f = _write(
        tmp_path / "t.json", {"format": "handcapture.track/1", "frames": [{"frame": 1, **frame}]}
    )
    with pytest.raises(InputError) as e:
        read_track(f)
    assert _one_line(e).startswith(f"{f}: {pattern}"), str(e.value)


def test_track_needs_frames_and_all_channels_when_asked(tmp_path):
    with pytest.raises(InputError, match="t.json: frames: no frames"):
        read_track(_write(tmp_path / "t.json", {"frames": []}))
    f = _write(
        tmp_path / "t.json",
        {"frames": [{"frame": 4, "position": [0, 0, 0], "orientation": [0, 0, 0]}]},
    )
    assert read_track(f).frames.tolist() == [4], "channels may be left out (rest pose)"
    with pytest.raises(InputError, match="frame 4: missing angle 'thumb.W'"):
        read_track(f, need_all=True)


# --------------------------------------------------------------------------------------------------
# Subject files


def test_subject_round_trip(tmp_path):
    s = subject_from_size(181.5, 79.25, "left")
    out = tmp_path / "s.toml"
    write_subject(out, s, "a comment\non two lines")
    text = out.read_text()
    assert "# a comment" in text and "# on two lines" in text
    back = read_subject(out)
    assert back.side == "left" and back.length_mm == pytest.approx(181.5)
    for d, dig in s.digits.items():
        assert np.allclose(back.digits[d].base, dig.base, atol=1e-4)
        assert np.allclose(back.digits[d].lengths, dig.lengths, atol=1e-4)
        assert np.allclose(back.digits[d].rest, dig.rest, atol=1e-4)
    assert np.allclose(back.thumb_mount, s.thumb_mount, atol=1e-4)
    assert back.marker_offsets.keys() == s.marker_offsets.keys()
    for k, v in s.marker_offsets.items():
        assert np.allclose(back.marker_offsets[k], v), k
    assert subject_toml(back) == subject_toml(read_subject(out))


def test_subject_minimal_file_gets_buchholz(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        '[hand]\nside = "right"\nlength_mm = 200\nbreadth_mm = 90\n[markers]\nwrist = [0, 0, 0]\n'
    )
    s = read_subject(f)
    ref = subject_from_size(200, 90)
    assert s.digits == ref.digits and s.marker_offsets["wrist"] == (0.0, 0.0, 0.0)
    assert s.marker_offsets["thumb_tip"] == ref.marker_offsets["thumb_tip"]


HAND = '[hand]\nside = "right"\nlength_mm = 189\nbreadth_mm = 84\n'

BAD_SUBJECTS = [
    ("[hand\n", "not valid TOML"),
    ("[fingers.index]\nlengths_mm = [40, 25, 20]\n", "hand: missing \\[hand\\] section"),
    ("[hand]\nlength_mm = 0\nbreadth_mm = 84\n", "hand.length_mm: must be a positive length"),
    ("[hand]\nlength_mm = 189\nbreadth_mm = -84\n", "hand.breadth_mm: must be a positive length"),
    (
        '[hand]\nlength_mm = "big"\nbreadth_mm = 84\n',
        "hand.length_mm: expected a number, got 'big'",
    ),
    ("[hand]\nlength_mm = true\nbreadth_mm = 84\n", "hand.length_mm: expected a number"),
    ("[hand]\nlength_mm = 189\n", "hand: needs length_mm and breadth_mm"),
    (
        '[hand]\nside = "middle"\nlength_mm = 189\nbreadth_mm = 84\n',
        "hand.side: side must be 'right' or 'left'",
    ),
    (HAND + "colour = 3\n", "hand: unknown key 'colour'"),
    (HAND + "[fingerz]\n", "unknown section 'fingerz'"),
    (HAND + "[fingers.pinky]\nlengths_mm = [1, 2, 3]\n", "fingers.pinky: unknown finger 'pinky'"),
    (HAND + "[fingers.index]\nlength = [1, 2, 3]\n", "fingers.index: unknown key 'length'"),
    (
        HAND + "[fingers.index]\nlengths_mm = [40, 0, 20]\n",
        r"fingers.index.lengths_mm\[1\]: must be a positive length",
    ),
    (
        HAND + "[fingers.ring]\nlengths_mm = [40, 25]\n",
        "fingers.ring.lengths_mm: expected a list of 3 numbers",
    ),
    (
        HAND + "[fingers.thumb]\nbase_mm = [1, 'a', 3]\n",
        r"fingers.thumb.base_mm\[1\]: expected a number",
    ),
    (HAND + "[fingers]\nindex = 4\n", "fingers.index: must be a table"),
    (HAND + "thumb_mount_deg = [0, 0]\n", "hand.thumb_mount_deg: expected a list of 3 numbers"),
    (HAND + "[markers]\nknuckle = [0, 0, 0]\n", "markers: unknown marker 'knuckle'"),
    (HAND + "[markers]\nwrist = [0, 0, -150]\n", "markers.wrist: marker offset over 100 mm"),
    (HAND + "[markers]\nwrist = 5\n", "markers.wrist: expected a list of 3 numbers"),
]


@pytest.mark.parametrize(("text", "pattern"), BAD_SUBJECTS)
def test_subject_bad_input_names_file_and_key(tmp_path, text, pattern):
    f = tmp_path / "me.toml"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as e:
        read_subject(f)
    msg = _one_line(e)
    assert msg.startswith(f"{f}: ") and re.search(pattern, msg), msg


def test_subject_file_missing(tmp_path):
    with pytest.raises(InputError, match="nope.toml: no such file"):
        read_subject(tmp_path / "nope.toml")


# --------------------------------------------------------------------------------------------------
# Atomic writes


def test_atomic_write_leaves_nothing_half_written(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("the user's file")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("cancelled half-way")
    assert target.read_text() == "the user's file"
    assert os.listdir(tmp_path) == ["out.json"], "no temporary file is left behind"
    # a value JSON cannot hold fails before anything is opened
    with pytest.raises(TypeError):
        write_json(target, {"a": object()})
    assert target.read_text() == "the user's file"
    write_json(target, {"a": [np.float64(1.5), float("nan")], "b": np.arange(2)})
    assert json.loads(target.read_text()) == {"a": [1.5, None], "b": [0, 1]}


def test_check_writable(tmp_path):
    with pytest.raises(InputError, match="folder does not exist"):
        check_writable(tmp_path / "no" / "out.json")
    with pytest.raises(InputError, match="is a folder"):
        check_writable(tmp_path)
    assert check_writable(tmp_path / "ok.json") == tmp_path / "ok.json"
