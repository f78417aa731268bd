"""One LiDAR scan in memory: the common currency of readers, writers and worlds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Scan:
    """A scan in the sensor frame.

    ``points`` is (N, 4) float32: x, y, z in metres and remission in [0, 1].
    ``semantic`` holds the data set's *raw* ids (``semantic-kitti.yaml`` ids,
    or the 32 nuScenes-lidarseg general classes); ``instance`` the full-width
    instance id (0 for stuff). ``ring`` is the beam index where known.
    """

    points: np.ndarray
    semantic: np.ndarray | None = None
    instance: np.ndarray | None = None
    ring: np.ndarray | None = None
    name: str = ""

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def xyz(self) -> np.ndarray:
        return self.points[:, :3]

    @property
    def remission(self) -> np.ndarray:
        return self.points[:, 3]
