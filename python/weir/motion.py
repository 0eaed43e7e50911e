"""Animated obstacles: a solid's pose over time from its keyframes.

An ``[[obstacle]]`` with two or more ``[[obstacle.keyframe]]`` tables moves
rigidly: its translation is linear between the keys and its rotation
spherical-linear (the shortest turn between the keys' orientations, scipy's
``Slerp``), held before the first key and after the last. ``scale``
applies first, as for a static obstacle. The scene builds its boundary
particles at its pose at t = 0 (``start``); ``Motion.pose`` is the rigid
transform from there to its pose at t, which the core applies
(``weir.core.Solver.move_bodies``).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def orientation(rotation: Sequence[float]) -> Rotation:
    """XYZ Euler angles in degrees as ``weir.mesh.transform_matrix`` takes
    them (Rz Ry Rx: about X first)."""
    return Rotation.from_euler("xyz", rotation, degrees=True)


class Motion:
    """The keyframed motion of one obstacle.

    Parameters
    ----------
    keys : sequence of Keyframe
        Two or more, by increasing time (``weir.tables.Keyframe``).
    """

    def __init__(self, keys: Sequence[Any]):
        self.times = np.array([k.time for k in keys], dtype=np.float64)
        self.places = np.array([k.translation for k in keys], dtype=np.float64)
        self.turns = Rotation.concatenate([orientation(k.rotation) for k in keys])
        self._slerp = Slerp(self.times, self.turns)
        self._first = keys[0]
        self._r0, self._t0 = self._absolute(0.0)

    def start(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The translation and XYZ Euler rotation (degrees) at t = 0: the
        first key's, held until its time."""
        return tuple(self._first.translation), tuple(self._first.rotation)

    def _absolute(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        t = float(np.clip(time, self.times[0], self.times[-1]))
        place = np.array([np.interp(t, self.times, self.places[:, k]) for k in range(3)])
        return self._slerp([t]).as_matrix()[0], place

    def pose(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, t): the rigid transform x -> R x + t from the pose at t = 0 to
        the pose at ``time`` (s)."""
        r, t = self._absolute(time)
        rel = r @ self._r0.T
        return rel, t - rel @ self._t0


def poses(motions: Sequence[Motion], time: float) -> np.ndarray:
    """(len(motions), 3, 4) [R | t] of each at ``time``, for ``move_bodies``."""
    out = np.empty((len(motions), 3, 4))
    for k, m in enumerate(motions):
        r, t = m.pose(time)
        out[k, :, :3], out[k, :, 3] = r, t
    return out
