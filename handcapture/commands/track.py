"""`handcapture track`: frames -> markers -> 3-D points -> fitted hand (track + points files)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from .common import add_subject_args, load_subject, load_table

RESUME_HELP = (
    "keep a cache of the frames already tracked (.TRACK.json.partial.jsonl beside the track "
    "file, appended every 128 frames); after an interruption (Ctrl-C, a kill, a crash) the same "
    "command with --resume skips the frames in the cache and writes exactly what an "
    "uninterrupted run writes.  A cache made from other inputs (calibration, images, glove, "
    "subject, options or handcapture version) is not used.  The cache is removed after success"
)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "track",
        help="frames -> markers -> 3-D points -> fit",
        description="Find the glove's markers in every camera's frames, triangulate them and fit "
        "the hand (CONTRACT.md).  Writes TRACK.json and the points file next to it "
        "(TRACK.points.json, or --points).",
    )
    p.add_argument("--calib", required=True, metavar="CALIB.toml", help="camera calibration")
    p.add_argument(
        "views",
        nargs="+",
        metavar="NAME=SOURCE",
        help="one per camera: a folder of numbered images, a pattern or a video "
        "(NAME as in the calibration); sbs:PATH for side-by-side stereo",
    )
    p.add_argument("--glove", metavar="GLOVE.toml", help="glove colours (default: the paper's)")
    add_subject_args(p)
    p.add_argument("--fps", type=float, help="frames per second (default: the video's, else 30)")
    p.add_argument(
        "--max-reprojection",
        type=float,
        default=3.0,
        metavar="PX",
        help="drop a 3-D point whose reprojection error exceeds PX (default 3)",
    )
    p.add_argument("-o", "--output", required=True, metavar="TRACK.json")
    p.add_argument("--points", metavar="PATH", help="points file (default TRACK.points.json)")
    p.add_argument("--resume", action="store_true", help=RESUME_HELP)
    p.set_defaults(run=run)


def parse_views(items: list[str]) -> dict[str, str]:
    """NAME=SOURCE arguments -> {name: source}; malformed or repeated -> InputError."""
    from ..errors import InputError

    out: dict[str, str] = {}
    for it in items:
        name, sep, src = it.partition("=")
        name = name.strip()
        if not sep or not name or not src:
            raise InputError(f"expected NAME=SOURCE, got {it!r}")
        if name in out:
            raise InputError(f"camera {name!r} is given twice")
        out[name] = src
    return out


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While a long run lasts, SIGTERM (a kill, a farm's time-out) stops it as Ctrl-C does: the
    temporary files are removed, nothing is half-written, exit status 130 (errors.Cancelled)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run(args) -> int:
    import collections
    import dataclasses
    import sys
    from pathlib import Path

    from ..errors import InputError
    from ..io.atomic import check_writable
    from ..vision.points3d import Points3dConfig
    from ..vision.track import TrackRun, default_points_path, remove_resume_cache, track_to_files
    from .common import progress

    out = check_writable(args.output)
    pts = check_writable(args.points) if args.points else check_writable(default_points_path(out))
    if Path(pts).resolve() == Path(out).resolve():
        raise InputError("the points file and the track file must differ", path=str(pts))
    if not (0 < args.max_reprojection < 1000):
        raise InputError(
            f"--max-reprojection must be a positive number of px, got {args.max_reprojection}"
        )
    if args.fps is not None and not (0 < args.fps < 10000):
        raise InputError(f"--fps must be positive, got {args.fps}")
    views = parse_views(args.views)
    subject, table = load_subject(args), load_table(args)
    cfg = dataclasses.replace(
        Points3dConfig(),
        max_reprojection_px=args.max_reprojection,
        gate_px=max(Points3dConfig().gate_px, 2 * args.max_reprojection),
    )
    bar = None

    def on_progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = progress(iter(range(total)), total, "track")
        next(bar, None)

    status: collections.Counter[str] = collections.Counter()

    def on_frame(fr: dict) -> None:
        status[fr["status"]] += 1

    with sigterm_as_interrupt():
        tr = TrackRun(args.calib, views, args.glove, subject, table=table, config=cfg, fps=args.fps)
        stats = track_to_files(
            tr,
            out,
            pts,
            resume=args.resume,
            progress=on_progress,
            on_frame=on_frame,
            log=lambda line: print(f"track: {line}", file=sys.stderr, flush=True),
        )
    remove_resume_cache(out)  # done: a cache for this output is of no further use
    if bar is not None:
        for _ in bar:
            pass
    n = stats["frames"]
    for line in stats["missing"]:
        print(f"track: {line}", file=sys.stderr)
    print(
        f"track: {n} frames from {len(stats['cameras'])} cameras in {stats['seconds']:.2f} s "
        f"({stats['pairs_per_s']:,.0f} frames/s); {status['ok']} ok, "
        f"{status['predicted']} predicted, {status['failed']} failed; "
        f"points left out: {stats['dropped']} over {args.max_reprojection:g} px reprojection, "
        f"{stats['partial']} partly hidden, {stats['ambiguous']} ambiguous; "
        f"wrote {out} and {pts}",
        file=sys.stderr,
    )
    return 0
