"""`handcapture poses`: list the named poses."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("poses", help="list the named poses", description="List the named poses.")
    p.add_argument("--json", action="store_true", help="print a JSON list")
    p.set_defaults(run=run)


def run(args) -> int:
    import json

    from ..hand import poses

    rows = [(n, poses.describe(n)) for n in poses.names()]
    if args.json:
        print(json.dumps([{"name": n, "description": d} for n, d in rows], indent=1))
    else:
        w = max(len(n) for n, _ in rows)
        for n, d in rows:
            print(f"{n:<{w}}  {d}")
    return 0
