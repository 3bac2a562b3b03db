"""Camera paths the SfM-merging tests share."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def camera_walk(frames: int, rng: np.random.Generator, step: float = 0.2) -> np.ndarray:
    """Cameras walking ``step`` per frame along x, looking along z with a little sway:
    ``(frames, 3, 4)`` cam_from_world."""
    poses = []
    for k in range(frames):
        rotation = Rotation.from_euler("yxz", rng.normal(0, 0.02, 3)).as_matrix().T
        centre = np.array([step * k, rng.normal(0, 0.01), 0.0])
        poses.append(np.hstack([rotation, (-rotation @ centre)[:, None]]))
    return np.array(poses)
