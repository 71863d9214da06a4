"""`handcapture subject`: a subject (hand size) profile from length/breadth or measured joints."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser(
        "subject",
        help="build a subject (hand size) profile",
        description="Build a subject TOML from hand length and breadth (Buchholz et al. 1992) or from "
        "21 measured joints (a track file, or a JSON with frames[].joints).",
    )
    p.add_argument(
        "--hand-length", type=float, metavar="MM", help="wrist crease to middle fingertip, mm"
    )
    p.add_argument("--hand-breadth", type=float, metavar="MM", help="across the MP joints, mm")
    p.add_argument("--joints", metavar="FILE", help="track or joints JSON with 21 joints per frame")
    p.add_argument("--side", choices=("right", "left"), default="right")
    p.add_argument("-o", "--output", required=True, metavar="SUBJECT.toml")
    p.set_defaults(run=run)


def _joints_from_json(path: str):
    import numpy as np

    from ..errors import InputError
    from ..hand.model import JOINT_NAMES
    from ..io.atomic import read_json
    from ..io.files import _vec3

    data = read_json(path, allow_nonfinite=True)  # a NaN is reported with its frame and joint
    frames = data.get("frames") if isinstance(data, dict) else None
    if not isinstance(frames, list) or not frames:
        raise InputError("missing 'frames' (a non-empty list)", path=path, where="frames")
    out = []
    for i, fr in enumerate(frames):
        n = fr.get("frame", i + 1) if isinstance(fr, dict) else i + 1
        j = fr.get("joints") if isinstance(fr, dict) else None
        if not isinstance(j, dict):
            raise InputError("missing 'joints' (an object)", path=path, where=f"frame {n}")
        unknown = set(j) - set(JOINT_NAMES)
        if unknown:
            raise InputError(f"unknown joint {sorted(unknown)[0]!r}", path=path, where=f"frame {n}")
        missing = [k for k in JOINT_NAMES if j.get(k) is None]
        if missing:
            raise InputError(f"missing joint {missing[0]!r}", path=path, where=f"frame {n}")
        out.append([_vec3(j[k], path, f"frame {n}, {k}") for k in JOINT_NAMES])
    return np.asarray(out)


def run(args) -> int:
    import sys

    from ..errors import InputError
    from ..hand.measure import subject_from_joints
    from ..hand.model import subject_from_size
    from ..io.atomic import check_writable
    from ..io.files import HAND_SIZE_MM, write_subject

    check_writable(args.output)
    if args.joints:
        if args.hand_length or args.hand_breadth:
            raise InputError("give either --joints or --hand-length/--hand-breadth, not both")
        joints = _joints_from_json(args.joints)
        s = subject_from_joints(joints, args.side, where=args.joints)
        lo, hi = HAND_SIZE_MM
        if not (lo <= s.length_mm <= hi and lo <= s.breadth_mm <= hi):  # as read_subject checks
            raise InputError(
                f"the joints give a hand {s.length_mm:.4g} x {s.breadth_mm:.4g} mm, outside "
                f"{lo:g}-{hi:g} mm (are they in mm?)",
                path=args.joints,
            )
        note = f"measured from {len(joints)} frame(s) of 21 joints in {args.joints}"
    else:
        if args.hand_length is None or args.hand_breadth is None:
            raise InputError("needs --hand-length and --hand-breadth (mm), or --joints FILE")
        for k, v in (("--hand-length", args.hand_length), ("--hand-breadth", args.hand_breadth)):
            if not (30 <= v <= 400):
                raise InputError(f"{k} must be between 30 and 400 mm, got {v}")
        s = subject_from_size(args.hand_length, args.hand_breadth, args.side)
        note = f"Buchholz et al. 1992 proportions for HL {args.hand_length} mm, HB {args.hand_breadth} mm"
    write_subject(args.output, s, note)
    print(f"subject: wrote {args.output} ({note})", file=sys.stderr)
    return 0
