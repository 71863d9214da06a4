"""`handcapture calibrate`: camera intrinsics + extrinsics from board images (CONTRACT.md)."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser(
        "calibrate",
        help="camera intrinsics + extrinsics from board images",
        description="Calibrate cameras from images of a chessboard or ChArUco board. One NAME=DIR per "
        "camera (DIR: a folder of images, or a quoted glob such as 'shots/left*.jpg'); the digits in "
        "a file name are its frame number, and files with the same frame number in different cameras "
        "are simultaneous views. The first camera is the world frame; lengths are in the board's mm.",
    )
    p.add_argument("cameras", nargs="+", metavar="NAME=DIR", help="one per camera")
    p.add_argument(
        "--pattern",
        required=True,
        metavar="SPEC",
        help="chessboard:COLSxROWS:SQUARE_MM (inner corners) or "
        "charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT (squares; e.g. charuco:7x5:30:22:DICT_4X4_50)",
    )
    p.add_argument(
        "--fix-intrinsics",
        action="store_true",
        help="keep each camera's own intrinsics in the joint refinement (refine poses only)",
    )
    p.add_argument(
        "-o", "--output", required=True, metavar="CALIB.toml", help=".toml (anipose) or .yml/.xml"
    )
    p.set_defaults(run=run)


def parse_sources(items: list[str]) -> dict[str, str]:
    """['left=shots/left', ...] -> {'left': 'shots/left', ...}; InputError on a bad item."""
    from ..errors import InputError

    out: dict[str, str] = {}
    for it in items:
        name, sep, src = it.partition("=")
        name = name.strip()
        if not sep or not name or not src:
            raise InputError(f"expected NAME=DIR, got {it!r}", where="cameras")
        if name in out:
            raise InputError(f"camera {name!r} is given twice", where="cameras")
        out[name] = src
    return out


def run(args) -> int:
    import sys
    from pathlib import Path

    from ..errors import InputError
    from ..io.atomic import check_writable
    from ..vision.board import parse_pattern
    from ..vision.calibrate import calibrate
    from .common import progress

    suffix = Path(args.output).suffix.lower()
    if suffix not in (".toml", ".yml", ".yaml", ".xml"):
        raise InputError("output must end in .toml, .yml, .yaml or .xml", path=args.output)
    check_writable(args.output)
    pattern = parse_pattern(args.pattern)
    sources = parse_sources(args.cameras)

    def log(line: str) -> None:
        print(f"calibrate: {line}", file=sys.stderr, flush=True)

    def bar(items, total, label):
        return progress(items, total, f"calibrate: {label}")

    res = calibrate(pattern, sources, fix_intrinsics=args.fix_intrinsics, log=log, progress=bar)
    if suffix == ".toml":
        res.group.dump(args.output)
    else:
        res.group.dump_opencv(args.output)
    per = ", ".join(f"{n} {e:.3f}" for n, e in res.camera_rms.items())
    log(
        f"wrote {args.output}: {len(res.group)} camera(s), RMS {res.rms:.4f} px ({per}); "
        f"world frame = camera {res.group.names[0]}, mm"
    )
    return 0
