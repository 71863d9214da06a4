"""Keying speed: a 10,000-frame take onto the hand rig as a new action (bulk F-curve writes).

The budget is < 1 s for 10,000 frames (54 channel curves + 4 quality curves).  Also measured: reading
the track file, building the rig, and one exporter pass per format on a 1,000-frame take.

    .venv/bin/python bench/bench_keying.py          # writes docs/bench/keying.md

With .venv-bpy42/ present it also runs itself there, so the table has bpy 5.0.1 and 4.2.23.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="hc-bench-bpy-"))

import bpy  # noqa: E402

from handcapture.blender import export as E  # noqa: E402
from handcapture.blender import keying as K  # noqa: E402
from handcapture.blender import rig as R  # noqa: E402
from handcapture.blender import scene as S  # noqa: E402
from handcapture.hand import constraints as C  # noqa: E402
from handcapture.hand.model import Pose, forward, subject_from_size  # noqa: E402
from handcapture.io.files import read_track, track_dict, write_track  # noqa: E402

OUT = ROOT / "docs" / "bench" / "keying.md"


def make_track(path: Path, n: int, seed: int = 1) -> None:
    """n frames of random feasible poses (constraints.sample_feasible), with statuses and ER."""
    rng = np.random.default_rng(seed)
    subj = subject_from_size()
    pose = Pose.zeros(n, subj)
    pose.angles[:] = C.sample_feasible(n, rng, None, subj)
    pose.position[:] = rng.normal([0, -50, 400], 30, (n, 3))
    pose.orientation[:] = rng.uniform(-60, 60, (n, 3))
    kin = forward(subj, pose)
    status = rng.choice(["ok", "predicted", "failed"], n, p=[0.9, 0.07, 0.03]).tolist()
    d = track_dict(
        subj, pose, kin, fps=30.0, goals=kin.points, status=status, er=rng.random(n) / 50
    )
    write_track(path, d)


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def measure() -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="hc-bench-keying-"))
    rows = []
    exp = {}
    for n in (1000, 10000):
        track = tmp / f"take{n}.json"
        make_track(track, n)
        t_read = timed(lambda track=track: read_track(track), 3)
        take = read_track(track)
        S.reset_scene()
        t_rig = timed(lambda: R.build_rig(subject_from_size()), 1)
        obj = bpy.data.objects["HandRig.R"]
        t_key = timed(lambda obj=obj, take=take: K.key_take(obj, take, name="bench"), 5)
        rows.append([n, statistics.median(t_read), t_rig[0], statistics.median(t_key), min(t_key)])
        if n == 1000:
            for ext in ("fbx", "bvh", "glb"):
                p = tmp / f"take.{ext}"
                exp[ext] = timed(lambda p=p, obj=obj: E.export(p, obj), 1)[0]
    return {"bpy": ".".join(map(str, bpy.app.version)), "rows": rows, "export": exp}


def main(argv: list[str]) -> int:
    results = [measure()]
    if "--json" in argv:  # one measurement for another Blender's run of this script
        print("BENCH-JSON " + json.dumps(results[0]), flush=True)
        os._exit(0)  # bpy < 5 faults at exit after a glTF export (BLENDER.md)
    other = ROOT / ".venv-bpy42" / "bin" / "python"
    if other.exists():  # the oldest supported Blender too
        r = subprocess.run(
            [str(other), __file__, "--json"], capture_output=True, text=True, cwd=ROOT
        )
        for line in r.stdout.splitlines():
            if line.startswith("BENCH-JSON "):
                results.append(json.loads(line[len("BENCH-JSON ") :]))
    lines = [
        "## Keying a take onto the rig",
        "",
        "`bench/bench_keying.py`: a new action per take, 54 channel F-curves and 4 quality curves "
        "written in bulk (`keyframe_points.add` + `foreach_set`), timeline markers for "
        "predicted/failed runs.  Random feasible poses, 10 % of frames predicted or failed.  "
        "Key take: median of 5 keyings (best in brackets), including the checks against the rig.  "
        "Budget: < 1 s for 10,000 frames.",
        "",
        "| bpy | frames | read track (s) | build rig (s) | key take (s) |",
        "|---|---|---|---|---|",
    ]
    for res in results:
        for n, tr, tb, tk, tkmin in res["rows"]:
            lines.append(f"| {res['bpy']} | {n:,} | {tr:.3f} | {tb:.3f} | {tk:.3f} ({tkmin:.3f}) |")
    lines += [
        "",
        "Export of the 1,000-frame take (Blender's exporters, the evaluated pose baked every frame):",
        "",
    ]
    for res in results:
        lines.append(
            f"- bpy {res['bpy']}: "
            + ", ".join(f"{k.upper()} {v:.2f} s" for k, v in res["export"].items())
        )
    lines.append("")
    text = "\n".join(lines)
    print(text)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text, encoding="utf-8")
    ok = all(res["rows"][-1][3] < 1.0 for res in results)
    sys.stdout.flush()
    if bpy.app.version < (5, 0, 0):  # 4.2 faults at exit after glTF export (BLENDER.md)
        os._exit(0 if ok else 1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
