"""Inside tests of the solids, for the leak count and the fluid fills.

``Inside`` answers, for the union of a scene's solids, which points lie
inside (``contains``) and which segments cross a surface (``crossed``), so
that the bake counts a particle that entered a solid or went through a thin
one within a step (Nie et al. section 5's leak measure, made per step).
``RayCrossings`` counts crossings of vertical rays with a watertight mesh
(the inside test, also of ``weir.fill``), ``SegmentCrossings`` tests segments
against triangles binned in a grid. Vectorised numpy: no loop over points.
"""
from __future__ import annotations

import os
import warnings
from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np

from .mesh import load_mesh, transform_matrix
from .progress import counted

if TYPE_CHECKING:
    import trimesh



class Inside:
    """Inside test of the union of solids, for counting leaked fluid particles.

    Watertight meshes count ray crossings (``RayCrossings``). A mesh that is
    not (open, or with holes) is a thin sheet with fluid on either side
    (weir.solids samples it so): it has no inside, only a surface that
    ``crossed`` sees, and a warning names it. Points outside a mesh's
    bounding box are never tested against it.

    trimesh's own ``Trimesh.contains`` is not used: without embree, each of
    its rays gathers every triangle in the ray's bounding box, which took
    6.7 s and 2.9 GB for 1000 points on a 30K-face mesh (and failed for 10K).

    Parameters
    ----------
    meshes : sequence of trimesh.Trimesh
        In world coordinates (as ``load_mesh`` returns them).
    names : sequence of str, optional
        For the warning; default ``mesh.metadata["name"]`` or "mesh i".
    faces : sequence of (faces,) bool arrays, optional
        The faces of each mesh that ``crossed`` tests (default all): a face
        lying on a container wall is one no fluid can cross.
    motion : sequence of callables or None, optional
        Per mesh, None (static) or time -> (R, t), the rigid move x -> R x + t
        from where the mesh was given (``weir.motion.Motion.pose``): the tests
        then take it where it is at the times they are given.
    shape : sequence of callables or None, optional
        Per mesh, None or time -> (nv, 3) its vertices then (a deforming
        solid, ``weir.deform``): ``contains`` tests it in that shape;
        ``crossed`` leaves it out, as a segment cannot be taken relative to
        a surface that changes shape.
    """

    def __init__(self, meshes: Sequence["trimesh.Trimesh"], names: Sequence[str] | None = None,
                 faces: Sequence[np.ndarray] | None = None, motion: Sequence[Any] | None = None,
                 shape: Sequence[Any] | None = None):
        self.meshes = list(meshes)
        self.motion = list(motion) if motion is not None else [None] * len(self.meshes)
        self.shape = list(shape) if shape is not None else [None] * len(self.meshes)
        self.faces = list(faces) if faces is not None else None
        if names is None:
            names = [m.metadata.get("name", f"mesh {i}") for i, m in enumerate(self.meshes, 1)]
        self.names = list(names)
        self.bounds = [np.asarray(m.bounds, dtype=np.float64) for m in self.meshes]
        self.tests = []
        self._crossings: list | None = None
        for mesh, name in zip(self.meshes, self.names):
            if mesh.is_watertight:
                self.tests.append(RayCrossings(mesh).contains)
            else:
                warnings.warn(f"{name} is not watertight ({_why_open(mesh)}): Weir treats it "
                              "as a thin sheet, fluid is kept off both sides of its surface and "
                              "stays on the side it starts on (water poured into an open cup "
                              "stays in it); close the mesh to make it a solid", stacklevel=2)
                self.tests.append(None)

    @classmethod
    def from_obstacles(cls, obstacles: Iterable[Any], scene_dir: str | os.PathLike) -> "Inside":
        """The inside test of obstacles, loaded with ``load_mesh``."""
        return cls([load_mesh(o, scene_dir) for o in obstacles])

    def _given(self, k: int, points: np.ndarray, time: float) -> np.ndarray:
        """Points in mesh k's frame as given, at ``time``."""
        if self.motion[k] is None:
            return points
        r, t = self.motion[k](time)
        return (points - t) @ r

    def contains(self, points: np.ndarray, time: float = 0.0) -> np.ndarray:
        """Whether each point is inside any of the watertight solids.

        Parameters
        ----------
        points : (n, 3) float array, m
        time : float
            s: where animated solids are (``motion``).

        Returns
        -------
        (n,) bool array
        """
        import trimesh

        points = _points_array(points)
        inside = np.zeros(len(points), dtype=bool)
        for k, (test, bounds) in enumerate(zip(self.tests, self.bounds)):
            if test is None:
                continue
            if self.shape[k] is not None:  # deformed: tested as it is at that time
                v = self.shape[k](time)
                test = RayCrossings(trimesh.Trimesh(v, self.meshes[k].faces, process=False)).contains
                bounds = np.array([v.min(axis=0), v.max(axis=0)])
            p = self._given(k, points, time)
            candidate = np.flatnonzero(~inside & np.all((p >= bounds[0])
                                                        & (p <= bounds[1]), axis=1))
            if len(candidate):
                inside[candidate] = test(p[candidate])
        return inside

    def crossed(self, start: np.ndarray, end: np.ndarray, t0: float = 0.0,
                t1: float = 0.0) -> np.ndarray:
        """Whether each straight segment from ``start`` to ``end`` crosses the
        surface of a solid: a particle that went into one, or through a thin
        one to its other side, in that time.

        Parameters
        ----------
        start, end : (n, 3) float arrays, m
        t0, t1 : float
            s: the times of start and end, where animated solids are then
            (their segments are taken relative to the solid).

        Returns
        -------
        (n,) bool array
        """
        start, end = _points_array(start), _points_array(end)
        if self._crossings is None:
            masks = self.faces or [np.ones(len(m.faces), dtype=bool) for m in self.meshes]
            self._crossings = [SegmentCrossings(m.submesh([np.flatnonzero(f)], append=True))
                               if f.any() else None for m, f in zip(self.meshes, masks)]
        hit = np.zeros(len(start), dtype=bool)
        for k, (test, bounds) in enumerate(zip(self._crossings, self.bounds)):
            if test is None or self.shape[k] is not None:
                continue
            a, b = self._given(k, start, t0), self._given(k, end, t1)
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            candidate = np.flatnonzero(~hit & np.all((hi >= bounds[0]) & (lo <= bounds[1]),
                                                     axis=1))
            if len(candidate):
                hit[candidate] = test.crosses(a[candidate], b[candidate])
        return hit


