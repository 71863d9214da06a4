"""`handcapture poses`, `pose` and `subject` through the CLI (the `cli` fixture runs main() in-process):
exit 0 and the files written; bad input exits 2 with one line on stderr and no output."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat
import subprocess

import numpy as np
import pytest
from test_poses import figure11

from handcapture.hand import constraints as C
from handcapture.hand import poses as P
from handcapture.hand.model import ANGLE_INDEX, ANGLE_NAMES, JOINT_NAMES, forward, subject_from_size
from handcapture.io.files import read_subject, read_track


def _fails(result, *words: str) -> str:
    """Exit 2, exactly one line on stderr (containing `words`), nothing on stdout."""
    status, out, err = result
    assert status == 2, (status, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# --------------------------------------------------------------------------------------------------
# poses


def test_poses_lists_every_named_pose(cli):
    status, out, err = cli("poses")
    assert status == 0
    listed = [line.split()[0] for line in out.splitlines()]
    assert listed == P.names()
    status, out, _ = cli("poses", "--json")
    assert status == 0
    rows = json.loads(out)
    assert [r["name"] for r in rows] == P.names() and all(r["description"] for r in rows)


# --------------------------------------------------------------------------------------------------
# pose


def test_pose_figure11(cli, tmp_path):
    out = tmp_path / "n.json"
    status, _, err = cli("pose", "--pose", "figure11-N", "-o", out)
    assert status == 0, err
    d = json.loads(out.read_text())
    assert d["format"] == "handcapture.track/1" and d["pose"] == "figure11-N"
    fr = d["frames"][0]
    fig = figure11()
    # the paper's numbers as printed (track files keep 4 decimals)
    assert np.allclose(fr["position"], fig["position"], atol=5e-5, rtol=0)
    assert np.allclose(fr["orientation"], fig["orientation"], atol=5e-5, rtol=0)
    for name, v in fig["angles"].items():
        assert np.allclose(fr["angles"][name], v, atol=5e-5, rtol=0), name
    # shown as printed, not projected: its broken constraints are listed
    assert set(fr["constraints"]) == {"2", "thumb"} and fr["constraints"]["2"] == pytest.approx(7.5)
    assert list(fr["joints"]) == list(JOINT_NAMES) and fr["er"] == 0.0


@pytest.mark.parametrize("name", ["open", "fist", "asl-W"])
def test_pose_named_matches_forward_kinematics(cli, tmp_path, name):
    out = tmp_path / "p.json"
    assert cli("pose", "--pose", name, "-o", out)[0] == 0
    fr = json.loads(out.read_text())["frames"][0]
    s = subject_from_size()
    kin = forward(s, P.pose(name, s))
    got = np.array([fr["joints"][n] for n in JOINT_NAMES])
    assert np.allclose(got, kin.joints[0], atol=1e-4)
    assert fr["constraints"] == {}


def test_pose_motion_frames_and_left_subject(cli, tmp_path):
    subj = tmp_path / "me.toml"
    assert (
        cli("subject", "--hand-length", 170, "--hand-breadth", 76, "--side", "left", "-o", subj)[0]
        == 0
    )
    out = tmp_path / "z.json"
    status, _, err = cli(
        "pose", "--pose", "asl-Z", "--frames", 12, "--fps", 24, "--subject", subj, "-o", out
    )
    assert status == 0, err
    t = read_track(out)
    assert len(t.frames) == 12 and t.fps == 24 and t.subject["side"] == "left"
    assert t.subject["length_mm"] == pytest.approx(170)


def test_pose_from_angles_projects_and_says_so(cli, tmp_path):
    src = tmp_path / "in.json"
    ang = {n: [0.0, 0.0, 0.0] for n in ANGLE_NAMES}
    ang["thumb.W"] = list(subject_from_size().thumb_mount)
    ang["thumb.W1"] = [30.0, 0.0, 0.0]
    frames = [
        {"frame": 1, "position": [1, 2, 3], "orientation": [0, 0, 0], "angles": ang},
        {
            "frame": 2,
            "position": [0, 0, 0],
            "orientation": [0, 0, 0],
            "angles": ang | {"index.PIP": [60.0, 0.0, 5.0]},  # PIP z is no DOF, DIP must follow
        },
    ]
    src.write_text(json.dumps({"format": "handcapture.track/1", "fps": 60, "frames": frames}))
    out = tmp_path / "out.json"
    status, _, err = cli("pose", "--angles", src, "-o", out)
    assert status == 0, err
    assert "1 of 2 frames were outside the constraints" in err
    t = read_track(out)
    assert t.fps == 60 and t.frames.tolist() == [1, 2]
    assert C.is_feasible(t.pose.angles, tol=1e-3).all()
    assert np.allclose(t.pose.angles[1, ANGLE_INDEX["index.PIP"]], [60, 0, 0])
    assert t.pose.angles[1, ANGLE_INDEX["index.DIP"], 0] == pytest.approx(40.0, abs=1e-4)
    assert np.allclose(t.pose.position[0], [1, 2, 3])
    # the output is a valid --angles input: feeding it back changes nothing
    out2 = tmp_path / "again.json"
    status, _, err = cli("pose", "--angles", out, "-o", out2)
    assert status == 0 and "outside" not in err


def test_pose_dip_ratio(cli, tmp_path):
    out = tmp_path / "n.json"
    assert cli("pose", "--pose", "figure11-N", "--dip-ratio", 0.75, "-o", out)[0] == 0
    assert set(json.loads(out.read_text())["frames"][0]["constraints"]) == {"thumb"}
    o2 = tmp_path / "f.json"
    assert cli("pose", "--pose", "fist", "--dip-ratio", 0.75, "-o", o2)[0] == 0
    fr = json.loads(o2.read_text())["frames"][0]["angles"]
    assert fr["ring.DIP"][0] == pytest.approx(0.75 * fr["ring.PIP"][0], abs=1e-3)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--pose", "asl-Ä"), ("unknown pose 'asl-Ä'",)),
        (("--pose", "fist", "--frames", "5"), ("--frames is for motions",)),
        (("--pose", "asl-J", "--frames", "0"), ("--frames must be at least 1",)),
        (("--pose", "fist", "--dip-ratio", "3"), ("--dip-ratio must be between",)),
        (("--pose", "fist", "--subject", "NOFILE.toml"), ("NOFILE.toml", "no such file")),
        (("--angles", "NOFILE.json"), ("NOFILE.json", "no such file")),
        (("--pose", "fist", "--angles", "x.json"), ("not allowed with",)),
        (("--pose", "fist", "--side", "middle"), ("invalid choice",)),
        (("--pose",), ("expected one argument",)),
    ],
)
def test_pose_bad_input(cli, tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    _fails(cli("pose", *args, "-o", "out.json"), *words)
    assert not (tmp_path / "out.json").exists()


def test_pose_bad_angles_file_names_the_frame(cli, tmp_path):
    src = tmp_path / "in.json"
    src.write_text(json.dumps({"frames": [{"frame": 7, "angles": {"index.MP": [0, "a", 0]}}]}))
    out = tmp_path / "out.json"
    line = _fails(cli("pose", "--angles", src, "-o", out), str(src), "frame 7", "index.MP")
    assert line.startswith("handcapture pose: error:")
    assert not out.exists()


def test_failed_run_keeps_the_existing_output(cli, tmp_path):
    out = tmp_path / "out.json"
    out.write_text("precious")
    _fails(cli("pose", "--pose", "nope", "-o", out), "unknown pose")
    assert out.read_text() == "precious"
    assert os.listdir(tmp_path) == ["out.json"]


def test_output_folder_missing_or_a_folder(cli, tmp_path):
    _fails(
        cli("pose", "--pose", "fist", "-o", tmp_path / "no" / "out.json"), "folder does not exist"
    )
    _fails(cli("pose", "--pose", "fist", "-o", tmp_path), "is a folder")


@contextlib.contextmanager
def _read_only_folder(path):
    """Make `path` unwritable, even for root (chattr +i), and restore it afterwards."""
    path.mkdir()
    os.chmod(path, stat.S_IRUSR | stat.S_IXUSR)
    immutable = False
    try:
        if os.access(path, os.W_OK):  # root ignores permission bits
            chattr = shutil.which("chattr")
            if (
                chattr
                and subprocess.run([chattr, "+i", str(path)], capture_output=True).returncode == 0
            ):
                immutable = True
        if os.access(path, os.W_OK):
            pytest.skip("cannot make a read-only folder here (root without chattr +i)")
        yield path
    finally:
        if immutable:
            subprocess.run([shutil.which("chattr"), "-i", str(path)], check=True)
        os.chmod(path, stat.S_IRWXU)


@pytest.mark.parametrize(
    "argv",
    [
        ("pose", "--pose", "fist"),
        ("subject", "--hand-length", "180", "--hand-breadth", "80"),
    ],
)
def test_read_only_output_folder(cli, tmp_path, argv):
    with _read_only_folder(tmp_path / "ro") as ro:
        _fails(cli(*argv, "-o", ro / "out.json"), "not writable")
        assert os.listdir(ro) == []


# --------------------------------------------------------------------------------------------------
# subject


def test_subject_from_size(cli, tmp_path):
    out = tmp_path / "s.toml"
    status, _, err = cli("subject", "--hand-length", 181, "--hand-breadth", 80, "-o", out)
    assert status == 0, err
    s = read_subject(out)
    ref = subject_from_size(181, 80)
    assert s.length_mm == 181 and s.breadth_mm == 80 and s.side == "right"
    for d in ref.digits:
        assert np.allclose(s.digits[d].lengths, ref.digits[d].lengths, atol=1e-4)
    assert "Buchholz" in out.read_text()


def test_subject_from_joints_of_a_track(cli, tmp_path):
    """pose -> track (21 joints) -> subject --joints recovers the hand that made it."""
    made = tmp_path / "made.toml"
    assert (
        cli("subject", "--hand-length", 172, "--hand-breadth", 77, "--side", "left", "-o", made)[0]
        == 0
    )
    track = tmp_path / "j.json"
    assert cli("pose", "--pose", "asl-J", "--frames", 8, "--subject", made, "-o", track)[0] == 0
    out = tmp_path / "measured.toml"
    status, _, err = cli("subject", "--joints", track, "--side", "left", "-o", out)
    assert status == 0, err
    got, want = read_subject(out), read_subject(made)
    assert got.side == "left"
    assert got.length_mm == pytest.approx(172, abs=0.01) and got.breadth_mm == pytest.approx(
        77, abs=0.01
    )
    for d in want.digits:
        assert np.allclose(got.digits[d].lengths, want.digits[d].lengths, atol=1e-3), d
        assert np.allclose(got.digits[d].base, want.digits[d].base, atol=1e-3), d


def _joints_doc(n=1, drop=None, extra=None, bad=None):
    s = subject_from_size()
    j = forward(s, P.pose("open", s)).joints[0]
    fr = {"frame": 3, "joints": {k: list(map(float, v)) for k, v in zip(JOINT_NAMES, j)}}
    if drop:
        del fr["joints"][drop]
    if extra:
        fr["joints"][extra] = [0, 0, 0]
    if bad:
        fr["joints"][bad] = [0, None, 0]
    return {"frames": [fr] * n}


@pytest.mark.parametrize(
    ("doc", "words"),
    [
        ({"frames": []}, ("frames", "non-empty")),
        ({"joints": {}}, ("frames",)),
        (_joints_doc(drop="ring_dip"), ("frame 3", "missing joint 'ring_dip'")),
        (_joints_doc(extra="palm_centre"), ("frame 3", "unknown joint 'palm_centre'")),
        (_joints_doc(bad="index_tip"), ("frame 3, index_tip", "three numbers")),
        ({"frames": [{"frame": 1}]}, ("frame 1", "missing 'joints'")),
        ("NaN", ("frame 3, index_tip", "three finite numbers")),
    ],
)
def test_subject_bad_joints(cli, tmp_path, doc, words):
    src = tmp_path / "joints.json"
    if doc == "NaN":  # not JSON-standard, but json writes it: named with its frame and joint
        d = _joints_doc()
        d["frames"][0]["joints"]["index_tip"][1] = float("nan")
        src.write_text(json.dumps(d))
    else:
        src.write_text(json.dumps(doc))
    out = tmp_path / "s.toml"
    _fails(cli("subject", "--joints", src, "-o", out), str(src), *words)
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        ((), ("needs --hand-length and --hand-breadth",)),
        (("--hand-length", "180"), ("needs --hand-length and --hand-breadth",)),
        (
            ("--hand-length", "18", "--hand-breadth", "80"),
            ("--hand-length must be between 30 and 400",),
        ),
        (("--hand-length", "180", "--hand-breadth", "-1"), ("--hand-breadth must be between",)),
        (("--hand-length", "big", "--hand-breadth", "80"), ("invalid float value: 'big'",)),
        (("--joints", "x.json", "--hand-length", "180"), ("not both",)),
    ],
)
def test_subject_bad_size(cli, tmp_path, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    _fails(cli("subject", *args, "-o", "s.toml"), *words)
    assert not (tmp_path / "s.toml").exists()


def test_no_command_is_a_usage_error(cli):
    status, _, err = cli()
    assert status == 2 and "usage" in err.lower()
    _fails(cli("nosuchcommand"), "invalid choice")
