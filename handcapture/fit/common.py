"""What every fitting method shares: goal weights, the paper's ER, frame status, the result."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from ..errors import InputError
from ..hand.constraints import ConstraintTable, default_table
from ..hand.model import POINT_INDEX, POINT_NAMES, Kinematics, Pose, Subject, forward

METHODS = ("fast", "lee-kunii")

#: Virtual-spring weights (the paper, "Model fitting"): wrist 10, middle fingertip 3, others 1.
PAPER_WEIGHTS = {n: 1.0 for n in POINT_NAMES} | {"wrist": 10.0, "middle_tip": 3.0}

#: Fewer goals than this cannot fix the hand's orientation: the frame is `failed`.
MIN_GOALS = 3


def goal_weights(weights: dict[str, float] | None = None) -> np.ndarray:
    """(7,) spring weights in POINT_NAMES order."""
    w = PAPER_WEIGHTS | (weights or {})
    return np.array([w[n] for n in POINT_NAMES], dtype=float)


def er(subject: Subject, points: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The paper's ER = sum_s displacement / sum_s chain length over points that have goals (F,).

    points, goals: (F, 7, 3) mm; NaN goals are skipped.  NaN where a frame has no goals.
    """
    have = ~np.isnan(goals).any(axis=2)
    d = np.where(have, np.linalg.norm(np.nan_to_num(points - goals), axis=2), 0.0)
    length = np.where(have, subject.chain_lengths()[None, :], 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(length > 0, d.sum(axis=1) / length, np.nan)


def status_of(goals: np.ndarray) -> list[str]:
    """ok (all seven goals), predicted (some missing), failed (fewer than MIN_GOALS)."""
    n = (~np.isnan(goals).any(axis=2)).sum(axis=1)
    return [
        "ok" if k == len(POINT_NAMES) else "failed" if k < MIN_GOALS else "predicted" for k in n
    ]


@dataclasses.dataclass
class FitResult:
    pose: Pose
    kin: Kinematics
    goals: np.ndarray
    status: list[str]
    er: np.ndarray
    info: list[dict]  # per-frame method details (e.g. rotations for lee-kunii)
    seconds: float

    @property
    def residual_mm(self) -> np.ndarray:
        """(F, 7) distance of each model point from its goal, NaN where no goal."""
        return np.linalg.norm(self.kin.points - self.goals, axis=2)


def _validate_goals(goals: np.ndarray) -> np.ndarray:
    g = np.asarray(goals, dtype=float)
    if g.ndim != 3 or g.shape[1:] != (len(POINT_NAMES), 3):
        raise InputError(f"goals must have shape (F, 7, 3), got {g.shape}")
    # a point is missing as a whole
    g = g.copy()
    g[np.isnan(g).any(axis=2)] = np.nan
    return g


def fit_take(
    subject: Subject,
    goals: np.ndarray,
    *,
    method: str = "fast",
    table: ConstraintTable | None = None,
    progress: Callable[[int, int], None] | None = None,
    **options,
) -> FitResult:
    """Fit every frame.  Failed frames (too few goals) hold the previous fitted pose.

    goals: (F, 7, 3) mm in world, NaN for a point that was not seen.  Returns feasible poses only.
    """
    t = table or default_table()
    g = _validate_goals(goals)
    t0 = time.perf_counter()
    if method == "fast":
        from . import fast

        pose, info = fast.solve(subject, g, t, progress=progress, **options)
    elif method == "lee-kunii":
        from . import leekunii

        pose, info = leekunii.solve(subject, g, t, progress=progress, **options)
    else:
        raise InputError(f"unknown method {method!r} (methods: {', '.join(METHODS)})")
    seconds = time.perf_counter() - t0
    kin = forward(subject, pose)
    return FitResult(pose, kin, g, status_of(g), er(subject, kin.points, g), info, seconds)


__all__ = ["POINT_INDEX", "FitResult", "fit_take", "er", "status_of", "goal_weights", "METHODS"]
