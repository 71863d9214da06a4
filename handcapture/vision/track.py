"""The `track` pipeline: frames -> markers -> 3-D characteristic points -> fitted hand.

Per frame number (cameras paired by number, never by position; `sources.pair_frames`):
decode every camera's image, find the glove's markers in each (`markers.detect`, the paper's hue
segmentation and area rule), identify and triangulate them (`points3d.PointTriangulator`: epipolar
consistency, temporal continuity, reprojection check) and fit the constrained hand model to the
seven points with the `fast` method: by default in chunks of `FIT_CHUNK` frames
(`fit.fast.solve`, vectorised over the chunk; a frame with missing points starts from the nearest
complete frame's fit, and each chunk carries the previous chunk's last complete frame as context
so that this continues across chunks), or with ``fit_chunk=1`` frame by frame
(`fit.fast.FastFitter`, warm-started from the previous frame's fit).  The two give the same
accuracy (docs/bench/track.md); the chunked solve is many times faster.  Everything streams:
memory stays flat however long the take; only the per-frame results (a few hundred bytes) are
kept.

Decoding runs a few frames ahead in a thread per camera, detection in a small thread pool (OpenCV
releases the GIL) and the fit in its own thread, one frame behind; so on two cores decoding and
detection overlap with fitting.  Stage times (`run_track`'s stats) are summed per stage, so with
the overlap they add up to more than the wall-clock time.

Units: world mm in the calibration's frame (normally the first camera's), pixels px, times s.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import Cancelled, InputError
from ..hand.constraints import ConstraintTable, default_table
from ..hand.model import POINT_NAMES, Pose, Subject, forward, subject_from_size
from ..io.files import PointsTake, track_dict
from .camera import CameraGroup, load_calibration
from .glove import Glove, as_glove
from .markers import detect
from .points3d import Points3dConfig, PointTriangulator
from .sources import FrameSource, open_sources, pair_frames

STAGES = ("decode", "detect", "triangulate", "fit")
#: Frames fitted together by `fit.fast.solve` (1: `FastFitter` frame by frame).
FIT_CHUNK = 32


@dataclasses.dataclass
class _Frames:
    """Per-frame results, appended as the take streams (small arrays only)."""

    numbers: list[int] = dataclasses.field(default_factory=list)
    goals: list[np.ndarray] = dataclasses.field(default_factory=list)  # (7, 3)
    confidence: list[np.ndarray] = dataclasses.field(default_factory=list)  # (7,)
    reproj: list[np.ndarray] = dataclasses.field(default_factory=list)  # (7,)
    cams: list[np.ndarray] = dataclasses.field(default_factory=list)  # (7,)
    views: list[dict[str, int | None]] = dataclasses.field(default_factory=list)
    poses: list[Pose] = dataclasses.field(default_factory=list)
    info: list[dict] = dataclasses.field(default_factory=list)


def _load_group(calib: str | os.PathLike | CameraGroup) -> tuple[CameraGroup, str]:
    if isinstance(calib, CameraGroup):
        return calib, "calibration"
    return load_calibration(calib), str(calib)


def check_cameras(
    group: CameraGroup, sources: Mapping[str, FrameSource], calib_path: str
) -> CameraGroup:
    """The calibration's cameras for `sources`, in the sources' order; bad input -> InputError.

    Every camera named must be in the calibration, and its images must have the calibrated size
    (checked on its first frame; `sources` checks the later frames against the first).
    """
    if len(sources) < 2:
        raise InputError(
            f"track needs at least two cameras to triangulate, got {len(sources)} "
            "(give NAME=SOURCE for each camera)"
        )
    for name, src in sources.items():
        if name not in group.names:
            raise InputError(
                f"camera {name!r} is not in the calibration (it has {', '.join(group.names)})",
                path=calib_path,
            )
        want = group[name].size
        if tuple(src.size) != tuple(want):
            nums = src.frame_numbers
            first = nums[0] if nums else 1
            raise InputError(
                f"images are {src.size[0]}x{src.size[1]} but the calibration says "
                f"{want[0]}x{want[1]}",
                path=str(src.path),
                where=f"camera {name}, frame {first}",
            )
    return group.subset(list(sources))


def _detect_all(
    pool: ThreadPoolExecutor | None, images: list[np.ndarray | None], glove: Glove
) -> list:
    if pool is None:
        return [None if im is None else detect(im, glove) for im in images]
    futs = [None if im is None else pool.submit(detect, im, glove) for im in images]
    return [None if f is None else f.result() for f in futs]


def run_track(
    calib: str | os.PathLike | CameraGroup,
    sources: Mapping[str, str | os.PathLike | FrameSource],
    glove: Glove | str | os.PathLike | None = None,
    subject: Subject | None = None,
    progress: Callable[[int, int], None] | None = None,
    cancel: Callable[[], bool] | None = None,
    *,
    table: ConstraintTable | None = None,
    config: Points3dConfig | None = None,
    fps: float | None = None,
    prefetch: int = 2,
    workers: int = 2,
    fit_chunk: int = FIT_CHUNK,
) -> tuple[dict, PointsTake, dict[str, Any]]:
    """Track a take: {camera name: source spec} -> (track dict, points take, stats).

    calib: a calibration file (`camera.load_calibration`) or a CameraGroup.  sources: per camera a
    folder of numbered images, a pattern, or a video (`sources.open_sources`; ``sbs:PATH`` gives
    two cameras).  glove: a Glove, a glove file or None (the paper's glove).  subject: the hand
    (default 189 x 84 mm, right).  progress(done, total) after each frame; cancel() returning True
    stops the run with `errors.Cancelled` (nothing is returned, so nothing is written).
    fit_chunk: frames fitted together (module docstring); 1 fits frame by frame with FastFitter.
    prefetch: frames decoded ahead per camera; workers: images detected at once.

    The track dict is the track file (`io.files.track_dict`: poses, joints, goals, status, ER) with
    per-frame extras ``reprojection_px`` (RMS over the points, px), ``markers_seen`` (3-D points),
    ``views`` (markers detected per camera) and the fit's ``iterations``/``converged``.  The points
    take has per-point ``reprojection_px`` and ``cameras`` extras.  stats: ``frames``, ``seconds``,
    ``pairs_per_s``, per stage seconds (``decode``, ``detect``, ``triangulate``, ``fit``),
    ``dropped`` (points over the reprojection threshold), ``ambiguous`` (identity undecided),
    ``partial`` (views disagreeing on a patch's size), ``missing`` (notes on frames a camera
    lacks).
    """
    group, calib_path = _load_group(calib)
    srcs = open_sources(sources)
    sub = check_cameras(group, srcs, calib_path)
    names = list(srcs)
    glove = as_glove(glove)
    subject = subject or subject_from_size()
    table = table or default_table()
    from ..fit.common import er, status_of
    from ..fit.fast import FastFitter
    from ..fit.fast import solve as fast_solve

    pairing = pair_frames(srcs, prefetch=prefetch, same_size=False)
    total = len(pairing)
    if total == 0:
        raise InputError("no frames in the sources")
    if fps is None:
        fps = next((s.fps for s in srcs.values() if s.fps), None) or 30.0
    tri = PointTriangulator(sub, POINT_NAMES, config)
    fitter = FastFitter(subject, table) if fit_chunk <= 1 else None
    acc = _Frames()
    times = dict.fromkeys(STAGES, 0.0)
    fit_time = [0.0]
    context: list[np.ndarray] = []  # the last complete frame's goals, for the next chunk

    def fit_chunk_of(goals: list[np.ndarray]) -> list[tuple[Pose, dict]]:
        t = time.perf_counter()
        if fitter is not None:  # warm-started from the previous frame's fit
            out = [fitter.step(g) for g in goals]
        else:
            g = np.stack(context + goals)
            pose, info = fast_solve(subject, g, table)
            k = len(context)
            out = [(pose[i], info[i]) for i in range(k, len(g))]
            full = [i for i, x in enumerate(goals) if np.isfinite(x).all()]
            if full:
                context[:] = [goals[full[-1]]]
        fit_time[0] += time.perf_counter() - t
        return out

    # Detection runs in a pool (one image per worker); the fit runs in its own thread, chunk after
    # chunk in order, while the next frames are decoded, detected and triangulated.
    pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None
    fit_pool = ThreadPoolExecutor(max_workers=1)
    fits = []
    chunk: list[np.ndarray] = []
    step = max(int(fit_chunk), 1)
    t_start = time.perf_counter()
    try:
        it = iter(pairing)
        while True:
            if cancel is not None and cancel():
                raise Cancelled()
            t0 = time.perf_counter()
            nxt = next(it, None)
            t1 = time.perf_counter()
            times["decode"] += t1 - t0
            if nxt is None:
                break
            number, views = nxt
            images = [views[n] for n in names]
            dets = _detect_all(pool, images, glove)
            t2 = time.perf_counter()
            fp = tri.step(dets)
            t3 = time.perf_counter()
            times["detect"] += t2 - t1
            times["triangulate"] += t3 - t2
            chunk.append(fp.points.copy())
            if len(chunk) >= step:
                fits.append(fit_pool.submit(fit_chunk_of, chunk))
                chunk = []
            acc.numbers.append(int(number))
            acc.goals.append(fp.points)
            acc.confidence.append(fp.confidence)
            acc.reproj.append(fp.reprojection_px)
            acc.cams.append(fp.cameras)
            acc.views.append(
                {
                    n: (None if d is None else int(sum(bool(v) for v in d.values())))
                    for n, d in zip(names, dets)
                }
            )
            if progress is not None:
                progress(len(acc.numbers), total)
        if chunk:
            fits.append(fit_pool.submit(fit_chunk_of, chunk))
        for f in fits:
            for pose, info in f.result():
                acc.poses.append(pose)
                acc.info.append(info)
    finally:
        for f in fits:
            f.cancel()
        fit_pool.shutdown(wait=True)
        if pool is not None:
            pool.shutdown(wait=True)
    times["fit"] = fit_time[0]
    seconds = time.perf_counter() - t_start
    n = len(acc.numbers)
    if n == 0:
        raise InputError("no frames could be read from the sources")
    goals = np.stack(acc.goals)
    pose = Pose.concat(acc.poses)
    kin = forward(subject, pose)
    reproj = np.stack(acc.reproj)
    cams = np.stack(acc.cams)
    extra = []
    for i in range(n):
        r = reproj[i][np.isfinite(reproj[i])]
        extra.append(
            {
                "reprojection_px": round(float(np.sqrt(np.mean(r**2))), 4) if r.size else None,
                "markers_seen": int(np.isfinite(goals[i]).all(axis=1).sum()),
                "views": acc.views[i],
                **acc.info[i],
            }
        )
    track = track_dict(
        subject,
        pose,
        kin,
        frames=acc.numbers,
        fps=fps,
        goals=goals,
        status=status_of(goals),
        er=er(subject, kin.points, goals),
        extra=extra,
        meta={"method": "fast", "cameras": names},
    )
    pextra = [
        {
            "reprojection_px": {
                k: (None if not np.isfinite(reproj[i, j]) else round(float(reproj[i, j]), 4))
                for j, k in enumerate(POINT_NAMES)
            },
            "cameras": {k: int(cams[i, j]) for j, k in enumerate(POINT_NAMES)},
        }
        for i in range(n)
    ]
    take = PointsTake(np.asarray(acc.numbers), goals, np.stack(acc.confidence), float(fps), pextra)
    stats: dict[str, Any] = {
        "frames": n,
        "cameras": names,
        "seconds": seconds,
        "pairs_per_s": n / max(seconds, 1e-9),
        **times,
        "dropped": tri.stats["dropped"],
        "ambiguous": tri.stats["ambiguous"],
        "partial": tri.stats["partial"],
        "missing": pairing.summary(),
    }
    return track, take, stats


def default_points_path(track_path: str | os.PathLike) -> Path:
    """TRACK.json -> TRACK.points.json beside it (CONTRACT.md: the points file next to it)."""
    p = Path(track_path)
    stem = p.name[:-5] if p.name.lower().endswith(".json") else p.name
    return p.with_name(stem + ".points.json")


__all__ = ["STAGES", "check_cameras", "default_points_path", "run_track"]
