"""Helpers shared by the commands: subjects, constraint tables, progress output."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

from ..errors import InputError

T = TypeVar("T")


def add_subject_args(p) -> None:
    p.add_argument(
        "--subject", metavar="FILE", help="subject TOML (default: 189 x 84 mm right hand)"
    )
    p.add_argument("--side", choices=("right", "left"), help="hand side (overrides the subject's)")
    p.add_argument(
        "--dip-ratio", type=float, metavar="R", help="constraint 2: DIP = R x PIP (default 2/3)"
    )


def load_subject(args):
    import dataclasses

    from ..hand.model import subject_from_size
    from ..io.files import read_subject

    s = read_subject(args.subject) if getattr(args, "subject", None) else subject_from_size()
    if getattr(args, "side", None):
        s = dataclasses.replace(s, side=args.side)
    return s


def load_table(args):
    from ..hand.constraints import default_table

    t = default_table()
    r = getattr(args, "dip_ratio", None)
    if r is not None:
        if not (0 <= r <= 1.5):
            raise InputError(f"--dip-ratio must be between 0 and 1.5, got {r}")
        t = t.with_ratio(r)
    return t


def progress(items: Iterable[T], total: int, label: str, stream=None) -> Iterator[T]:
    """Yield items while showing progress: a bar on a terminal, plain lines (every ~10 %) otherwise."""
    stream = stream or sys.stderr
    tty = hasattr(stream, "isatty") and stream.isatty()
    t0 = time.monotonic()
    step = max(1, total // 10)
    for i, it in enumerate(items):
        yield it
        done = i + 1
        if tty:
            w = 30
            k = int(w * done / max(total, 1))
            rate = done / max(time.monotonic() - t0, 1e-9)
            stream.write(f"\r{label} [{'#' * k}{'.' * (w - k)}] {done}/{total} {rate:,.0f}/s")
            if done == total:
                stream.write("\n")
            stream.flush()
        elif done % step == 0 or done == total:
            stream.write(f"{label}: {done}/{total} ({100 * done // max(total, 1)}%)\n")
            stream.flush()
