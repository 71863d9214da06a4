"""Labels of the Stereo Hand Pose Tracking Benchmark (STB; Zhang et al., ICIP 2017) -> our 21 joints.

STB labels 21 points per frame in mm, in the left Bumblebee2 camera's frame (OpenCV axes: x right,
y down, z forward), in this order: the palm centre, then little, ring, middle and index finger
(mcp, pip, dip, tip each), then the thumb (mcp, pip, dip, tip).  Its hand is a LEFT hand, and its
skeleton is a fixed one fitted to the images (bone lengths constant over a sequence).

Two things differ from our joints (handcapture.hand.model.JOINT_NAMES) and are mapped here:

* Thumb names.  STB's thumb "mcp, pip, dip, tip" are the thumb's four chain points from its base,
  which in clinical naming (and ours) are the CMC, MP, IP joints and the tip:
  thumb_mcp -> thumb_cmc, thumb_pip -> thumb_mp, thumb_dip -> thumb_ip, thumb_tip -> thumb_tip.
  (Its "thumb mcp" sits 18 mm proximal of the palm centre, beside the wrist: a CMC, not an MP.)
* No wrist.  STB gives a palm centre instead.  The wrist is put where the paper's hand axis says
  (Figure 2, constraint 4: abduction is "referenced by the axis of the hand running through the
  third metacarpal bone M(III) and finger III"): on the line of finger III in the palm plane,
  proximal of the middle MCP, at Buchholz's wrist -> MP(III) distance,

      wrist = middle_mcp - 0.446 HL * a,

  where a is the unit direction of finger III's first phalanx projected onto the palm plane (the
  median over the frames whose MP flexion is under 60 degrees; constant in the palm's frame, the
  palm being rigid), 0.446 HL = (0.073 + 0.373) HL is the wrist -> CMC(III) -> MP(III) distance of
  Buchholz et al. 1992 (the model's own palm, `subject_from_size`), and the hand length HL is
  estimated from the labelled phalanges: HL = sum of the 12 finger phalanx lengths / the sum of their
  Buchholz ratios.  The wrist stays in the palm plane (STB's palm is planar).
  On B1Counting: HL = 157.2 mm, and finger III runs 10.6 degrees (8.5 on the first 300 frames)
  ulnar of the palm-centre line, so this wrist is 11-14 mm from the plain reading
  ``palm_centre + c (palm_centre - middle_mcp)`` with c = 0.446 HL / |palm_centre - middle_mcp| - 1
  = 0.796 (method "palm-line").  With that wrist finger III is off the hand axis, which Postulate 2
  forbids, and the fit must turn the palm to reach the middle tip (docs/bench/stb.md: the error of
  the 14 non-goal joints grows by a quarter).
  Method "ring-midpoint" is a convention of other work (the palm centre halfway between the wrist
  and the ring MCP: wrist = ring_mcp + 2 (palm_centre - ring_mcp)); it fits about as well as ours.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..hand.model import FINGERS, JOINT_INDEX, JOINT_NAMES, subject_from_size

#: STB's 21 labels in their file order.
STB_NAMES: tuple[str, ...] = (
    "palm_center",
    *(
        f"{d}_{k}"
        for d in ("little", "ring", "middle", "index", "thumb")
        for k in ("mcp", "pip", "dip", "tip")
    ),
)
STB_INDEX: dict[str, int] = {n: i for i, n in enumerate(STB_NAMES)}

#: Our joint -> the STB label it is (the wrist is derived: `wrist_from_palm`).
JOINT_FROM_STB: dict[str, str] = {
    "thumb_cmc": "thumb_mcp",
    "thumb_mp": "thumb_pip",
    "thumb_ip": "thumb_dip",
    "thumb_tip": "thumb_tip",
    **{
        f"{f}_{k}": f"{f}_{'mcp' if k == 'mp' else k}"
        for f in FINGERS
        for k in ("mp", "pip", "dip", "tip")
    },
}

#: STB's hand is a left hand.
SIDE = "left"


@dataclasses.dataclass
class StbTake:
    """One STB sequence: frames (F,) int, labels (F, 21, 3) mm in `STB_NAMES` order (left camera)."""

    frames: np.ndarray
    labels: np.ndarray

    def __len__(self) -> int:
        return len(self.frames)


def read_stb_csv(path: str | Path, max_frames: int | None = None) -> StbTake:
    """Read a CSV of STB labels: a header ``frame,palm_center_x,...,thumb_tip_z`` then one row per
    frame (mm).  `max_frames`: read only the first rows.  Bad files raise a one-line InputError."""
    p = str(path)
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().strip().split(",")
            want = ["frame", *(f"{n}_{a}" for n in STB_NAMES for a in "xyz")]
            if header != want:
                bad = next((h for h, w in zip(header, want) if h != w), f"{len(header)} columns")
                raise InputError(f"not an STB joints CSV (header: {bad!r})", path=p, where="line 1")
            rows = []
            for line_no, line in enumerate(f, start=2):
                if max_frames is not None and len(rows) >= max_frames:
                    break
                if not line.strip():
                    continue
                cells = line.split(",")
                if len(cells) != 64:
                    raise InputError(
                        f"expected 64 values, got {len(cells)}", path=p, where=f"line {line_no}"
                    )
                try:
                    rows.append([float(c) for c in cells])
                except ValueError:
                    raise InputError("not a number", path=p, where=f"line {line_no}") from None
    except FileNotFoundError:
        raise InputError("no such file", path=p) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read ({e})", path=p) from None
    if not rows:
        raise InputError("no frames", path=p)
    a = np.asarray(rows)
    if not np.all(np.isfinite(a)):
        line = 2 + int(np.nonzero(~np.isfinite(a).all(axis=1))[0][0])
        raise InputError("a value is not finite", path=p, where=f"line {line}")
    return StbTake(a[:, 0].astype(int), a[:, 1:].reshape(-1, 21, 3))


def hand_length_from_labels(labels: np.ndarray) -> float:
    """Hand length HL (mm) from the labelled finger phalanges over their Buchholz ratios."""
    lab = np.asarray(labels, dtype=float).reshape(-1, 21, 3)
    ref = subject_from_size(1.0, 1.0)  # lengths as fractions of HL
    total, ratio = 0.0, 0.0
    for f in FINGERS:
        idx = [STB_INDEX[f"{f}_{k}"] for k in ("mcp", "pip", "dip", "tip")]
        total += float(np.linalg.norm(np.diff(lab[:, idx], axis=1), axis=2).sum(axis=1).mean())
        ratio += sum(ref.digits[f].lengths)
    return total / ratio


#: How `wrist_from_palm` places the wrist (module docstring).
WRIST_METHODS = ("finger3", "palm-line", "ring-midpoint")


def palm_frames(labels: np.ndarray) -> np.ndarray:
    """(F, 3, 3) camera-from-palm rotations from STB labels (no wrist needed): x radial (little ->
    index MCP), z normal to the palm plane (through the MCPs and the palm centre), y = z x x."""
    lab = np.asarray(labels, dtype=float).reshape(-1, 21, 3)
    x = lab[:, STB_INDEX["index_mcp"]] - lab[:, STB_INDEX["little_mcp"]]
    z = np.cross(x, lab[:, STB_INDEX["middle_mcp"]] - lab[:, STB_INDEX["palm_center"]])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=2)


def finger3_direction(labels: np.ndarray) -> np.ndarray | None:
    """(3,) unit direction of finger III in the palm frame (`palm_frames`), or None if every frame
    has the middle MP flexed over 60 degrees (its first phalanx then says little about the axis)."""
    lab = np.asarray(labels, dtype=float).reshape(-1, 21, 3)
    p1 = lab[:, STB_INDEX["middle_pip"]] - lab[:, STB_INDEX["middle_mcp"]]
    loc = np.einsum("fji,fj->fi", palm_frames(lab), p1)  # R^T p1
    ok = np.hypot(loc[:, 0], loc[:, 1]) > 0.5 * np.linalg.norm(p1, axis=1)  # MP flexion < 60 deg
    if not np.any(ok):
        return None
    a = float(np.median(np.arctan2(loc[ok, 0], loc[ok, 1])))
    return np.array([math.sin(a), math.cos(a), 0.0])


def wrist_from_palm(
    labels: np.ndarray, hand_length: float | None = None, method: str = "finger3"
) -> np.ndarray:
    """(F, 3) wrist joint centres (mm) from STB labels (F, 21, 3): see the module docstring.

    hand_length: HL in mm (default: `hand_length_from_labels` over all the frames given).
    method: "finger3" (default; falls back to "palm-line" when finger III is never straight
    enough to show its direction), "palm-line" or "ring-midpoint".
    """
    lab = np.asarray(labels, dtype=float).reshape(-1, 21, 3)
    if method not in WRIST_METHODS:
        raise InputError(f"wrist method must be one of {', '.join(WRIST_METHODS)}, not {method!r}")
    pc, mcp = lab[:, STB_INDEX["palm_center"]], lab[:, STB_INDEX["middle_mcp"]]
    if method == "ring-midpoint":
        ring = lab[:, STB_INDEX["ring_mcp"]]
        return ring + 2.0 * (pc - ring)
    hl = hand_length_from_labels(lab) if hand_length is None else float(hand_length)
    if not (math.isfinite(hl) and hl > 0):
        raise InputError(f"hand length must be a positive number of mm, got {hl}")
    ref = subject_from_size(1.0, 1.0)
    wrist_to_mp = float(np.linalg.norm(ref.digits["middle"].base)) * hl  # 0.446 HL
    axis = finger3_direction(lab) if method == "finger3" else None
    if axis is not None:
        return mcp - np.einsum("fij,j->fi", palm_frames(lab), axis) * wrist_to_mp
    d = pc - mcp  # palm-line: on the line middle MCP -> palm centre
    n = np.linalg.norm(d, axis=1, keepdims=True)
    if np.any(n < 1.0):
        raise InputError("palm centre and middle MCP coincide: cannot place the wrist")
    return mcp + d / n * wrist_to_mp


def joints_from_stb(
    labels: np.ndarray, hand_length: float | None = None, wrist: str = "finger3"
) -> np.ndarray:
    """(F, 21, 3) our joints (`JOINT_NAMES` order, mm, STB's camera frame) from STB labels (F, 21, 3);
    `wrist` is the `wrist_from_palm` method."""
    lab = np.asarray(labels, dtype=float).reshape(-1, 21, 3)
    out = np.empty_like(lab)
    out[:, JOINT_INDEX["wrist"]] = wrist_from_palm(lab, hand_length, wrist)
    for ours, theirs in JOINT_FROM_STB.items():
        out[:, JOINT_INDEX[ours]] = lab[:, STB_INDEX[theirs]]
    return out


__all__ = [
    "JOINT_FROM_STB",
    "JOINT_NAMES",
    "SIDE",
    "STB_NAMES",
    "StbTake",
    "WRIST_METHODS",
    "finger3_direction",
    "hand_length_from_labels",
    "joints_from_stb",
    "palm_frames",
    "read_stb_csv",
    "wrist_from_palm",
]
