"""A scene's obstacles as the core's boundary particles.

Each obstacle is sampled (``weir.boundary``, cached) at its own spacing;
samples farther than one support radius outside the container are left out.
Those facing a container wall across a gap narrower than a particle (2r),
like the bottom of a solid standing on the floor, keep their place in the
density and the pressure force but get a zero normal, which takes them out
of the baseline's direct forcing: their normals point into the floor, and
projecting fluid along them blew the CBD scene up (dropping them instead
opened a slot under the letters' edges).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .boundary import sample_obstacle


def scene_dir(scene: Any) -> Path:
    """The folder that a scene's relative mesh paths start from."""
    return scene.path.resolve().parent if scene.path else Path.cwd()


def boundary(scene: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The boundary particles of a scene's obstacles, for ``weir.core.Solver``.

    Returns
    -------
    points, normals : (nb, 3) float64 arrays, m and unit
    spacing : (nb,) float64 array, m
        The nominal spacing of each particle's obstacle sampling.
    """
    points, normals, spacing = [np.empty((0, 3))], [np.empty((0, 3))], [np.empty(0)]
    for obstacle in scene.obstacles:
        s = scene.boundary_spacing(obstacle)
        p, n = sample_obstacle(obstacle, scene_dir(scene), s)
        points.append(p)
        normals.append(n)
        spacing.append(np.full(len(p), s))
    points, normals, spacing = map(np.concatenate, (points, normals, spacing))
    r = scene.simulation.particle_radius
    lo, hi = np.asarray(scene.container.min), np.asarray(scene.container.max)
    keep = np.all((points >= lo - 4 * r) & (points <= hi + 4 * r), axis=1)
    against_min = (points - lo < 2 * r) & (normals < -0.5)
    against_max = (hi - points < 2 * r) & (normals > 0.5)
    normals = np.where(np.any(against_min | against_max, axis=1)[:, None], 0.0, normals)
    return points[keep], normals[keep], spacing[keep]
