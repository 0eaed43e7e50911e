"""Deforming obstacles: one mesh per frame, and boundary particles that follow it.

An ``[[obstacle]]`` with ``mesh_sequence = "meshes/wader_####.obj"`` reads a
mesh per frame, the run of ``#`` standing for the frame number (zero-padded
to its length). The first file found is the shape at t = 0 (the frame before
the first baked one, as the add-on writes them), each next one 1 / fps later;
the vertices are linear in time between files and held after the last. Every
file lists the same vertices and faces: a character posed by an armature,
shape keys, a cloth cache.

The boundary particles are sampled once, on the first mesh, as for a static
obstacle (``weir.solids``), and each is attached to its nearest triangle:
the barycentric coordinates of its closest point there, and its offset (it
lies r inside) and normal in the triangle's frame (an edge, the normal and
their cross product). Each step they follow their triangles, with the
velocity of their move over the step, and the area each stands for scales
with its triangle's; the paper's masses, eqs. (5)-(6), are summed again
where they are (boundary_nie.c), the baseline's follow the area.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from .errors import WeirError

_RUN = re.compile(r"#+")


class SequenceError(WeirError):
    """A mesh sequence that cannot be read; the message names the file."""


def sequence_files(pattern: str) -> list[Path]:
    """The files of ``pattern`` (one run of ``#`` in its file name), from the
    lowest frame number found to the highest.

    Raises
    ------
    SequenceError
        No run of ``#``, no file, or a frame missing between the first and
        the last (named).
    """
    path = Path(pattern)
    runs = _RUN.findall(path.name)
    if len(runs) != 1:
        raise SequenceError(f"mesh_sequence {pattern!r}: put one run of # in the file name "
                            "for the frame number (\"wader_####.obj\" for wader_0001.obj, ...)")
    width = len(runs[0])
    head, tail = path.name.split(runs[0])
    match = re.compile(re.escape(head) + r"(\d{%d,})" % width + re.escape(tail) + "$")
    numbers = sorted(int(m.group(1)) for f in (path.parent.iterdir() if path.parent.is_dir()
                                               else ()) if (m := match.match(f.name)))
    if not numbers:
        raise SequenceError(f"mesh_sequence {pattern!r}: no file matches it in {path.parent}")

    def name(k: int) -> Path:
        return path.parent / f"{head}{k:0{width}d}{tail}"

    for k in range(numbers[0], numbers[-1] + 1):
        if not name(k).is_file():
            raise SequenceError(f"mesh_sequence {pattern!r}: frame {k} is missing ({name(k)} "
                                f"not found, between {name(numbers[0]).name} and "
                                f"{name(numbers[-1]).name}): write every frame")
    if len(numbers) < 2:
        raise SequenceError(f"mesh_sequence {pattern!r}: only {name(numbers[0])}; a sequence "
                            "needs two frames or more (use mesh = for a solid that keeps its "
                            "shape)")
    return [name(k) for k in range(numbers[0], numbers[-1] + 1)]


def _unit(v: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(length > 0.0, length, 1.0)


def _frames(tri: np.ndarray) -> np.ndarray:
    """(m, 3, 3) each triangle's frame: rows its first edge, the cross
    product of its normal and that edge, its normal (all unit)."""
    e1 = _unit(tri[:, 1] - tri[:, 0])
    n = _unit(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    return np.stack([e1, np.cross(n, e1), n], axis=1)


def _areas(tri: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


class Deformation:
    """The shape of one deforming obstacle over time.

    Parameters
    ----------
    obstacle : weir.tables.Obstacle
        With ``mesh_sequence`` (resolved) and its placement.
    mesh : trimesh.Trimesh
        Its first file as ``weir.mesh.load_mesh`` cleans it: the faces the
        particles and the keep-out use.
    fps : float
        Frames per second of the files.
    """

    def __init__(self, obstacle: Any, mesh: Any, fps: float):
        from scipy.spatial import cKDTree

        from .mesh import placed_vertices

        files = sequence_files(obstacle.mesh_sequence)
        raw, faces = placed_vertices(obstacle, files[0])
        gap, source = cKDTree(raw).query(np.asarray(mesh.vertices))
        if gap.max() > 1e-9 * max(1.0, float(np.abs(raw).max())):
            raise SequenceError(f"mesh file {files[0]}: its cleaned vertices are not its own")
        self.fps = float(fps)
        self.faces = np.asarray(mesh.faces)
        self.edges = np.asarray(mesh.faces_unique_edges)
        self.nedges = len(mesh.edges_unique)
        self.vertex = np.empty((len(files), len(source), 3))
        for k, path in enumerate(files):
            v, f = (raw, faces) if k == 0 else placed_vertices(obstacle, path)
            if len(v) != len(raw) or not np.array_equal(f, faces):
                what = (f"{len(v)} vertices where {files[0].name} has {len(raw)}"
                        if len(v) != len(raw) else f"other faces than {files[0].name}")
                raise SequenceError(f"mesh file {path}: {what}; every file of a mesh_sequence "
                                    "needs the same vertices and faces (export the deformed "
                                    "mesh, not a remeshed one)")
            self.vertex[k] = v[source]
        self.files = files
        self.edge_ends = np.asarray(mesh.edges_unique)
        self.triangle = None  # set by attach
        self._last = None

    def stretch(self) -> tuple[float, Path]:
        """The most any edge of the first file is lengthened in another, as
        a factor, and that file."""
        a, b = self.edge_ends[:, 0], self.edge_ends[:, 1]
        length = np.linalg.norm(self.vertex[:, a] - self.vertex[:, b], axis=2)
        factor = (length / np.maximum(length[0], 1e-300)).max(axis=1)
        k = int(np.argmax(factor))
        return float(factor[k]), self.files[k]

    def vertices(self, time: float) -> np.ndarray:
        """(nv, 3) the vertices at ``time`` (s), linear between files."""
        x = min(max(time * self.fps, 0.0), len(self.vertex) - 1.0)
        k = min(int(np.floor(x)), len(self.vertex) - 2)
        w = x - k
        return (1.0 - w) * self.vertex[k] + w * self.vertex[k + 1]

    @staticmethod
    def pose(time: float) -> tuple[np.ndarray, np.ndarray]:
        """The rigid part of its move: none (``weir.motion.poses``)."""
        return np.eye(3), np.zeros(3)

    def triangles(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        """(m, 3, 3) corners and (m, 7, 3) pseudo-normals at ``time``."""
        from .mesh import pseudo_normals_of

        v = self.vertices(time)
        return v[self.faces], pseudo_normals_of(v, self.faces, self.edges, self.nedges)

    def attach(self, mesh: Any, points: np.ndarray, normals: np.ndarray, area: np.ndarray,
               depth: float) -> None:
        """Attach boundary particles (``points``, ``normals``: (n, 3), and the
        ``area`` (n,) each stands for, at t = 0) to the triangles of ``mesh``
        (the first file's) nearest the surface points they were set
        ``depth`` inside from: a sample along a solid's foot stays on its
        side face, not on the bottom face beside it."""
        from scipy.spatial import cKDTree
        from trimesh.triangles import closest_point, points_to_barycentric

        from .mesh import surface_points

        # candidates: the faces of the nearest of dense points on the mesh;
        # a face turned away from the particle's normal only if none is not
        count = int(min(max(4.0 * float(mesh.area) / (0.5 * depth) ** 2, 64), 4_000_000))
        refs, faces = surface_points(mesh, count, seed=11)
        refs = np.concatenate([refs, mesh.triangles_center])
        faces = np.concatenate([faces, np.arange(len(mesh.faces))])
        k = min(8, len(faces))
        source = points + depth * normals
        near = faces[np.asarray(cKDTree(refs).query(source, k=k)[1]).reshape(len(points), k)]
        on = closest_point(mesh.triangles[near.ravel()], np.repeat(source, k, axis=0))
        on = on.reshape(len(points), k, 3)
        gap = np.linalg.norm(on - source[:, None], axis=2)
        turned = np.einsum("pkj,pj->pk", mesh.face_normals[near], normals) < 0.5
        best = np.argmin(gap + np.where(turned, 4.0 * depth, 0.0), axis=1)
        rows = np.arange(len(points))
        triangle, on = near[rows, best], on[rows, best]
        tri = np.asarray(mesh.triangles)[triangle]
        self.triangle = np.asarray(triangle)
        self.bary = points_to_barycentric(tri, on)
        frame = _frames(tri)
        self.offset = np.einsum("pij,pj->pi", frame, points - on)
        self.normal = np.einsum("pij,pj->pi", frame, normals)
        self.area0 = _areas(tri)
        self.area = np.asarray(area, dtype=np.float64)

    def particles(self, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The attached particles at ``time``: (n, 3) positions, (n, 3) unit
        normals and (n,) the areas they stand for, scaled as their triangles'.
        The last answer is kept: a step's start is the step before's end."""
        if self._last is not None and self._last[0] == time:
            return self._last[1]
        faces = self.vertices(time)[self.faces]  # each face's frame once, then per particle
        tri, frame = faces[self.triangle], _frames(faces)[self.triangle]
        points = np.einsum("pi,pij->pj", self.bary, tri)
        points += np.einsum("pi,pij->pj", self.offset, frame)
        normals = _unit(np.einsum("pi,pij->pj", self.normal, frame))
        self._last = (time, (points, normals, self.area * _areas(faces)[self.triangle] / self.area0))
        return self._last[1]


def shape_solver(solver: Any, deforming: list, end: float, dt: float) -> None:
    """Give ``solver`` (weir.core.Solver) the shapes of its deforming bodies
    for the step from ``end - dt`` to ``end`` (s): ``deforming`` as
    ``weir.solids.Solids.deforming`` gives it."""
    start = end - dt
    for d, (particles, triangles) in deforming:
        before = d.particles(start)[0]
        points, normals, area = d.particles(end)
        corners, pseudo = d.triangles(end)
        solver.deform(particles, points, normals, area, (points - before) / dt,
                      triangles, corners, pseudo,
                      (corners - d.vertices(start)[d.faces]) / dt)
