"""The one transform between the calibration's world frame and Blender's (pure numpy).

* Calibration world frame W (CONTRACT.md "Coordinates"): the first camera's frame as OpenCV defines
  it, x right, y down, z forward (the viewing direction), millimetres.
* Blender frame B: Z up, metres.

``to_blender``:  x_B = x_W / 1000,  y_B = z_W / 1000,  z_B = -y_W / 1000

so the camera looks along Blender +Y and image "down" is Blender -Z.  The rotation part is
``BLENDER_FROM_WORLD`` (a proper rotation, -90 degrees about x), so right-handed frames stay
right-handed and a rotation R in W is ``A @ R @ A.T`` in B.  `bake` places the take with exactly this
transform; the rig's root bone rests in W's axes (its rest matrix is ``A``), so the keyed root
location is the track's position in metres and the keyed angles are the track's angles.
"""

from __future__ import annotations

import numpy as np

#: Millimetres (calibration) per metre (Blender).
MM_PER_M = 1000.0

#: (3, 3) rotation taking calibration-world axes to Blender axes (columns: W's x, y, z in B).
BLENDER_FROM_WORLD = np.array(
    [
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, -1.0, 0.0],
    ]
)
#: (3, 3) the inverse rotation (its transpose).
WORLD_FROM_BLENDER = BLENDER_FROM_WORLD.T.copy()


def to_blender(points_mm: np.ndarray) -> np.ndarray:
    """(..., 3) calibration-world points in mm -> (..., 3) Blender points in metres."""
    p = np.asarray(points_mm, dtype=float)
    return p @ BLENDER_FROM_WORLD.T / MM_PER_M


def from_blender(points_m: np.ndarray) -> np.ndarray:
    """(..., 3) Blender points in metres -> (..., 3) calibration-world points in mm."""
    p = np.asarray(points_m, dtype=float)
    return p @ WORLD_FROM_BLENDER.T * MM_PER_M


def rotation_to_blender(rot: np.ndarray) -> np.ndarray:
    """(..., 3, 3) frame rotations in W (columns = a frame's axes in W) -> the same frames in B."""
    return BLENDER_FROM_WORLD @ np.asarray(rot, dtype=float)


def rotation_from_blender(rot: np.ndarray) -> np.ndarray:
    """(..., 3, 3) frame rotations in B -> the same frames in W (inverse of `rotation_to_blender`)."""
    return WORLD_FROM_BLENDER @ np.asarray(rot, dtype=float)


def matrix_to_blender(rot: np.ndarray, origin_mm: np.ndarray) -> np.ndarray:
    """A frame in W (rotation (..., 3, 3), origin (..., 3) mm) -> (..., 4, 4) Blender matrices (m)."""
    r = rotation_to_blender(rot)
    o = to_blender(origin_mm)
    m = np.zeros(r.shape[:-2] + (4, 4))
    m[..., :3, :3] = r
    m[..., :3, 3] = o
    m[..., 3, 3] = 1.0
    return m
