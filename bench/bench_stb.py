"""Real data: fit the STB B1Counting labels from their 7 characteristic points; error of the rest.

STB (Zhang et al. 2017) labels 21 joints per frame of a real (left) hand.  We map them onto our
joints (handcapture.io.stb: thumb names, a wrist derived from the palm centre), measure a subject
from them (hand.measure.subject_from_joints, zero marker offsets: the labels are joint centres),
give the fast fit only the paper's seven characteristic points (Postulate 4: five tips, the little
MP and the wrist) and report how far the 14 other joints land from their labels, in mm.

    .venv/bin/python bench/bench_stb.py          # all 1500 frames; writes docs/bench/stb.md

Reads ../shared/data/stb-B1Counting-stereo/B1Counting_BB_joints_mm.csv when it is there, else the
300-frame subset in tests/data/.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handcapture.fit import fit_take  # noqa: E402
from handcapture.hand.constraints import default_table  # noqa: E402
from handcapture.hand.measure import subject_from_joints  # noqa: E402
from handcapture.hand.model import FINGERS, JOINT_INDEX, JOINT_NAMES, POINT_NAMES  # noqa: E402
from handcapture.io import stb  # noqa: E402

FULL = ROOT.parent / "shared" / "data" / "stb-B1Counting-stereo" / "B1Counting_BB_joints_mm.csv"
SUBSET = ROOT / "tests" / "data" / "stb-B1Counting-stereo" / "B1Counting_BB_joints_mm_first300.csv"
OUT = ROOT / "docs" / "bench" / "stb.md"

OTHERS = [n for n in JOINT_NAMES if n not in POINT_NAMES]
GROUPS = {
    "thumb (CMC, MP, IP)": ["thumb_cmc", "thumb_mp", "thumb_ip"],
    "finger MPs (index, middle, ring)": ["index_mp", "middle_mp", "ring_mp"],
    "PIPs": [f"{f}_pip" for f in FINGERS],
    "DIPs": [f"{f}_dip" for f in FINGERS],
    "all 14": OTHERS,
}


def run(labels: np.ndarray, wrist: str, table, label: str) -> dict:
    j = stb.joints_from_stb(labels, wrist=wrist)
    s = subject_from_joints(j, stb.SIDE)
    s = dataclasses.replace(s, marker_offsets={k: (0.0, 0.0, 0.0) for k in POINT_NAMES})
    goals = j[:, [JOINT_INDEX[n] for n in POINT_NAMES]]
    t0 = time.perf_counter()
    res = fit_take(s, goals, method="fast", table=table)
    sec = time.perf_counter() - t0
    err = np.linalg.norm(res.kin.joints - j, axis=2)
    return {
        "label": label,
        "err": {n: err[:, JOINT_INDEX[n]] for n in JOINT_NAMES},
        "resid": res.residual_mm,
        "er": res.er,
        "seconds": sec,
        "subject": s,
    }


def _stats(x: np.ndarray) -> str:
    return f"{x.mean():.1f} | {np.median(x):.1f} | {x.max():.1f}"


def dip_pip_ratios(labels: np.ndarray) -> dict[str, float]:
    """Median DIP / PIP flexion of the labels, per finger (frames with PIP flexed over 20 deg)."""

    def angle(a, b):
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        b = b / np.linalg.norm(b, axis=-1, keepdims=True)
        return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1)))

    out = {}
    ix = stb.STB_INDEX
    for f in FINGERS:
        m, p, d, t = (labels[:, ix[f"{f}_{k}"]] for k in ("mcp", "pip", "dip", "tip"))
        pip, dip = angle(p - m, d - p), angle(d - p, t - d)
        bent = pip > 20
        out[f] = float(np.median(dip[bent] / pip[bent]))
    return out


def main() -> int:
    src = FULL if FULL.exists() else SUBSET
    take = stb.read_stb_csv(src)
    lab = take.labels
    t = default_table()
    runs = [
        run(
            lab,
            "finger3",
            t,
            "default: wrist on finger III's line, DIP = 2/3 PIP, hard thumb couplings",
        ),
        run(lab, "palm-line", t, "wrist on the middle MCP -> palm centre line"),
        run(lab, "ring-midpoint", t, "wrist = ring MCP + 2 (palm centre - ring MCP)"),
        run(lab, "finger3", t.with_ratio(0.75), "DIP = 0.75 PIP (Figure 11's ratio)"),
        run(lab, "finger3", t.with_thumb_mode("soft"), "thumb couplings soft (a prior)"),
    ]
    base = runs[0]
    n = len(take)
    s = base["subject"]
    hl = stb.hand_length_from_labels(lab)
    axis = stb.finger3_direction(lab)
    lines = [
        "## STB B1Counting: fit from the 7 characteristic points (real labels)",
        "",
        f"`bench/bench_stb.py` on {n} frames of `{src.name}` (STB, Zhang et al. 2017; a left hand, a "
        "fixed labelled skeleton). The labels are mapped onto our 21 joints (`handcapture/io/stb.py`: "
        "STB's thumb mcp/pip/dip/tip are our thumb_cmc/mp/ip/tip; the wrist, which STB does not label, "
        f"is placed on finger III's line at Buchholz's 0.446 HL from the middle MCP; HL = {hl:.1f} mm from "
        f"the phalanges, finger III {np.degrees(np.arctan2(axis[0], axis[1])):.1f} deg off the "
        "palm-centre line). A subject is measured from the labels "
        f"(`subject_from_joints`: HL {s.length_mm:.1f} mm, HB {s.breadth_mm:.1f} mm, zero marker "
        "offsets), the fast fit sees only the paper's 7 characteristic points (5 tips, little MP, "
        "wrist) and the table gives the distance of the **14 other joints** from their labels (mm).",
        "",
        "| joint group (default run) | mean | median | max |",
        "|---|---|---|---|",
    ]
    for g, names in GROUPS.items():
        x = np.concatenate([base["err"][k] for k in names])
        lines.append(f"| {g} | {_stats(x)} |")
    lines += ["", "| joint | mean | median | max |", "|---|---|---|---|"]
    for k in OTHERS:
        lines.append(f"| {k} | {_stats(base['err'][k])} |")
    r = base["resid"]
    lines += [
        "",
        "Goal residuals (fitted point to its label, mm, mean / max): "
        + ", ".join(
            f"{p} {np.nanmean(r[:, i]):.1f} / {np.nanmax(r[:, i]):.1f}"
            for i, p in enumerate(POINT_NAMES)
        )
        + f". ER mean {np.nanmean(base['er']):.4f}, median {np.nanmedian(base['er']):.4f} (the paper: "
        "0.023 average over its samples).",
        "",
        "Variants (all 14 non-goal joints, mm):",
        "",
        "| run | mean | median | max | thumb mean | fingers mean | ER mean | fit s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    thumb = GROUPS["thumb (CMC, MP, IP)"]
    fingers = [k for k in OTHERS if k not in thumb]
    for v in runs:
        x = np.concatenate([v["err"][k] for k in OTHERS])
        th = np.concatenate([v["err"][k] for k in thumb])
        fi = np.concatenate([v["err"][k] for k in fingers])
        lines.append(
            f"| {v['label']} | {_stats(x)} | {th.mean():.1f} | {fi.mean():.1f} | "
            f"{np.nanmean(v['er']):.4f} | {v['seconds']:.2f} |"
        )
    ratios = dip_pip_ratios(lab)
    # the thumb ambiguity: the frame whose thumb IP is farthest off while its tip is reached (< 5 mm)
    reached = base["resid"][:, POINT_NAMES.index("thumb_tip")] < 5.0
    worst_thumb = int(np.argmax(np.where(reached, base["err"]["thumb_ip"], -1.0)))
    lines += [
        "",
        "What limits it: the thumb, first. Its couplings (MP.x = 2 (W1.x - 30), MP.y = 1.4 W1.z) and "
        "its fixed mounting are the paper's, not this hand's, and a tip alone does not fix a thumb: "
        f"in frame {worst_thumb} the fitted thumb tip is {r[worst_thumb, POINT_NAMES.index('thumb_tip')]:.1f} mm "
        f"from its label while the thumb IP is {base['err']['thumb_ip'][worst_thumb]:.1f} mm off. Then the "
        "labelled fingers themselves: their DIP/PIP ratio (median "
        + ", ".join(f"{f} {v:.2f}" for f, v in ratios.items())
        + ") is not constraint 2's 2/3, and the subject keeps Buchholz's rest splays. The largest "
        "finger errors come with large tip residuals (the labelled finger is outside what the "
        "constrained model can reach), not with a tip fitted on a wrong finger. The wrist convention "
        "matters: on the palm-centre line, finger III is off the hand axis, Postulate 2 does not hold "
        "and the palm turns to reach the middle tip.",
        "",
    ]
    text = "\n".join(lines)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