class SegmentCrossings:
    """Whether straight segments cross any triangle of a mesh.

    The triangles are binned into a uniform grid over the mesh's bounding
    box; a segment is tested (Moller and Trumbore 1997) against the
    triangles of the cells its bounding box overlaps.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    """

    #: Segment-triangle pairs tested per chunk.
    CHUNK = 2_000_000

    def __init__(self, mesh: "trimesh.Trimesh"):
        tri = np.asarray(mesh.triangles, dtype=np.float64)
        self.tri = tri
        self.origin = tri.reshape(-1, 3).min(axis=0)
        extent = np.maximum(tri.reshape(-1, 3).max(axis=0) - self.origin, 1e-12)
        size = np.ptp(tri, axis=1).max(axis=1)
        # about a triangle per cell, between 32 and 96 cells along the longest axis
        span = float(extent.max())
        self.cell = float(max(np.clip(np.median(size), span / 96.0, span / 32.0), 1e-9))
        self.shape = np.maximum(np.ceil(extent / self.cell).astype(np.int64), 1)
        first, last = self._cells(tri.min(axis=1)), self._cells(tri.max(axis=1))
        self.start, self.entries = self._table(first, last)

    def _cells(self, p: np.ndarray) -> np.ndarray:
        return np.clip(np.floor((p - self.origin) / self.cell).astype(np.int64), 0,
                       self.shape - 1)

    def _flat(self, ijk: np.ndarray) -> np.ndarray:
        return ijk[..., 0] + self.shape[0] * (ijk[..., 1] + self.shape[1] * ijk[..., 2])

    def _boxes(self, first: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(item, flat cell) for every cell of each item's box of cells."""
        span = last - first + 1
        count = span.prod(axis=1)
        item = np.repeat(np.arange(len(first)), count)
        k = np.arange(len(item)) - np.repeat(np.cumsum(count) - count, count)
        s = span[item]
        local = np.stack([k % s[:, 0], (k // s[:, 0]) % s[:, 1], k // (s[:, 0] * s[:, 1])], axis=1)
        return item, self._flat(first[item] + local)

    def _table(self, first: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tri, flat = self._boxes(first, last)
        order = np.argsort(flat, kind="stable")
        cells = int(self.shape.prod())
        return np.searchsorted(flat[order], np.arange(cells + 1)), tri[order]

    def crosses(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(n,) bool: whether each segment a[i] -> b[i] crosses a triangle."""
        seg, flat = self._boxes(self._cells(np.minimum(a, b)), self._cells(np.maximum(a, b)))
        length = self.start[flat + 1] - self.start[flat]
        pair_seg = np.repeat(seg, length)
        offset = np.arange(len(pair_seg)) - np.repeat(np.cumsum(length) - length, length)
        pair_tri = self.entries[np.repeat(self.start[flat], length) + offset]
        hit = np.zeros(len(a), dtype=bool)
        for lo in range(0, len(pair_seg), self.CHUNK):
            s, t = pair_seg[lo:lo + self.CHUNK], pair_tri[lo:lo + self.CHUNK]
            hit[s[self._hits(a[s], b[s], self.tri[t])]] = True
        return hit

    @staticmethod
    def _hits(a: np.ndarray, b: np.ndarray, tri: np.ndarray) -> np.ndarray:
        d = b - a
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        q = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, q)
        ok = np.abs(det) > 1e-30
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = a - tri[:, 0]
        u = np.einsum("ij,ij->i", s, q) * inv
        r = np.cross(s, e1)
        v = np.einsum("ij,ij->i", d, r) * inv
        t = np.einsum("ij,ij->i", e2, r) * inv
        return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def _points_array(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {points.shape}")
    return points


class RayCrossings:
    """Inside test of a watertight mesh by counting where rays cross it.

    Rays go "up" along the z axis of a fixed, slightly tilted frame (so that
    the rays of lattice-aligned points do not graze the edges of axis-aligned
    meshes). A mesh with consistent winding counts crossings with the sign of
    the face normal's z component (the winding number along the ray): inside
    is nonzero, which is right for overlapping closed parts (2) and for
    cavities (+1 - 1 = 0) alike. A watertight mesh with inconsistent winding
    falls back to parity (odd is inside). The triangles are rasterised row by
    row into a uniform 2D grid, so that each ray tests only the triangles of
    its cell.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight.
    """

    #: The tilted frame: rows are its axes in world coordinates.
    FRAME = transform_matrix((1.0, 1.0, 1.0), (0.73, -1.31, 0.37), (0.0, 0.0, 0.0))[:3, :3].T
    #: Bounds on the grid: cells per projected triangle, triangle-cell entries.
    CELLS_PER_TRIANGLE = 2.0
    MAX_ENTRIES = 20_000_000
    #: Point-triangle pairs per chunk of ``contains``.
    CHUNK = 2_000_000

    def __init__(self, mesh: "trimesh.Trimesh"):
        tri = np.asarray(mesh.triangles, dtype=np.float64) @ self.FRAME.T
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        normal = np.cross(b - a, c - a)
        keep = np.abs(normal[:, 2]) > 1e-14 * np.einsum("ij,ij->i", normal, normal) ** 0.5
        self.signed = bool(mesh.is_winding_consistent)
        self.a, self.b, self.c = a[keep, :2], b[keep, :2], c[keep, :2]
        # plane z(x, y) = z0 - (nx (x - ax) + ny (y - ay)) / nz
        self.plane = np.column_stack([a[keep], normal[keep]])
        lo = np.minimum(np.minimum(self.a, self.b), self.c)
        hi = np.maximum(np.maximum(self.a, self.b), self.c)
        self.origin = lo.min(axis=0) if len(lo) else np.zeros(2)
        extent = np.maximum((hi.max(axis=0) if len(hi) else np.ones(2)) - self.origin, 1e-300)
        cells = max(self.CELLS_PER_TRIANGLE * len(lo), 1.0)
        while True:  # coarsen until the triangle-cell table fits
            self.cell = float(np.sqrt(extent[0] * extent[1] / cells)) or float(extent.max())
            self.shape = np.maximum(np.ceil(extent / self.cell).astype(np.int64), 1)
            triangle, row, first, last = self._rows(lo, hi, 1e-9 * float(extent.max()))
            count = last - first + 1
            if count.sum() <= self.MAX_ENTRIES or cells <= 1:
                break
            cells /= 4.0
        entry = np.repeat(np.arange(len(count)), count)
        ix = first[entry] + np.arange(len(entry)) - np.repeat(np.cumsum(count) - count, count)
        flat = ix * self.shape[1] + row[entry]
        order = np.argsort(flat, kind="stable")
        self.triangles = triangle[entry][order]
        self.start = np.searchsorted(flat[order], np.arange(self.shape[0] * self.shape[1] + 1))

    def _rows(self, lo: np.ndarray, hi: np.ndarray, pad: float):
        """Rasterise the projected triangles row by row of the grid.

        Returns, per (triangle, row) it overlaps: the triangle, the row, and
        the first and last cell columns of the triangle within that row's
        strip (from its vertices in the strip and its edges' crossings of the
        strip's lines).
        """
        row0 = self._cell_index(lo)[:, 1]
        rows = self._cell_index(hi)[:, 1] - row0 + 1
        triangle = np.repeat(np.arange(len(lo)), rows)
        row = row0[triangle] + np.arange(len(triangle)) - np.repeat(np.cumsum(rows) - rows, rows)
        y0 = np.maximum(self.origin[1] + row * self.cell, lo[triangle, 1])
        y1 = np.minimum(self.origin[1] + (row + 1) * self.cell, hi[triangle, 1])
        corners = np.stack([self.a[triangle], self.b[triangle], self.c[triangle]], axis=1)
        xs, valid = [], []
        for k in range(3):
            u, v = corners[:, k], corners[:, (k + 1) % 3]
            xs.append(u[:, 0])
            valid.append((u[:, 1] >= y0) & (u[:, 1] <= y1))
            dy = v[:, 1] - u[:, 1]
            for y in (y0, y1):
                t = (y - u[:, 1]) / np.where(dy == 0, 1.0, dy)
                xs.append(u[:, 0] + t * (v[:, 0] - u[:, 0]))
                valid.append((dy != 0) & (t >= 0) & (t <= 1))
        xs, valid = np.stack(xs, axis=1), np.stack(valid, axis=1)
        x_lo = np.where(valid, xs, np.inf).min(axis=1) - pad
        x_hi = np.where(valid, xs, -np.inf).max(axis=1) + pad
        x_lo = np.where(np.isfinite(x_lo), x_lo, lo[triangle, 0])  # no crossing found: bbox
        x_hi = np.where(np.isfinite(x_hi), x_hi, hi[triangle, 0])
        first = self._cell_index(np.column_stack([x_lo, y0]))[:, 0]
        last = self._cell_index(np.column_stack([x_hi, y0]))[:, 0]
        return triangle, row, first, last

    def _cell_index(self, xy: np.ndarray) -> np.ndarray:
        index = np.floor((xy - self.origin) / self.cell).astype(np.int64)
        return np.clip(index, 0, self.shape - 1)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: whether each of the (n, 3) points is inside the mesh."""
        p = _points_array(points) @ self.FRAME.T
        n = len(p)
        crossings = np.zeros(n, dtype=np.int64)
        cell = self._cell_index(p[:, :2])
        flat = cell[:, 0] * self.shape[1] + cell[:, 1]
        outside = np.any((p[:, :2] < self.origin) | (p[:, :2] > self.origin + self.shape * self.cell),
                         axis=1)
        begin, length = self.start[flat], np.where(outside, 0, self.start[flat + 1] - self.start[flat])
        total = np.cumsum(length)
        edges = np.searchsorted(total, np.arange(self.CHUNK, total[-1] if n else 0, self.CHUNK))
        for lo, hi in zip(np.r_[0, edges], np.r_[edges, n]):
            crossings[lo:hi] = self._crossings(p[lo:hi], begin[lo:hi], length[lo:hi])
        return crossings != 0 if self.signed else crossings % 2 == 1

    def _crossings(self, p: np.ndarray, begin: np.ndarray, length: np.ndarray) -> np.ndarray:
        point = np.repeat(np.arange(len(p)), length)
        offset = np.arange(len(point)) - np.repeat(np.cumsum(length) - length, length)
        tri = self.triangles[np.repeat(begin, length) + offset]
        q = p[point, :2]
        a, b, c = self.a[tri], self.b[tri], self.c[tri]

        def side(u: np.ndarray, v: np.ndarray) -> np.ndarray:
            return (v[:, 0] - u[:, 0]) * (q[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (q[:, 0] - u[:, 0])

        s0, s1, s2 = side(a, b), side(b, c), side(c, a)
        within = ((s0 >= 0) & (s1 >= 0) & (s2 >= 0)) | ((s0 <= 0) & (s1 <= 0) & (s2 <= 0))
        origin, normal = self.plane[tri, :3], self.plane[tri, 3:]
        z = origin[:, 2] - (normal[:, 0] * (q[:, 0] - origin[:, 0])
                            + normal[:, 1] * (q[:, 1] - origin[:, 1])) / normal[:, 2]
        hit = within & (z > p[point, 2])
        if not self.signed:
            return np.bincount(point[hit], minlength=len(p))
        sign = np.sign(normal[hit, 2])
        return np.rint(np.bincount(point[hit], sign, minlength=len(p))).astype(np.int64)


def _why_open(mesh: "trimesh.Trimesh") -> str:
    """Why ``mesh`` is not watertight, for the warning: its open edges (a
    hole's or a sheet's border) or the edges more than two faces share."""
    _, faces = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    border, shared = int((faces == 1).sum()), int((faces > 2).sum())
    parts = []
    if border:
        parts.append(f"open: {counted(border, 'edge')} with one face")
    if shared:
        parts.append(f"non-manifold: {counted(shared, 'edge')} shared by more than two faces")
    return "; ".join(parts) or "its faces do not close a volume"
