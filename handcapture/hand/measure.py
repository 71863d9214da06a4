"""A subject measured from 21 joint positions (e.g. motion-capture or dataset labels)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .model import DIGITS, JOINT_INDEX, Digit, Subject, subject_from_size


def hand_frames(joints: np.ndarray, side: str = "right") -> np.ndarray:
    """(F, 3, 3) world-from-hand rotations from joints (F, 21, 3): +y wrist -> middle MP, +z palmar.

    For a left hand the returned frame is the mirrored one the model uses (its x is ulnar), so that
    local coordinates can be compared with the right-hand model after flipping x.
    """
    j = np.asarray(joints, dtype=float)
    w = j[:, JOINT_INDEX["wrist"]]
    y = j[:, JOINT_INDEX["middle_mp"]] - w
    with np.errstate(invalid="ignore", divide="ignore"):  # coincident joints: the caller says so
        y /= np.linalg.norm(y, axis=1, keepdims=True)
    radial = j[:, JOINT_INDEX["index_mp"]] - j[:, JOINT_INDEX["little_mp"]]
    z = np.cross(radial, y) if side == "right" else np.cross(y, radial)
    with np.errstate(invalid="ignore", divide="ignore"):
        z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=2)


def subject_from_joints(joints: np.ndarray, side: str = "right", where: str = "joints") -> Subject:
    """Segment lengths and palm geometry (mean over frames) from (F, 21, 3) joints in mm.

    MP and CMC positions are taken in the hand frame of each frame and averaged (a rigid palm,
    Postulate 3; they keep their measured palmar offsets).  Hand length is read as wrist -> middle
    tip along the straightened finger, breadth from the MP spread by Buchholz's ratios.  Finger rest
    splays and the thumb mounting keep the Buchholz defaults.
    """
    j = np.asarray(joints, dtype=float)
    if j.ndim != 3 or j.shape[1:] != (21, 3):
        raise InputError(f"expected 21 joints per frame, got shape {j.shape[1:]}", where=where)
    if not np.all(np.isfinite(j)):
        raise InputError("joints must be finite numbers", where=where)
    r = hand_frames(j, side)
    w = j[:, JOINT_INDEX["wrist"]]
    local = np.einsum("fji,fkj->fki", r, j - w[:, None])  # R^T (p - w)
    if side == "left":
        local[..., 0] *= -1
    seg = {}
    for d in DIGITS:
        names = (
            ("thumb_cmc", "thumb_mp", "thumb_ip", "thumb_tip")
            if d == "thumb"
            else tuple(f"{d}_{k}" for k in ("mp", "pip", "dip", "tip"))
        )
        idx = [JOINT_INDEX[n] for n in names]
        lengths = np.linalg.norm(np.diff(j[:, idx], axis=1), axis=2).mean(axis=0)
        if np.any(lengths <= 1.0):
            raise InputError(
                f"{d}: a segment is shorter than 1 mm ({lengths.round(2).tolist()})", where=where
            )
        seg[d] = (local[:, idx[0]].mean(axis=0), tuple(float(x) for x in lengths))
    # Buchholz's wrist -> middle-tip chain is 0.99 HL (0.073 + 0.373 + 0.544), not all of HL: divide
    # by that fraction so that a subject_from_size hand measures back to its own HL (and splays).
    ref = subject_from_size()
    chain = float(np.linalg.norm(ref.digits["middle"].base) + sum(ref.digits["middle"].lengths))
    hl = float(np.linalg.norm(seg["middle"][0]) + sum(seg["middle"][1])) * ref.length_mm / chain
    spread = float(seg["index"][0][0] - seg["little"][0][0])
    hb = spread / (0.252 + 0.402)  # Buchholz: index MP at +0.252 HB, little MP at -0.402 HB
    if hl <= 0 or hb <= 0:
        raise InputError(
            "joints do not look like a hand (non-positive length or breadth)", where=where
        )
    base = subject_from_size(hl, hb, side)
    digits = {}
    for d in DIGITS:
        pos, lengths = seg[d]
        digits[d] = Digit(tuple(float(x) for x in pos), lengths, base.digits[d].rest)  # type: ignore[arg-type]
    return Subject(side, hl, hb, digits, base.thumb_mount, dict(base.marker_offsets))
