"""Bad input, for every command and file format: exit status 2, ONE clear line on stderr naming the
file, frame, camera or key (no traceback), and nothing created or clobbered.

The table runs every case in a folder whose name has spaces and non-ASCII letters, with every
output already present (holding bytes that must survive) and --force where a command would
otherwise refuse to replace it, so that the bad input is what stops the run.  Progress lines
(``track: 1/2 (50%)``) that precede an error found mid-run are allowed; nothing else is.
bake/convert need bpy (.venv's 5.0.1; this is not a test_blender_* file, so it does not run under
4.2).  A few cases also run as subprocesses, where OpenCV's and FFmpeg's own C-level messages
would show.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from handcapture.cli import main
from handcapture.hand.model import JOINT_NAMES

#: Lines a command prints while working (commands/common.progress, convert's progress lines).
_PROGRESS = re.compile(r"^[a-z]+(: [a-z]+ \w+)?: \d+/\d+ \(\d+%\)$")


@dataclasses.dataclass(frozen=True)
class Take:
    """The session's tiny synthetic take and files derived from it (all valid)."""

    dir: Path
    calib: Path
    cam1: Path
    cam2: Path
    truth: Path  # a track file
    points: Path  # a points file

    def views(self) -> list[str]:
        return [f"cam1={self.cam1}", f"cam2={self.cam2}"]


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> Take:
    """2 frames, 2 cameras, 160x120, rendered once with `handcapture synth`."""
    d = tmp_path_factory.mktemp("take") / "take"
    argv = ["synth", "--frames", "2", "--size", "160x120", "--motion", "pose:open", "-o", str(d)]
    with open(os.devnull, "w") as quiet, contextlib.redirect_stderr(quiet):
        assert main(argv) == 0
    return Take(
        d, d / "calib.toml", d / "cam1", d / "cam2", d / "truth.json", d / "truth_points.json"
    )


def _one_error_line(status: int, err: str, command: str) -> str:
    assert status == 2, (status, err)
    assert "Traceback" not in err and "internal error" not in err, err
    lines = [ln for ln in err.strip().splitlines() if not _PROGRESS.match(ln)]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"handcapture {command}: error: "), lines[0]
    return lines[0]


