"""Calibration on OpenCV's stereo samples (left/right 01-14, 9x6 chessboard), against OpenCV itself.

Measures, for ``handcapture.vision.calibrate.calibrate`` on the 13 stereo pairs:
- per-camera intrinsics RMS (cv2.calibrateCamera step; OpenCV's own test expects 0.196 for left),
- per-camera and overall (stereo) RMS after the joint bundle adjustment, next to
  cv2.stereoCalibrate on the same corners (CALIB_USE_INTRINSIC_GUESS, and CALIB_FIX_INTRINSIC
  against our ``fix_intrinsics=True``),
- the rectification row error: |y_left - y_right| of corresponding corners after cv2.stereoRectify,
- wall time (detection included), and the speed of CameraGroup.triangulate.

    .venv/bin/python bench/bench_calib.py          # writes docs/bench/calib.md

Reads ../shared/data/opencv-stereo-chessboard/ when it is there, else tests/data/ (same files).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handcapture.vision.board import parse_pattern  # noqa: E402
from handcapture.vision.calibrate import calibrate  # noqa: E402
from handcapture.vision.camera import Camera, CameraGroup  # noqa: E402

OUT = ROOT / "docs" / "bench" / "calib.md"
REF_RMS = 0.196334638034  # opencv/opencv modules/python/test/test_calibration.py


def sources() -> dict[str, str]:
    shared = ROOT.parent / "shared" / "data" / "opencv-stereo-chessboard"
    if (shared / "left01.jpg").exists():
        return {"left": str(shared / "left*.jpg"), "right": str(shared / "right*.jpg")}
    local = ROOT / "tests" / "data" / "opencv-stereo-chessboard"
    return {"left": str(local / "left"), "right": str(local / "right")}


def rectification_rows(g: CameraGroup, res) -> np.ndarray:
    a, b = g["left"], g["right"]
    R1, R2, P1, P2, *_ = cv2.stereoRectify(a.matrix, a.dist, b.matrix, b.dist, a.size, b.R, b.tvec)
    da = {d.frame: d for d in res.detections["left"]}
    db = {d.frame: d for d in res.detections["right"]}
    dy = []
    for f in sorted(set(da) & set(db)):
        ya = cv2.undistortPoints(da[f].px[:, None], a.matrix, a.dist, R=R1, P=P1)[:, 0, 1]
        yb = cv2.undistortPoints(db[f].px[:, None], b.matrix, b.dist, R=R2, P=P2)[:, 0, 1]
        dy.append(np.abs(ya - yb))
    return np.concatenate(dy)


def opencv_stereo(res, pattern) -> dict[str, tuple[float, float]]:
    """cv2.stereoCalibrate on our corners: (RMS px, baseline) per flag set."""
    da = {d.frame: d for d in res.detections["left"]}
    db = {d.frame: d for d in res.detections["right"]}
    frames = sorted(set(da) & set(db))
    obj = pattern.object_points().astype(np.float32)
    O = [obj[:, None]] * len(frames)
    A = [da[f].px[:, None].astype(np.float32) for f in frames]
    B = [db[f].px[:, None].astype(np.float32) for f in frames]
    _, Ka, Da, _, _ = cv2.calibrateCamera(O, A, (640, 480), None, None)
    _, Kb, Db, _, _ = cv2.calibrateCamera(O, B, (640, 480), None, None)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    out = {}
    for name, flags in (
        ("USE_INTRINSIC_GUESS", cv2.CALIB_USE_INTRINSIC_GUESS),
        ("FIX_INTRINSIC", cv2.CALIB_FIX_INTRINSIC),
    ):
        t = time.perf_counter()
        r = cv2.stereoCalibrate(
            O,
            A,
            B,
            Ka.copy(),
            Da.copy(),
            Kb.copy(),
            Db.copy(),
            (640, 480),
            flags=flags,
            criteria=crit,
        )
        out[name] = (r[0], float(np.linalg.norm(r[6])), time.perf_counter() - t)
    return out


def triangulation_speed() -> tuple[float, float]:
    """Points per second for 4 cameras x 10,000 points (refined, and DLT only)."""
    cams = [
        Camera.look_at(f"c{i}", (1280, 720), 900, [700 * np.cos(a), 700 * np.sin(a), 200], [0, 0, 0],
                       dist=[-0.1, 0.01, 0, 0, 0])
        for i, a in enumerate(np.linspace(0, 2.5, 4))
    ]  # fmt: skip
    g = CameraGroup(cams)
    X = np.random.default_rng(0).normal(0, 60, (10000, 3))
    px = g.project(X) + np.random.default_rng(1).normal(0, 0.5, (4, 10000, 2))
    px[0, ::3] = np.nan
    out = []
    for refine in (True, False):
        t = time.perf_counter()
        g.triangulate(px, refine=refine)
        out.append(len(X) / (time.perf_counter() - t))
    return out[0], out[1]


def main() -> int:
    pattern = parse_pattern("chessboard:9x6:1")  # square size unknown: units of one square
    src = sources()
    runs = []
    for fix in (False, True):
        t = time.perf_counter()
        res = calibrate(pattern, src, fix_intrinsics=fix)
        runs.append((res, time.perf_counter() - t))
    (res, secs), (res_fix, secs_fix) = runs
    g = res.group
    dy = rectification_rows(g, res)
    dy_fix = rectification_rows(res_fix.group, res_fix)
    cv = opencv_stereo(res, pattern)
    tri_ref, tri_dlt = triangulation_speed()

    rows = [
        "# Calibration: OpenCV stereo samples",
        "",
        "`bench/bench_calib.py`: 13 stereo pairs (left/right 01-14, no 10), 640x480, 9x6 inner "
        "corners, square = 1 unit (its size is unknown). Our pipeline (detection, "
        "cv2.calibrateCamera per camera, extrinsics, joint bundle adjustment) next to "
        "cv2.stereoCalibrate on the same corners. RMS: sqrt(mean squared corner distance), px.",
        "",
        "| camera | intrinsics RMS (calibrateCamera) | RMS after joint refinement | fx | fy | cx | cy |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in g:
        n = c.name
        rows.append(
            f"| {n} | {res.intrinsic_rms[n]:.4f} | {res.camera_rms[n]:.4f} | "
            f"{c.matrix[0, 0]:.2f} | {c.matrix[1, 1]:.2f} | {c.matrix[0, 2]:.2f} | {c.matrix[1, 2]:.2f} |"
        )
    rows += [
        "",
        f"OpenCV's reference for left (its python test): RMS {REF_RMS:.4f}; ours "
        f"{res.intrinsic_rms['left']:.4f} (difference {abs(res.intrinsic_rms['left'] - REF_RMS):.1e}).",
        "",
        "| stereo | RMS (px) | baseline (squares) | rectified row error mean / max (px) | time (s) |",
        "|---|---|---|---|---|",
        f"| handcapture, joint (intrinsics refined) | {res.rms:.4f} | {np.linalg.norm(g['right'].tvec):.4f} | "
        f"{dy.mean():.3f} / {dy.max():.3f} | {secs:.2f} (incl. detection) |",
        f"| handcapture, `--fix-intrinsics` | {res_fix.rms:.4f} | "
        f"{np.linalg.norm(res_fix.group['right'].tvec):.4f} | {dy_fix.mean():.3f} / {dy_fix.max():.3f} | "
        f"{secs_fix:.2f} (incl. detection) |",
    ]
    for name, (rms, base, t) in cv.items():
        rows.append(f"| cv2.stereoCalibrate {name} | {rms:.4f} | {base:.4f} | | {t:.2f} |")
    rows += [
        "",
        "Triangulation (`CameraGroup.triangulate`, 4 cameras, 10,000 points, one camera missing a "
        f"third of them): {tri_ref:,.0f} points/s with the reprojection refinement, "
        f"{tri_dlt:,.0f} points/s linear DLT only.",
        "",
    ]
    text = "\n".join(rows)
    print(text)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
