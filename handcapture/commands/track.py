"""`handcapture track`: frames -> markers -> 3-D points -> fitted hand (track + points files)."""

from __future__ import annotations

from .common import add_subject_args, load_subject, load_table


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


def run(args) -> int:
    import contextlib
    import dataclasses
    import json
    import sys
    from pathlib import Path

    from ..errors import InputError
    from ..io.atomic import _clean, atomic_path, check_writable
    from ..io.files import points_dict
    from ..vision.points3d import Points3dConfig
    from ..vision.track import default_points_path, run_track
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

    track, take, stats = run_track(
        args.calib, views, args.glove, subject, on_progress, table=table, config=cfg, fps=args.fps
    )
    if bar is not None:
        for _ in bar:
            pass
    # Both files appear together or not at all.
    with contextlib.ExitStack() as stack:
        t_tmp = stack.enter_context(atomic_path(out))
        p_tmp = stack.enter_context(atomic_path(pts))
        for path, data in ((t_tmp, track), (p_tmp, points_dict(take))):
            text = json.dumps(_clean(data), indent=1, ensure_ascii=False, allow_nan=False)
            Path(path).write_text(text + "\n", encoding="utf-8")
    status = [f["status"] for f in track["frames"]]
    n = stats["frames"]
    for line in stats["missing"]:
        print(f"track: {line}", file=sys.stderr)
    print(
        f"track: {n} frames from {len(stats['cameras'])} cameras in {stats['seconds']:.2f} s "
        f"({stats['pairs_per_s']:,.0f} frames/s); {status.count('ok')} ok, "
        f"{status.count('predicted')} predicted, {status.count('failed')} failed; "
        f"points left out: {stats['dropped']} over {args.max_reprojection:g} px reprojection, "
        f"{stats['partial']} partly hidden, {stats['ambiguous']} ambiguous; "
        f"wrote {out} and {pts}",
        file=sys.stderr,
    )
    return 0