def _snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every file and folder below `folder` (hidden ones too) -> its bytes (None: a folder)."""
    return {
        str(p.relative_to(folder)): (None if p.is_dir() else p.read_bytes())
        for p in sorted(folder.rglob("*"))
    }


# --------------------------------------------------------------------------------------------------
# The table: (command line, words the error line must contain).  `d` is the case's folder (spaces
# and non-ASCII in its name) where bad files are written, `o` the output folder, `t` the take.


def _w(d: Path, name: str, content: str | bytes) -> Path:
    p = d / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    return p


def _points(d: Path, t: Take, edit: Callable[[dict], None], name: str = "pünkte 1.json") -> Path:
    data = json.loads(t.points.read_text())
    edit(data)
    return _w(d, name, json.dumps(data, allow_nan=True))


def _track(d: Path, t: Take, edit: Callable[[dict], None], name: str = "tråck 1.json") -> Path:
    data = json.loads(t.truth.read_text())
    edit(data)
    return _w(d, name, json.dumps(data, allow_nan=True))


def _set(path: list, value) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        obj = data
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value

    return edit


def _calib(d: Path, t: Take, old: str, new: str, name: str = "kalib ✋.toml") -> Path:
    text = t.calib.read_text()
    assert old in text
    return _w(d, name, text.replace(old, new, 1))


def _subject(d: Path, text: str) -> Path:
    return _w(d, "sübject.toml", text)


def _glove(d: Path, text: str) -> Path:
    return _w(d, "glöve.toml", text)


def _images(d: Path, t: Take, name: str, edit: Callable[[Path], None]) -> Path:
    folder = d / name
    shutil.copytree(t.cam1, folder)
    edit(folder)
    return folder


def _truncate(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])


_HAND = '[hand]\nside = "right"\nlength_mm = 189\nbreadth_mm = 84\n'


def _fit(src) -> Callable:
    return lambda d, o, t: ["fit", src(d, t), "-o", o / "o.json"]


def _fit_subject(text: str) -> Callable:
    return lambda d, o, t: ["fit", t.points, "--subject", _subject(d, text), "-o", o / "o.json"]


def _track_cmd(*extra) -> Callable:
    """`track` with the take's calibration and cameras, `extra` replacing parts: a callable
    (d, t) -> [args] is called."""

    def build(d, o, t):
        args = []
        for e in extra:
            args += e(d, t) if callable(e) else [e]
        if "--calib" not in args:
            args = ["--calib", t.calib, *args]
        if not any(str(a).startswith("cam") for a in args):
            args += t.views()
        return ["track", *args, "-o", o / "o.json"]

    return build


def _cam1(src) -> Callable:
    return lambda d, t: [f"cam1={src(d, t)}", f"cam2={t.cam2}"]


def _bake(src, *extra) -> Callable:
    return lambda d, o, t: ["bake", src(d, t), "-o", o / "o.blend", "--force", *extra]


def _convert(*parts) -> Callable:
    def build(d, o, t):
        args = []
        for e in parts:
            args += e(d, t) if callable(e) else [e]
        if "--calib" not in args and "--batch" not in args:
            args = ["--calib", t.calib, *args]
        if "--batch" not in args and not any(str(a).startswith("cam") for a in args):
            args += t.views()
        out = o / "outs" if "--batch" in args else o / "o.blend"
        return ["convert", *args, "-o", out, "--force"]

    return build


def _joints(scale: float = 1.0, same: bool = False) -> Callable:
    def build(d, t):
        data = json.loads(t.truth.read_text())
        fr = data["frames"][0]
        j = {
            k: ([0.0, 0.0, 0.0] if same else [scale * x for x in v])
            for k, v in fr["joints"].items()
        }
        assert set(j) == set(JOINT_NAMES)
        return _w(d, "jöints.json", json.dumps({"frames": [{"frame": 1, "joints": j}]}))

    return build


CASES: dict[str, tuple[Callable, tuple[str, ...]]] = {
    # ---- points files (through fit)
    "points-truncated": (
        _fit(lambda d, t: _w(d, "pünkte.json", t.points.read_text()[:300])),
        ("pünkte.json", "not valid JSON", "line"),
    ),
    "points-empty-file": (_fit(lambda d, t: _w(d, "pünkte.json", "")), ("not valid JSON",)),
    "points-binary": (
        _fit(lambda d, t: _w(d, "pünkte.json", b"\xff\xfe\x00\x01")),
        ("not UTF-8",),
    ),
    "points-not-an-object": (_fit(lambda d, t: _w(d, "pünkte.json", "[1, 2]")), ("JSON object",)),
    "points-nested-too-deep": (
        _fit(lambda d, t: _w(d, "pünkte.json", "[" * 50000 + "]" * 50000)),
        ("nested too deeply",),
    ),
    "points-nan": (
        _fit(
            lambda d, t: _points(d, t, _set(["frames", 1, "points", "wrist"], [float("nan"), 0, 0]))
        ),
        ("frame 2, wrist", "finite"),
    ),
    "points-inf": (
        _fit(
            lambda d, t: _points(d, t, _set(["frames", 0, "points", "ring_tip", 2], float("inf")))
        ),
        ("frame 1, ring_tip", "finite"),
    ),
    "points-huge": (
        _fit(lambda d, t: _points(d, t, _set(["frames", 0, "points", "index_tip"], [1e300, 0, 0]))),
        ("frame 1, index_tip", "1e7"),
    ),
    "points-huge-integer": (
        _fit(
            lambda d, t: _points(d, t, _set(["frames", 0, "points", "index_tip"], [10**400, 0, 0]))
        ),
        ("frame 1, index_tip",),
    ),
    "points-wrong-type": (
        _fit(lambda d, t: _points(d, t, _set(["frames", 0, "points", "wrist"], "here"))),
        ("frame 1, wrist", "three numbers"),
    ),
    "points-unknown-point": (
        _fit(lambda d, t: _points(d, t, _set(["frames", 0, "points", "pinky_tip"], [0, 0, 0]))),
        ("unknown point 'pinky_tip'", "frame 1"),
    ),
    "points-frame-not-integer": (
        _fit(lambda d, t: _points(d, t, _set(["frames", 1, "frame"], "two"))),
        ("frames[1].frame", "integer"),
    ),
    "points-frame-huge": (
        _fit(lambda d, t: _points(d, t, _set(["frames", 1, "frame"], 10**30))),
        ("frames[1].frame", "out of range"),
    ),
    "points-duplicate-frame": (
        _fit(lambda d, t: _points(d, t, _set(["frames", 1, "frame"], 1))),
        ("duplicate frame", "frame 1"),
    ),
    "points-confidence": (
        _fit(lambda d, t: _points(d, t, _set(["frames", 0, "confidence"], {"wrist": 2.0}))),
        ("frame 1, wrist", "confidence"),
    ),
    "points-fps": (_fit(lambda d, t: _points(d, t, _set(["fps"], -30))), ("fps",)),
    "points-units": (
        _fit(lambda d, t: _points(d, t, _set(["units"], "m"))),
        ("units", "'m'", "'mm'"),
    ),
    "points-format": (
        _fit(lambda d, t: _points(d, t, _set(["format"], "handcapture.track/1"))),
        ("format",),
    ),
    "points-no-frames": (_fit(lambda d, t: _points(d, t, _set(["frames"], []))), ("no frames",)),
    "points-missing": (_fit(lambda d, t: d / "nöne.json"), ("nöne.json", "no such file")),
    "points-is-a-folder": (_fit(lambda d, t: d), ("is a folder",)),
    # ---- subject files (through fit)
    "subject-not-toml": (_fit_subject("[hand\nlength_mm = 1"), ("sübject.toml", "not valid TOML")),
    "subject-wrong-type": (
        _fit_subject('[hand]\nlength_mm = "long"\nbreadth_mm = 84\n'),
        ("hand.length_mm", "number"),
    ),
    "subject-nan": (
        _fit_subject("[hand]\nlength_mm = nan\nbreadth_mm = 84\n"),
        ("hand.length_mm",),
    ),
    "subject-huge": (
        _fit_subject("[hand]\nlength_mm = 9999\nbreadth_mm = 84\n"),
        ("hand.length_mm", "between 30 and 400"),
    ),
    "subject-in-metres": (
        _fit_subject("[hand]\nlength_mm = 0.189\nbreadth_mm = 0.084\n"),
        ("hand.length_mm", "in mm"),
    ),
    "subject-unknown-section": (_fit_subject(_HAND + "[wrist]\nx = 1\n"), ("unknown section",)),
    "subject-unknown-key": (
        _fit_subject('[hand]\nlength_mm = 189\nbreadth_mm = 84\ncolour = "red"\n'),
        ("unknown key 'colour'",),
    ),
    "subject-unknown-finger": (
        _fit_subject(_HAND + "[fingers.sixth]\nlengths_mm = [1, 2, 3]\n"),
        ("fingers.sixth", "unknown finger"),
    ),
    "subject-huge-joint": (
        _fit_subject(_HAND + "[fingers.index]\nbase_mm = [1e30, 0, 0]\n"),
        ("fingers.index.base_mm[0]",),
    ),
    "subject-bad-side": (
        _fit_subject('[hand]\nside = "middle"\nlength_mm = 189\nbreadth_mm = 84\n'),
        ("hand.side",),
    ),
    "fit-dip-ratio-nan": (
        lambda d, o, t: ["fit", t.points, "--dip-ratio", "nan", "-o", o / "o.json"],
        ("--dip-ratio",),
    ),
    # ---- pose
    "pose-unknown": (lambda d, o, t: ["pose", "--pose", "asl-Ω", "-o", o / "o.json"], ("asl-Ω",)),
    "pose-angles-unknown-key": (
        lambda d, o, t: [
            "pose",
            "--angles",
            _track(d, t, _set(["frames", 1, "angles", "index.XP"], [0, 0, 0])),
            "-o",
            o / "o.json",
        ],
        ("tråck 1.json", "frame 2", "unknown angle 'index.XP'"),
    ),
    "pose-angles-inf": (
        lambda d, o, t: [
            "pose",
            "--angles",
            _track(d, t, _set(["frames", 0, "angles", "index.MP"], [float("inf"), 0, 0])),
            "-o",
            o / "o.json",
        ],
        ("tråck 1.json", "Infinity"),
    ),
    "pose-fps-nan": (
        lambda d, o, t: ["pose", "--pose", "asl-J", "--fps", "nan", "-o", o / "o.json"],
        ("--fps",),
    ),
    "pose-frames-huge": (
        lambda d, o, t: ["pose", "--pose", "asl-J", "--frames", "1000000000", "-o", o / "o.json"],
        ("--frames", "at most"),
    ),
    # ---- subject
    "subject-length-nan": (
        lambda d, o, t: [
            "subject",
            "--hand-length",
            "nan",
            "--hand-breadth",
            "80",
            "-o",
            o / "s.toml",
        ],
        ("--hand-length",),
    ),
    "subject-length-huge": (
        lambda d, o, t: [
            "subject",
            "--hand-length",
            "1e9",
            "--hand-breadth",
            "80",
            "-o",
            o / "s.toml",
        ],
        ("--hand-length",),
    ),
    "subject-joints-coincide": (
        lambda d, o, t: ["subject", "--joints", _joints(same=True)(d, t), "-o", o / "s.toml"],
        ("jöints.json", "shorter than 1 mm"),
    ),
    "subject-joints-in-metres": (
        lambda d, o, t: ["subject", "--joints", _joints(scale=1e-3)(d, t), "-o", o / "s.toml"],
        ("jöints.json",),
    ),
    "subject-joints-missing-joint": (
        lambda d, o, t: [
            "subject",
            "--joints",
            _w(d, "jöints.json", '{"frames": [{"joints": {"wrist": [0, 0, 0]}}]}'),
            "-o",
            o / "s.toml",
        ],
        ("frame 1", "missing joint"),
    ),
    # ---- calibrate
    "calibrate-empty-folder": (
        lambda d, o, t: [
            "calibrate",
            "--pattern",
            "chessboard:9x6:25",
            f"left={_images(d, t, 'léer', lambda f: [p.unlink() for p in f.iterdir()])}",
            "-o",
            o / "c.toml",
        ],
        ("léer", "camera left", "no images"),
    ),
    "calibrate-corrupt-images": (
        lambda d, o, t: [
            "calibrate",
            "--pattern",
            "chessboard:9x6:25",
            f"left={_images(d, t, 'kaputt', lambda f: [_truncate(p) for p in f.iterdir()])}",
            "-o",
            o / "c.toml",
        ],
        ("kaputt", "camera left", "not a readable image"),
    ),
    "calibrate-bad-pattern": (
        lambda d, o, t: [
            "calibrate",
            "--pattern",
            "chessboard:9x:25",
            f"a={t.cam1}",
            "-o",
            o / "c.toml",
        ],
        ("--pattern",),
    ),
    "calibrate-pattern-nan": (
        lambda d, o, t: [
            "calibrate",
            "--pattern",
            "chessboard:9x6:nan",
            f"a={t.cam1}",
            "-o",
            o / "c.toml",
        ],
        ("SQUARE_MM",),
    ),
    "calibrate-camera-twice": (
        lambda d, o, t: [
            "calibrate",
            "--pattern",
            "chessboard:9x6:25",
            f"a={t.cam1}",
            f"a={t.cam2}",
            "-o",
            o / "c.toml",
        ],
        ("'a'", "twice"),
    ),
    # ---- board
    "board-unknown-dictionary": (
        lambda d, o, t: ["board", "--pattern", "charuco:7x5:30:22:DICT_NOPE", "-o", o / "b.png"],
        ("DICT_NOPE",),
    ),
    "board-dpi-nan": (
        lambda d, o, t: [
            "board",
            "--pattern",
            "chessboard:9x6:25",
            "--dpi",
            "nan",
            "-o",
            o / "b.png",
        ],
        ("--dpi",),
    ),
    "board-huge": (
        lambda d, o, t: ["board", "--pattern", "chessboard:9x6:100000", "-o", o / "b.png"],
        ("SQUARE_MM",),
    ),
    # ---- synth (its output is a folder: it exists, holds a file, and --force is given)
    "synth-size": (
        lambda d, o, t: ["synth", "--size", "8x8", "--frames", "1", "-o", o / "sy", "--force"],
        ("--size",),
    ),
    "synth-fps-nan": (
        lambda d, o, t: ["synth", "--fps", "nan", "--frames", "1", "-o", o / "sy", "--force"],
        ("--fps",),
    ),
    "synth-noise-nan": (
        lambda d, o, t: ["synth", "--noise", "nan", "--frames", "1", "-o", o / "sy", "--force"],
        ("--noise",),
    ),
    "synth-frames-huge": (
        lambda d, o, t: ["synth", "--frames", "10000000000", "-o", o / "sy", "--force"],
        ("--frames", "at most"),
    ),
    "synth-motion-unknown": (
        lambda d, o, t: ["synth", "--motion", "wobble", "--frames", "1", "-o", o / "sy", "--force"],
        ("wobble",),
    ),
    "synth-motion-file-corrupt": (
        lambda d, o, t: [
            "synth",
            "--motion",
            f"file:{_w(d, 'bewegung.json', '{')}",
            "--frames",
            "1",
            "-o",
            o / "sy",
            "--force",
        ],
        ("bewegung.json", "not valid JSON"),
    ),
    "synth-cameras": (
        lambda d, o, t: ["synth", "--cameras", "0", "--frames", "1", "-o", o / "sy", "--force"],
        ("--cameras",),
    ),
    # ---- track: calibration files
    "calib-truncated": (
        _track_cmd("--calib", lambda d, t: [_w(d, "kalib ✋.toml", t.calib.read_text()[:400])]),
        ("kalib ✋.toml",),
    ),
    "calib-nan": (
        _track_cmd(
            "--calib",
            lambda d, t: [_calib(d, t, "rotation = [0.0, 0.0, 0.0]", "rotation = [nan, 0.0, 0.0]")],
        ),
        ("[cam_0] rotation", "non-finite"),
    ),
    "calib-wrong-type": (
        _track_cmd("--calib", lambda d, t: [_calib(d, t, "size = [160, 120]", 'size = "big"')]),
        ("[cam_0] size",),
    ),
    "calib-bad-matrix": (
        _track_cmd("--calib", lambda d, t: [_calib(d, t, "matrix = [[", "matrix = [[-")]),
        ("[cam_0] matrix", "fx, fy > 0"),
    ),
    "calib-huge-size": (
        _track_cmd(
            "--calib",
            lambda d, t: [_calib(d, t, "size = [160, 120]", "size = [160000000000, 120]")],
        ),
        ("kalib ✋.toml", "[cam_0] size", "at most 1e6"),
    ),
    "calib-size-mismatch": (
        _track_cmd(
            "--calib",
            lambda d, t: [
                _calib(d, t, 'name = "cam2"\nsize = [160, 120]', 'name = "cam2"\nsize = [320, 240]')
            ],
        ),
        ("camera cam2, frame 1", "320x240"),
    ),
    "calib-yaml-garbage": (
        _track_cmd("--calib", lambda d, t: [_w(d, "kalib.yml", "%YAML:1.0\n---\nfoo: [1,2")]),
        ("kalib.yml", "OpenCV"),
    ),
    "calib-unknown-suffix": (
        _track_cmd("--calib", lambda d, t: [_w(d, "kalib.txt", "x")]),
        ("kalib.txt", "unknown calibration format"),
    ),
    "calib-missing-key": (
        _track_cmd("--calib", lambda d, t: [_calib(d, t, "distortions = [", "distortion = [")]),
        ("[cam_0]", "missing key 'distortions'"),
    ),
    "calib-missing": (_track_cmd("--calib", lambda d, t: [d / "nöne.toml"]), ("no such file",)),
    # ---- track: sources
    "sources-empty-folder": (
        _track_cmd(
            _cam1(lambda d, t: _images(d, t, "léer", lambda f: [p.unlink() for p in f.iterdir()]))
        ),
        ("léer", "camera cam1", "no images"),
    ),
    "sources-truncated-frame": (
        _track_cmd(
            _cam1(lambda d, t: _images(d, t, "kaputt", lambda f: _truncate(f / "000002.png")))
        ),
        ("000002.png", "camera cam1, frame 2", "truncated"),
    ),
    "sources-not-an-image": (
        _track_cmd(
            _cam1(lambda d, t: _images(d, t, "text", lambda f: (f / "000001.png").write_text("hi")))
        ),
        ("000001.png", "camera cam1, frame 1"),
    ),
    "sources-frame-twice": (
        _track_cmd(
            _cam1(
                lambda d, t: _images(
                    d, t, "zwei", lambda f: shutil.copy(f / "000001.png", f / "1.png")
                )
            )
        ),
        ("camera cam1", "frame 1 appears twice"),
    ),
    "sources-other-size": (
        _track_cmd(
            _cam1(
                lambda d, t: _images(
                    d, t, "gross", lambda f: shutil.copy(t.dir.parent / "big.png", f / "000002.png")
                )
            )
        ),
        ("camera cam1, frame 2", "320x240"),
    ),
    "sources-fake-video": (
        _track_cmd(_cam1(lambda d, t: _w(d, "vidéo.mp4", b"not a video" * 100))),
        ("vidéo.mp4", "camera cam1", "video"),
    ),
    "sources-missing": (_track_cmd(_cam1(lambda d, t: d / "nöne")), ("nöne", "camera cam1")),
    "sources-camera-not-calibrated": (
        _track_cmd(lambda d, t: [f"cam1={t.cam1}", f"cam7={t.cam2}"]),
        ("cam7", "not in the calibration"),
    ),
    "sources-one-camera": (
        _track_cmd(lambda d, t: [f"cam1={t.cam1}"]),
        ("at least two cameras",),
    ),
    "sources-camera-twice": (
        _track_cmd(lambda d, t: [f"cam1={t.cam1}", f"cam1={t.cam2}"]),
        ("'cam1'", "twice"),
    ),
    "sources-no-name": (
        _track_cmd(lambda d, t: [f"cam1={t.cam1}", str(t.cam2)]),
        ("NAME=SOURCE",),
    ),
    # ---- track: glove files, options
    "glove-wrong-type": (
        _track_cmd("--glove", lambda d, t: [_glove(d, '[markers.wrist]\nhue_deg = "green"\n')]),
        ("glöve.toml", "markers.wrist.hue_deg"),
    ),
    "glove-nan": (
        _track_cmd("--glove", lambda d, t: [_glove(d, "[markers.wrist]\ns_min = nan\n")]),
        ("markers.wrist.s_min",),
    ),
    "glove-huge": (
        _track_cmd("--glove", lambda d, t: [_glove(d, "[markers.wrist]\nmax_area = 1e300\n")]),
        ("markers.wrist.max_area", "between"),
    ),
    "glove-unknown-key": (
        _track_cmd("--glove", lambda d, t: [_glove(d, "[markers.wrist]\nshine = 1\n")]),
        ("unknown key 'shine'",),
    ),
    "glove-unknown-shared-marker": (
        _track_cmd(
            "--glove", lambda d, t: [_glove(d, '[[shared]]\nmarkers = ["wrist", "elbow"]\n')]
        ),
        ("shared[0].markers", "'elbow'"),
    ),
    "glove-not-toml": (
        _track_cmd("--glove", lambda d, t: [_glove(d, "[markers.wrist\n")]),
        ("glöve.toml", "not valid TOML"),
    ),
    "track-subject": (
        _track_cmd("--subject", lambda d, t: [_subject(d, "[hand]\nlength_mm = 189\n")]),
        ("sübject.toml", "breadth_mm"),
    ),
    "track-max-reprojection-nan": (
        _track_cmd("--max-reprojection", "nan"),
        ("--max-reprojection",),
    ),
    "track-fps-inf": (_track_cmd("--fps", "inf"), ("--fps",)),
    # ---- bake: track files
    "bake-truncated": (
        _bake(lambda d, t: _w(d, "tråck.json", t.truth.read_text()[:500])),
        ("tråck.json", "not valid JSON"),
    ),
    "bake-nan": (
        _bake(lambda d, t: _track(d, t, _set(["frames", 0, "position"], [float("nan"), 0, 0]))),
        ("tråck 1.json", "NaN"),
    ),
    "bake-huge": (
        _bake(lambda d, t: _track(d, t, _set(["frames", 1, "orientation"], [0, 1e300, 0]))),
        ("frame 2, orientation",),
    ),
    "bake-unknown-angle": (
        _bake(lambda d, t: _track(d, t, _set(["frames", 0, "angles", "index.XP"], [0, 0, 0]))),
        ("frame 1", "unknown angle"),
    ),
    "bake-status": (
        _bake(lambda d, t: _track(d, t, _set(["frames", 0, "status"], "great"))),
        ("frame 1", "status"),
    ),
    "bake-no-frames": (_bake(lambda d, t: _track(d, t, _set(["frames"], []))), ("no frames",)),
    "bake-angle-units": (
        _bake(lambda d, t: _track(d, t, _set(["angle_units"], "rad"))),
        ("angle_units",),
    ),
    "bake-subject": (
        _bake(lambda d, t: _track(d, t, _set(["subject", "length_mm"], "big"))),
        ("tråck 1.json", "length_mm"),
    ),
    "bake-export-format": (
        lambda d, o, t: ["bake", t.truth, "-o", o / "o.blend", "--force", "--export", o / "o.obj"],
        ("o.obj", "export format"),
    ),
    "bake-not-blend": (
        lambda d, o, t: ["bake", t.truth, "-o", o / "o.json", "--force"],
        (".blend",),
    ),
    "bake-dip-ratio": (_bake(lambda d, t: t.truth, "--dip-ratio", "nan"), ("--dip-ratio",)),
    # ---- convert
    "convert-no-calib": (
        lambda d, o, t: ["convert", *t.views(), "-o", o / "o.blend", "--force"],
        ("--calib",),
    ),
    "convert-truncated-frame": (
        _convert(
            _cam1(lambda d, t: _images(d, t, "kaputt", lambda f: _truncate(f / "000002.png")))
        ),
        ("camera cam1, frame 2",),
    ),
    "convert-camera-not-calibrated": (
        _convert(lambda d, t: [f"cam1={t.cam1}", f"camX={t.cam2}"]),
        ("'camX'", "calibration"),
    ),
    "convert-glove": (
        _convert("--glove", lambda d, t: [_glove(d, "[markers.wrist]\nhue_deg = inf\n")]),
        ("markers.wrist.hue_deg",),
    ),
    "convert-export-format": (
        _convert("--export", lambda d, t: [d / "o.obj"]),
        ("o.obj", "export format"),
    ),
    "convert-batch-missing": (
        _convert("--batch", lambda d, t: [d / "nöne"]),
        ("nöne", "not a folder of takes"),
    ),
    "convert-batch-empty": (
        _convert(
            "--batch",
            lambda d, t: [_images(d, t, "léer", lambda f: [p.unlink() for p in f.iterdir()])],
        ),
        ("léer", "no take folders"),
    ),
    "convert-workers": (
        _convert("--batch", lambda d, t: [t.dir.parent], "--workers", "0"),
        ("--workers",),
    ),
}

#: Outputs each command may write, for the case to pre-create (names relative to the output
#: folder; None: a folder).
_OUTPUTS = {
    "fit": ["o.json"],
    "pose": ["o.json"],
    "subject": ["s.toml"],
    "calibrate": ["c.toml"],
    "board": ["b.png"],
    "synth": ["sy/keep.txt"],
    "track": ["o.json", "o.points.json"],
    "bake": ["o.blend", "o.json"],
    "convert": ["o.blend", "o.track.json", "o.points.json", "o.report.json", "outs/summary.json"],
}


@pytest.fixture(scope="module")
def big_png(take) -> Path:
    """A 320x240 image for the size-mismatch case."""
    import cv2
    import numpy as np

    p = take.dir.parent / "big.png"
    cv2.imwrite(str(p), np.full((240, 320, 3), 200, np.uint8))
    return p


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input(case, take, big_png, tmp_path, cli):
    build, words = CASES[case]
    d = tmp_path / "bad ïnputs ✋"
    o = d / "öut put"
    o.mkdir(parents=True)
    argv = [str(a) for a in build(d, o, take)]
    command = argv[0]
    if command in ("bake", "convert"):
        pytest.importorskip("bpy", reason="bake and convert need the bpy module")
    for name in _OUTPUTS[command]:
        p = o / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(f"precious {name}\n".encode())
    before = _snapshot(o)
    line = _one_error_line(*_status_err(cli(*argv)), command)
    for w in words:
        assert w in line, (w, line)
    assert _snapshot(o) == before  # nothing created (not even a temporary file), nothing clobbered


def _status_err(result) -> tuple[int, str]:
    status, out, err = result
    assert out == "", out
    return status, err


# --------------------------------------------------------------------------------------------------
# Output paths: a folder where a file should go, a folder that cannot be written


def _commands(o: Path, t: Take) -> dict[str, list]:
    """One good command line per command, writing to `o` (a file name inside it)."""
    return {
        "fit": ["fit", t.points, "-o", o / "x.json"],
        "pose": ["pose", "--pose", "fist", "-o", o / "x.json"],
        "subject": ["subject", "--hand-length", "180", "--hand-breadth", "80", "-o", o / "x.toml"],
        "board": ["board", "--pattern", "chessboard:9x6:25", "-o", o / "x.png"],
        "calibrate": [
            "calibrate",
            "--pattern",
            "chessboard:9x6:25",
            f"a={t.cam1}",
            "-o",
            o / "x.toml",
        ],
        "synth": ["synth", "--frames", "1", "--size", "32x32", "-o", o / "x"],
        "track": ["track", "--calib", t.calib, *t.views(), "-o", o / "x.json"],
        "bake": ["bake", t.truth, "-o", o / "x.blend"],
        "convert": ["convert", "--calib", t.calib, *t.views(), "-o", o / "x.blend"],
    }


@pytest.mark.parametrize("command", list(_OUTPUTS))
def test_output_is_a_folder(command, take, tmp_path, cli):
    if command in ("bake", "convert"):
        pytest.importorskip("bpy", reason="bake and convert need the bpy module")
    o = tmp_path / "out dir"
    o.mkdir()
    argv = _commands(o, take)[command]
    target = Path(argv[-1])
    if command == "synth":  # its output is a folder: a file in the way
        target.write_text("a file")
        words = ("not a folder",)
    else:
        target.mkdir()
        words = ("is a folder",)
    before = _snapshot(o)
    line = _one_error_line(*_status_err(cli(*argv)), command)
    assert str(target) in line and all(w in line for w in words), line
    assert _snapshot(o) == before


@contextlib.contextmanager
def _immutable_folder(path: Path):
    """`path`, made unwritable even for root (chattr +i), always made writable again."""
    path.mkdir()
    chattr = shutil.which("chattr")
    if chattr is None:
        pytest.skip("chattr is not available: cannot make a folder read-only for root")
    r = subprocess.run([chattr, "+i", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"chattr +i failed here ({r.stderr.strip()}): cannot make a read-only folder")
    try:
        yield path
    finally:
        subprocess.run([chattr, "-i", str(path)], check=True)


@pytest.mark.parametrize("command", list(_OUTPUTS))
def test_read_only_output_folder(command, take, tmp_path, cli):
    if command in ("bake", "convert"):
        pytest.importorskip("bpy", reason="bake and convert need the bpy module")
    with _immutable_folder(tmp_path / "read önly") as ro:
        line = _one_error_line(*_status_err(cli(*_commands(ro, take)[command])), command)
        assert "not writable" in line and str(ro) in line, line
        assert list(ro.iterdir()) == []


# --------------------------------------------------------------------------------------------------
# As a separate process: OpenCV's and FFmpeg's C-level messages would add lines here


@pytest.mark.parametrize("kind", ["truncated-png", "fake-video"])
def test_one_line_from_a_process(kind, take, tmp_path):
    d = tmp_path / "pröcess ✋"
    if kind == "truncated-png":
        src = _images(d.parent, take, d.name, lambda f: _truncate(f / "000001.png"))
        word = "camera cam1, frame 1"
    else:
        d.mkdir()
        src = _w(d, "vidéo.mp4", b"not a video" * 100)
        word = "camera cam1"
    out = tmp_path / "o.json"
    r = subprocess.run(
        [sys.executable, "-m", "handcapture", "track", "--calib", str(take.calib)]
        + [f"cam1={src}", f"cam2={take.cam2}", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        env={k: v for k, v in os.environ.items() if not k.startswith("OPENCV_")},
    )
    line = _one_error_line(r.returncode, r.stderr, "track")
    assert word in line and str(src) in line, line
    assert r.stdout == "" and not out.exists()


def test_calibration_keys_of_other_tools_are_kept_not_refused(take, tmp_path):
    """Unlike our own formats, a calibration may hold keys we do not know: anipose, Pose2Sim and
    FreeMoCap write their own (fisheye, error, ...); they are carried along, not an error."""
    from handcapture.vision.camera import CameraGroup

    text = take.calib.read_text().replace(
        'name = "cam1"', 'name = "cam1"\nfisheye = false\nrms_px = 0.31', 1
    )
    p = tmp_path / "calib.toml"
    p.write_text(text + "\n[metadata]\nadjusted = false\n")
    group = CameraGroup.load(p)
    assert group["cam1"].extra == {"rms_px": 0.31} and group.metadata == {"adjusted": False}
    assert "rms_px = 0.31" in group.to_toml()
