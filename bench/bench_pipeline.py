"""End to end: the whole pipeline on the Blender-rendered demo take and on OpenCV-drawn takes.

    .venv/bin/python bench/bench_pipeline.py

For each take: `handcapture convert` (track + bake + FBX/BVH/GLB exports) with its run report, and
decoding alone (cv2.imread of every frame: the floor).  Stages: decode, detection, triangulation,
fit, keying (rig + keys), export; frames/s and the ratio to decoding alone.  Accuracy against the
take's ground truth: markers found (of those visible), 3-D point error, joint-angle error per finger
and thumb, at several sensor-noise levels.  Writes docs/bench/pipeline.md.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handcapture.cli import main as cli  # noqa: E402
from handcapture.fit.metrics import angle_errors  # noqa: E402
from handcapture.hand.model import POINT_NAMES  # noqa: E402
from handcapture.io.files import read_points, read_track  # noqa: E402


def run(*argv) -> int:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli([str(a) for a in argv])
    if status:
        raise SystemExit(f"{argv[0]} failed ({status}): {err.getvalue().strip().splitlines()[-1:]}")
    return status


def decode_seconds(take: Path, cams: list[str]) -> tuple[float, int]:
    files = [sorted((take / c).iterdir()) for c in cams]
    t0 = time.perf_counter()
    for group in zip(*files):
        for f in group:
            cv2.imread(str(f), cv2.IMREAD_COLOR)
    return time.perf_counter() - t0, len(files[0])


def evaluate(take: Path, out: Path) -> dict:
    fit = read_track(out / "t.track.json")
    truth = read_track(take / "truth.json")
    pts = read_points(out / "t.points.json")
    tp = json.loads((take / "truth_points.json").read_text())
    tgoals = read_points(take / "truth_points.json").goals
    # visible = seen (at least half its face-on area) by two or more cameras: triangulable
    vis = np.zeros(tgoals.shape[:2], bool)
    for i, fr in enumerate(tp["frames"]):
        seen = fr.get("visible", {})
        for j, n in enumerate(POINT_NAMES):
            vis[i, j] = sum(n in v for v in seen.values()) >= 2
    found = ~np.isnan(pts.goals).any(axis=2)
    err = np.linalg.norm(pts.goals - tgoals, axis=2)[found]
    e = angle_errors(truth.pose, fit.pose)
    full = found.all(axis=1)
    return {
        "visible": int(vis.sum()),
        "found_visible": float((found & vis).sum() / max(vis.sum(), 1)),
        "point_mm": float(np.median(err)) if err.size else float("nan"),
        "point95_mm": float(np.percentile(err, 95)) if err.size else float("nan"),
        "fingers": {f: float(np.median(e[f])) for f in ("index", "middle", "ring", "little")},
        "fingers_all": float(np.median(e["fingers"])),
        "fingers_full": float(np.median(e["fingers"][full])) if full.any() else float("nan"),
        "thumb": float(np.median(e["thumb"])),
        "global": float(np.median(e["global"])),
        "full_frames": int(full.sum()),
    }


def convert(take: Path, out: Path) -> dict:
    cams = sorted(d.name for d in take.iterdir() if d.is_dir())
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    run(
        "convert",
        "--calib",
        take / "calib.toml",
        *[f"{c}={take / c}" for c in cams],
        "-o",
        out / "t.blend",
        "--export",
        out / "t.fbx",
        "--export",
        out / "t.bvh",
        "--export",
        out / "t.glb",
        "--force",
    )
    wall = time.perf_counter() - t0
    rep = json.loads((out / "t.report.json").read_text())
    dec, n = decode_seconds(take, cams)
    return {"cams": cams, "frames": n, "wall": wall, "report": rep, "decode_alone": dec}


def main() -> int:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        takes = [
            ("Blender-rendered demo (spell:BLUFF, 640x480 JPEG)", ROOT / "samples" / "demo", None)
        ]
        for noise in (0.0, 2.0, 5.0, 10.0):
            takes.append(
                (
                    f"OpenCV random:0.5, noise {noise:g}, blur 3 (640x480 JPEG)",
                    tmp / f"n{noise:g}",
                    noise,
                )
            )
        for label, take, noise in takes:
            if noise is not None:
                run(
                    "synth",
                    "--motion",
                    "random:0.5",
                    "--frames",
                    "150",
                    "--size",
                    "640x480",
                    "--noise",
                    noise,
                    "--blur",
                    3,
                    "--ext",
                    "jpg",
                    "--seed",
                    7,
                    "-o",
                    take,
                )
            print(f"bench_pipeline: {label}", file=sys.stderr, flush=True)
            r = convert(take, tmp / ("out-" + take.name))
            r["acc"] = evaluate(take, tmp / ("out-" + take.name))
            rows.append((label, r))
    lines = [
        "## Pipeline end to end (`convert`)",
        "",
        "`bench/bench_pipeline.py`: `handcapture convert` (track, bake, FBX + BVH + GLB exports) on the "
        "bundled Blender-rendered take and on OpenCV-drawn takes (150 frames, 2 cameras) at four "
        "sensor-noise levels; seconds per stage from the run report; decoding alone is cv2.imread of "
        f"every frame. Machine: {os.cpu_count()} cores, load average at start {os.getloadavg()[0]:.1f}.",
        "",
        "| take | frames | decode alone (pairs/s) | detect | triangulate | fit | track total (pairs/s) | ratio to decode | keying | export FBX / BVH / GLB | convert wall |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, r in rows:
        s = r["report"]["seconds"]
        ts, bs = s["track_stages"], s["bake_stages"]
        n = r["frames"]
        dec_rate = n / r["decode_alone"]
        trk_rate = n / s["track"]

        def ms(v, n=n):
            return f"{1000 * v / n:.2f} ms"

        lines.append(
            f"| {label} | {n} | {dec_rate:.0f} | {ms(ts['detect'])} | {ms(ts['triangulate'])} | "
            f"{ms(ts['fit'])} | {trk_rate:.0f} | {dec_rate / trk_rate:.1f}x | {bs.get('rig_and_keys', 0):.3f} s | "
            f"{bs.get('export_fbx', 0):.2f} / {bs.get('export_bvh', 0):.2f} / {bs.get('export_glb', 0):.2f} s | {r['wall']:.1f} s |"
        )
    lines += [
        "",
        "Accuracy against ground truth (visible: a marker at least half unhidden in two or more cameras; "
        "angle errors: median over frames, degrees; 'all 7' = frames where all seven points were found):",
        "",
        "| take | visible markers found | 3-D point error median / 95th (mm) | index | middle | ring | little | fingers (all frames / all 7) | thumb | hand rotation |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, r in rows:
        a = r["acc"]
        f = a["fingers"]
        lines.append(
            f"| {label} | {100 * a['found_visible']:.1f} % of {a['visible']} | {a['point_mm']:.2f} / {a['point95_mm']:.2f} | "
            f"{f['index']:.1f} | {f['middle']:.1f} | {f['ring']:.1f} | {f['little']:.1f} | "
            f"{a['fingers_all']:.1f} / {a['fingers_full']:.1f} ({a['full_frames']} frames) | {a['thumb']:.1f} | {a['global']:.1f} |"
        )
    lines += [
        "",
        "The demo take is hard: its cameras look at the back of the hand while it "
        "fingerspells, so the closed letters hide most fingertips under the palm (frames `predicted`, the "
        "hidden fingers holding their last seen angles); the per-finger errors there are occlusion, not "
        "the fit (see the fit and track sections for the fit's own accuracy).",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    out = ROOT / "docs" / "bench" / "pipeline.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
