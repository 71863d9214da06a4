"""The paper's Figure 11 parameters per frame as CSV (pure Python).

Figure 11 of Lee & Kunii 1995 prints one fitted frame (ASL "N") as ``position``, ``orientation``,
an (x, y, z) triple per joint ``angle(thumb, W)`` ... ``angle(wrist)`` and ``loc(<finger>.tip)``.
This writes the same parameters, one row per frame:

    frame, status, position.x..z, orientation.x..z,
    angle(thumb.W).x..z, ..., angle(wrist).x..z   (model.ANGLE_NAMES order),
    loc(thumb.tip).x..z, ..., loc(little.tip).x..z

Units are in the column names: positions in mm in the calibration world frame, angles in degrees
(XYZ Euler in the joint's local frame, as in the track file).  Numbers are written as the paper
prints them, with six decimals.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence

import numpy as np

from ..hand.model import ANGLE_NAMES, DIGITS, JOINT_INDEX, Pose, Subject, forward
from .atomic import write_text

TIP_JOINTS: tuple[str, ...] = tuple(f"{d}_tip" for d in DIGITS)


def header() -> list[str]:
    cols = ["frame", "status"]
    cols += [f"position.{a} (mm)" for a in "xyz"]
    cols += [f"orientation.{a} (deg)" for a in "xyz"]
    cols += [f"angle({n}).{a} (deg)" for n in ANGLE_NAMES for a in "xyz"]
    cols += [f"loc({d}.tip).{a} (mm)" for d in DIGITS for a in "xyz"]
    return cols


def tips_of(subject: Subject, pose: Pose) -> np.ndarray:
    """(F, 5, 3) fingertip joints (thumb .. little), world mm, by forward kinematics."""
    kin = forward(subject, pose)
    return kin.joints[:, [JOINT_INDEX[j] for j in TIP_JOINTS]]


def rows(
    frames: Sequence[int],
    pose: Pose,
    tips: np.ndarray,
    status: Sequence[str] | None = None,
) -> list[list[str]]:
    """One list of strings per frame, in `header()` order.  tips: (F, 5, 3) mm."""
    n = len(pose)
    t = np.asarray(tips, dtype=float).reshape(n, len(DIGITS), 3)
    num = np.concatenate(
        [pose.position, pose.orientation, pose.angles.reshape(n, -1), t.reshape(n, -1)], axis=1
    )
    out = []
    for i in range(n):
        st = status[i] if status is not None else "ok"
        out.append([str(int(frames[i])), st, *(f"{v:.6f}" for v in num[i])])
    return out


def figure11_csv(
    frames: Sequence[int],
    pose: Pose,
    tips: np.ndarray,
    status: Sequence[str] | None = None,
) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header())
    w.writerows(rows(frames, pose, tips, status))
    return buf.getvalue()


def write_figure11(
    path: str | os.PathLike,
    frames: Sequence[int],
    pose: Pose,
    *,
    subject: Subject | None = None,
    tips: np.ndarray | None = None,
    status: Sequence[str] | None = None,
) -> None:
    """Write the CSV atomically; tips from `tips` (F, 5, 3) mm or by FK of `subject`."""
    if tips is None:
        if subject is None:
            raise ValueError("write_figure11 needs tips or a subject")
        tips = tips_of(subject, pose)
    write_text(path, figure11_csv(frames, pose, tips, status))
