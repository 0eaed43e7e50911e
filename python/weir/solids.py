"""A scene's obstacles as the core's boundary particles, and the fluid they displace.

The boundary particles are those of Nie, Chen, Zhou, Qiu, "Realistic
Simulation of Incompressible Fluids with Arbitrarily Shaped Boundaries"
(cited as Nie et al.), whose masses eqs. (5)-(6) the core computes.
Each obstacle is sampled on its surface (``weir.boundary``, cached) at its
own spacing, then prepared for the core:

- Samples outside the container, and those on faces that rest against a
  container wall (facing it across a gap narrower than a particle, 2r, such
  as the bottom of a solid standing on the floor), are left out: the wall
  weights already stand for the fluid beyond the wall (the core counts the
  walls in the boundary masses where solids meet them, boundary_nie.c).
- The samples move r into the solid along their normals, less where the
  solid is thinner than 2r (half its thickness there). A boundary particle
  stands for the first layer of missing fluid; as the container's wall
  samples lie r behind its faces, so fluid resting against a solid face has
  its centres r from the face and 2r from the boundary particles, the rest
  spacing. Fluid flush with a solid then starts at rest.
- An open mesh (not watertight: a cup, a plane) is a sheet with fluid on
  either side: its samples stay on it, twice, facing either way
  (``_two_sided``), and those within r of its open border are left out.
- For the paper's method the masses eqs. (5)-(6) give the samples are then
  fitted to what the obstacles' ideal surface would read (``weir.refit``,
  on the fine quadrature of ``Solids.sheet``), so that an irregular
  sampling holds fluid as still as a regular one.
- An obstacle left with no samples, or whose samples leave a point of its
  surface farther than 0.75 fluid spacings from all of them (too coarse a
  "vertices" sampling, a thin plate sampled at its corners), or that keeps
  fewer than a quarter of its samples once they are set r inside it (a
  solid barely larger than the fluid spacing every way), is refused, with
  its name and the fix, before anything is baked.

Fluid that a scene places inside an obstacle, or closer than r to its
surface (2r to a sheet's), is removed before the bake starts (``Solids.carve``): a tank filled
around a rock holds water around the rock.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .boundary import sample_obstacle
from .errors import WeirError
from .inside import Inside
from .mesh import load_mesh, pseudo_normals
from .mesh import surface_points as _surface_points
from .tables import bound_tolerance

#: An obstacle's samples must come within this many fluid spacings d of
#: every point of its surface (inside the container); the even sampling at
#: its default spacing comes well within it, and a sampling with wider gaps
#: lets fluid through under water (tests/test_boundary_physics.py).
MAX_HOLE = 0.75
#: The share of an obstacle's samples that must survive the move r into it
#: (``_inward``); the presets keep 0.76 (the letters) to 0.98, a cube two
#: spacings across 0.37, one of 1.2 spacings 0.06.
MIN_KEPT = 0.25
#: Surface points per d^2 of the coverage test.
COVERAGE_POINTS = 24.0
#: Spacing of the surface points that measure a fluid particle's distance to
#: a solid when carving, in particle radii.
CARVE_SPACING = 0.5
#: Longest triangle edge of the fine sheet (``Solids.sheet``), in particle
#: radii, and the most centroids it may have in all (then its edges grow).
SHEET_EDGE = 1.0
SHEET_POINTS = 3_000_000


class SolidError(WeirError):
    """An obstacle that cannot hold fluid; the message names it and the fix."""


def scene_dir(scene: Any) -> Path:
    """The folder that a scene's relative mesh paths start from."""
    return scene.path.resolve().parent if scene.path else Path.cwd()


class Solids:
    """The obstacles of a scene, prepared for one bake.

    Parameters
    ----------
    scene : weir.scene.Scene
    say : callable, optional
        Told, in one line, of each obstacle as its boundary particles are made.
    """

    def __init__(self, scene: Any, say: Callable[[str], None] | None = None):
        self.scene = scene
        self.say = say
        self.dir = scene_dir(scene)
        self.r = float(scene.simulation.particle_radius)
        self.lo = np.asarray(scene.container.min, dtype=np.float64)
        self.hi = np.asarray(scene.container.max, dtype=np.float64)
        self.tol = bound_tolerance(self.lo, self.hi)
        self._meshes: list | None = None
        self._inside: Inside | None = None
        self._nearest: dict[int, _ClosestPoints] = {}
        self._motions: list | None = None
        self._deformations: dict[int, Any] = {}
        self.rigid_poses: dict[float, list] = {}
        #: Fluid particles the last ``carve`` left out.
        self.carved = 0

    @property
    def meshes(self) -> list:
        """The obstacles' surfaces in world coordinates (loaded once)."""
        if self._meshes is None:
            self._meshes = [load_mesh(self._first_shape(o), self.dir) for o in self.scene.solids]
        return self._meshes

    @staticmethod
    def _first_shape(obstacle: Any) -> Any:
        """The obstacle as ``load_mesh`` takes it: a deforming one's first file."""
        if getattr(obstacle, "mesh_sequence", None) is None:
            return obstacle
        from .deform import sequence_files

        return dataclasses.replace(obstacle, mesh=str(sequence_files(obstacle.mesh_sequence)[0]))

    @property
    def inside(self) -> Inside | None:
        """The inside test of the union of the obstacles, None without any;
        an animated one's at its pose at the time given."""
        if self._inside is None and self.scene.solids:
            motions, body = self.motions, self.body_of
            deforms = [self._deformation(i) for i in range(len(self.meshes))]
            self._inside = Inside(self.meshes, faces=[
                self._reachable(m.triangles_center, m.face_normals, self._rigid(i))
                for i, m in enumerate(self.meshes)],
                motion=[None if d else self._motion(i, motions, body)
                        for i, d in enumerate(deforms)],
                shape=[d.vertices if d else None for d in deforms])
        return self._inside

    def _motion(self, index: int, motions: list, body: dict[int, int]):
        """Solid ``index``'s pose over time for the inside test: None if it
        is static, its keyframes' if animated, the bake's record if rigid."""
        if not self._moves(index):
            return None
        if not self._rigid(index):
            return motions[body[index]].pose
        return self._rigid_pose(body[index] - len(motions))

    def _rigid_pose(self, k: int):
        """Rigid body k's move from t = 0 at a time, as the bake last
        recorded it for the step that starts or ends then (``record_rigid``)."""
        def pose(time: float) -> tuple[np.ndarray, np.ndarray]:
            if not self.rigid_poses:  # where they start
                return np.eye(3), np.zeros(3)
            return self.rigid_poses[min(self.rigid_poses, key=lambda t: abs(t - time))][k]
        return pose

    def record_rigid(self, start: float, end: float, before: np.ndarray,
                     after: np.ndarray) -> None:
        """Keep the rigid bodies' poses (nrigid, 3, 4) where the step from
        ``start`` to ``end`` (s) starts and ends, for the inside test."""
        self.rigid_poses = {t: [(p[:, :3], p[:, 3]) for p in poses]
                            for t, poses in ((start, before), (end, after))}

    def _moves(self, index: int) -> bool:
        return self.scene.solids[index].moving

    @property
    def body_of(self) -> dict[int, int]:
        """Obstacle index -> body number (0, 1, ...) of the animated ones."""
        moving = [i for i in range(len(self.scene.solids)) if self._moves(i)]
        return {i: k for k, i in enumerate(moving)}

    @property
    def motions(self) -> list:
        """The ``weir.motion.Motion`` of each animated obstacle, or its
        ``weir.deform.Deformation`` if it deforms: the first bodies
        (``body_of``); the rigid bodies follow them. Built once."""
        from .motion import Motion

        if self._motions is None:
            self._motions = [self._deformation(i) or Motion(self.scene.solids[i].keyframe)
                             for i in self.body_of if not self._rigid(i)]
        return self._motions

    def _deformation(self, index: int):
        """Solid ``index``'s ``weir.deform.Deformation``, None if it keeps its
        shape (loaded once)."""
        if getattr(self.scene.solids[index], "mesh_sequence", None) is None:
            return None
        if index not in self._deformations:
            from .deform import Deformation

            obstacle = self.scene.solids[index]
            try:
                d = Deformation(obstacle, self.meshes[index], self.scene.simulation.fps)
            except WeirError as e:  # a file of the sequence
                raise SolidError(f"{self.name(index)}: {e}") from e
            stretch, worst = d.stretch()
            s, fluid = self.scene.boundary_spacing(obstacle), 2.0 * self.r
            if s * stretch > fluid * (1.0 + 1e-6):  # its samples would open holes (_check_coverage)
                raise SolidError(
                    f"{self.name(index)}: {worst} stretches its surface {stretch:.3g}-fold from "
                    f"the first file, so boundary particles sampled {s:.3g} m apart there "
                    f"would lie {s * stretch:.3g} m apart, more than the fluid spacing "
                    f"{fluid:.3g} m, and let fluid through; set spacing = {fluid / stretch:.3g} "
                    "or less on it")
            self._deformations[index] = d
        return self._deformations[index]

    @property
    def deforming(self) -> list[tuple[Any, tuple[slice, slice]]]:
        """Each deforming obstacle's Deformation, its boundary particles
        attached, and its ``rows``, for ``weir.deform.shape_solver`` (after
        ``boundary`` and ``surface``)."""
        return [(self._deformation(i), self.rows(i)) for i in self.body_of
                if self._deformation(i) is not None]

    def bodies(self) -> tuple[np.ndarray, np.ndarray] | None:
        """For ``weir.core.Solver``: the body each boundary particle and each
        surface triangle moves with (-1: static), after ``boundary`` and
        ``surface``; None if nothing moves."""
        body = self.body_of
        if not body:
            return None
        of = [body.get(i, -1) for i in range(len(self.scene.solids))]
        deforms = np.zeros(len(body), dtype=np.int32)
        deforms[[k for i, k in body.items() if self._deformation(i) is not None]] = 1
        return (np.repeat(of, self.counts).astype(np.int32),
                np.repeat(of, self.tri_counts).astype(np.int32), deforms)

    def rows(self, index: int) -> tuple[slice, slice]:
        """Solid ``index``'s boundary particles and surface triangles in the
        order ``boundary`` and ``surface`` give them."""
        p, t = np.cumsum([0] + self.counts), np.cumsum([0] + self.tri_counts)
        return slice(int(p[index]), int(p[index + 1])), slice(int(t[index]), int(t[index + 1]))

    def _closest(self, index: int) -> "_ClosestPoints":
        """Closest points on obstacle ``index``'s reachable faces (built once:
        the samples and the sheet both ask)."""
        if index not in self._nearest:
            mesh = self.meshes[index]
            self._nearest[index] = _ClosestPoints(
                mesh, self.r, self._reachable(mesh.triangles_center, mesh.face_normals,
                                              self._rigid(index)))
        return self._nearest[index]

    def name(self, index: int) -> str:
        """How messages name solid ``index`` (0-based, in ``Scene.solids``)."""
        where = f"{self.scene.path}: " if self.scene.path else ""
        table, number = "obstacle", index + 1
        if index >= len(self.scene.obstacles):
            table, number = "rigid_body", index + 1 - len(self.scene.obstacles)
        return f"{where}[[{table}]] #{number} ({self._what(index)})"

    def _rigid(self, index: int) -> bool:
        return index >= len(self.scene.obstacles)

    @property
    def rigid(self) -> list[tuple[Any, Any]]:
        """Each rigid body and its mesh at t = 0, for ``weir.rigid.World``.

        Raises
        ------
        SolidError
            A rigid body whose mesh is not closed: it has no volume to
            weigh (its mass, centre of mass and inertia come from it).
        """
        n = len(self.scene.obstacles)
        for i, mesh in enumerate(self.meshes[n:], n):
            if not mesh.is_watertight or not mesh.volume > 0.0:
                raise SolidError(f"{self.name(i)} is not a closed mesh, so it has no volume "
                                 "to weigh: close it (no holes, normals outward), or make it "
                                 "an [[obstacle]]")
        return list(zip(self.scene.rigid_bodies, self.meshes[n:]))

    @property
    def kinematic(self) -> list[tuple[Any, Any]]:
        """Each animated obstacle's mesh at t = 0 and its motion, for
        ``weir.rigid.World``."""
        body = self.body_of
        moving = [i for i in body if not self._rigid(i)]
        return [(self.meshes[i], m) for i, m in zip(moving, self.motions)
                if self._deformation(i) is None]

    @property
    def statics(self) -> list:
        """The meshes of the static obstacles."""
        return [m for i, m in enumerate(self.meshes) if not self._moves(i)]

    def _what(self, index: int) -> str:
        o = self.scene.solids[index]
        if getattr(o, "mesh_sequence", None):
            return f"mesh_sequence {o.mesh_sequence!r}"
        return f"shape {o.shape!r}" if getattr(o, "shape", None) else f"mesh {str(o.mesh)!r}"

    def boundary(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The boundary particles of all obstacles, for ``weir.core.Solver``.

        Returns
        -------
        points, normals : (nb, 3) float64 arrays, m and unit
        area : (nb,) float64 array, m^2
            The surface area each particle stands for, as the baseline's
            masses take it: its obstacle's spacing squared (for "vertices"
            sampling, the mesh's area over its vertices), scaled where the
            move into the solid shrank or stretched the surface.

        Raises
        ------
        SolidError
            An obstacle has no boundary particles inside the container, or
            holes in its sampling wider than the fluid spacing.
        """
        parts = []
        for i in range(len(self.scene.solids)):
            if self.say is not None:
                self.say(f"weir: obstacle {i + 1}/{len(self.scene.solids)} "
                         f"({self._what(i)}): boundary particles")
            parts.append(self._prepared(i))
        self.counts = [len(p[0]) for p in parts]
        if not parts:
            return np.empty((0, 3)), np.empty((0, 3)), np.empty(0)
        for i, part in enumerate(parts):
            if self._deformation(i) is not None:  # they follow its triangles
                self._deformation(i).attach(self.meshes[i], *part, self.r)
        points, normals, area = (np.concatenate(a) for a in zip(*parts))
        return points, normals, area

    def surface(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The obstacles' triangles that reach into the container, for
        ``weir.core.Solver``'s safety net: (m, 3, 3) corners in m, (m, 7, 3)
        outward pseudo-normals (``pseudo_normals``), (m,) whether each
        belongs to an open mesh (kept out of from both sides)."""
        parts = []
        for i, mesh in enumerate(self.meshes):
            tri = np.asarray(mesh.triangles, dtype=np.float64)
            reach = 4.0 * self.r
            near = np.all((tri.max(axis=1) >= self.lo - reach)
                          & (tri.min(axis=1) <= self.hi + reach), axis=1)
            if self._deformation(i) is not None:  # each step's triangles replace them all
                near[:] = True
            parts.append((tri[near], pseudo_normals(mesh)[near],
                          np.full(int(near.sum()), not mesh.is_watertight)))
        self.tri_counts = [len(p[0]) for p in parts]
        if not parts:
            return np.zeros((0, 3, 3)), np.zeros((0, 7, 3)), np.zeros(0, dtype=bool)
        return tuple(np.concatenate(a) for a in zip(*parts))

    def _prepared(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        obstacle = self.scene.solids[index]
        s = self.scene.boundary_spacing(obstacle)
        raw, normals = sample_obstacle(self._first_shape(obstacle), self.dir, s)
        points, normals, _ = self._on_reachable_faces(index, raw, normals)
        if len(points) == 0:
            raise SolidError(f"{self.name(index)} has no boundary particles inside the "
                             "container: it lies outside the container or against its walls, "
                             "or is smaller than its spacing; move it inside or remove it")
        extent = float(np.ptp(self.meshes[index].bounds, axis=0).max())
        if extent < 2.0 * self.r:
            raise SolidError(f"{self.name(index)} is {extent:.3g} m across, smaller than the "
                             f"fluid spacing {2.0 * self.r:.3g} m: no fluid can rest on it or "
                             "flow round it; scale it up or remove it")
        # samples against a wall still cover its surface there: the wall does
        self._check_coverage(index, raw, s)
        area = s * s
        if obstacle.sampling == "vertices":  # the mesh sets the density, not the spacing
            area = self.meshes[index].area / len(raw)
        return self._placed(index, points, normals, np.full(len(points), area), check=True)

    def _placed(self, index: int, points: np.ndarray, normals: np.ndarray, area: np.ndarray,
                check: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reachable samples of obstacle ``index`` (with their areas) where the
        core takes them: r inside a solid (``_inward``, the areas scaled by
        its stretch; ``check``: ``_check_kept``), or on a sheet, twice
        (``_two_sided``)."""
        if not self.meshes[index].is_watertight:
            keep = self._off_open_edges(index, points)
            return _two_sided(points[keep], normals[keep], area[keep])
        moved, keep, stretch = self._inward(index, points, normals)
        if check:
            self._check_kept(index, int(keep.sum()), len(keep))
        return moved[keep], normals[keep], area[keep] * stretch[keep] ** 2

    def sheet(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The obstacles' surfaces as the fine quadrature that ``weir.refit``
        fits the boundary masses to: each triangle cut into equal ones with
        edges of at most SHEET_EDGE r (``_subdivided``; coarser if that
        would pass SHEET_POINTS in all), their centroids, face normals and
        areas, those within a cube of half that edge merged (``_merged``),
        prepared as the samples are (reachable faces; r inside a solid, both
        sides of a sheet)."""
        total = sum(float(m.area) for m in self.meshes)
        edge = max(SHEET_EDGE * self.r, np.sqrt(2.5 * total / SHEET_POINTS))
        parts = []
        for i, mesh in enumerate(self.meshes):
            centroids, normals, area = _merged(*_subdivided(mesh, edge), 0.5 * edge)
            points, normals, keep = self._on_reachable_faces(i, centroids, normals)
            parts.append(self._placed(i, points, normals, area[keep]))
        if not parts:
            return np.empty((0, 3)), np.empty((0, 3)), np.empty(0)
        return tuple(np.concatenate(a) for a in zip(*parts))

    def _check_kept(self, index: int, kept: int, total: int) -> None:
        """Refuses a solid whose samples ``_inward`` mostly leaves out: one
        barely larger than the fluid spacing in every direction, all of its
        surface within r of a convex edge (issue 15, finding 20: a cube of
        1.2 spacings baked with one boundary particle, of 1 spacing with none)."""
        if kept >= MIN_KEPT * total:
            return
        d = 2.0 * self.r
        raise SolidError(f"{self.name(index)} is too small for the fluid spacing {d:.3g} m: "
                         f"set r inside it, only {kept} of its {total} boundary particles stay "
                         "clear of its edges, too few to hold fluid; scale it up (to about "
                         f"{2.0 * d:.3g} m across or more) or lower particle_radius")

    def _on_reachable_faces(self, index: int, points: np.ndarray,
                            normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples that fluid can reach (``_reachable``), and those of the
        others that lie on the edge of a reachable face, with its normal: the
        samples along the foot of a solid standing on the floor; and which
        of the given ones they are."""
        keep = self._reachable(points, normals, self._rigid(index))
        if keep.all() or not keep.any():
            return points[keep], normals[keep], keep
        rest = np.flatnonzero(~keep)
        c, n = self._closest(index)(points[rest])
        edge = np.linalg.norm(c - points[rest], axis=1) < 1e-3 * self.r
        normals = normals.copy()
        normals[rest[edge]] = n[edge]
        keep[rest[edge]] = True
        keep &= np.all((points >= self.lo - self.tol) & (points <= self.hi + self.tol), axis=1)
        return points[keep], normals[keep], keep

    def _reachable(self, points: np.ndarray, normals: np.ndarray,
                   every: bool = False) -> np.ndarray:
        """Samples inside the container and not facing a wall across less than
        2r (at its pose at t = 0, for an animated solid: one that slides along
        a wall keeps that face against it); ``every``: all inside (a rigid
        body lifts off the wall it starts on)."""
        t, gap = self.tol, 2.0 * self.r - self.tol  # one layer fits in 2r (``carve``)
        inside = np.all((points >= self.lo - t) & (points <= self.hi + t), axis=1)
        if every:
            return inside
        against = ((points - self.lo < gap) & (normals < -0.5)) | (
            (self.hi - points < gap) & (normals > 0.5))
        return inside & ~np.any(against, axis=1)

    def _off_open_edges(self, index: int, points: np.ndarray) -> np.ndarray:
        """Which samples of an open mesh lie farther than r from its open edges
        (the rim of a cup, the border of a sheet), as a solid's samples lie
        farther than r from its convex edges (``_inward``): the rim's samples
        have the fewest neighbours, so Nie et al. eq. (6) makes them the
        heaviest, and fluid coming round the rim would meet them far closer
        than r."""
        from scipy.spatial import cKDTree
        from trimesh.grouping import group_rows

        mesh = self.meshes[index]
        rim = mesh.edges[group_rows(mesh.edges_sorted, require_count=1)]
        if len(rim) == 0:
            return np.ones(len(points), dtype=bool)
        a, b = mesh.vertices[rim[:, 0]], mesh.vertices[rim[:, 1]]
        steps = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / (0.25 * self.r)), 1).astype(int)
        t = np.concatenate([np.arange(k + 1) / k for k in steps])
        line = np.repeat(a, steps + 1, axis=0) + t[:, None] * np.repeat(b - a, steps + 1, axis=0)
        gap, _ = cKDTree(line).query(points, distance_upper_bound=self.r)
        return gap >= self.r * (1.0 - 1e-3)

    def _inward(self, index: int, points: np.ndarray,
                normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples moved into their solid: r along their normals, or half
        the solid's thickness behind them where that is less (a thin plate).

        A sample within r of a convex edge (faces more than 60 degrees
        apart) then lies closer than its depth to the other face: the strip
        it sampled is not part of the inner surface, and it is left out
        (pushed on to the inner edge instead, such samples made a dense line
        there that kicked fluid coming into the corner). On a
        curved surface the inner surface is smaller (convex) or larger
        (concave) than the outer one; each
        sample's spacing is scaled by how far its neighbours moved together
        or apart, and on a part thinner than 2r by how close the other face
        came, so that the square of the factor scales the area the sample
        stands for (the baseline's masses follow it; eq. (5) sees all this
        itself).

        Returns the moved points, which to keep, and their spacing factors.
        """
        from scipy.spatial import cKDTree

        depth = self._depths(points, normals)
        moved = points - depth[:, None] * normals
        c, n = self._closest(index)(moved)
        away = moved - c
        gap = np.linalg.norm(away, axis=1)
        inside = np.einsum("ij,ij->i", away, n) <= 0
        # a face at an edge (over 60 degrees from the sample's own), not a
        # facet of a curved surface meshed coarsely
        other = np.einsum("ij,ij->i", n, normals) < 0.5
        keep = ~(inside & other & (gap < depth * (1.0 - 1e-3)))
        stretch = np.ones(len(points))
        k = min(7, len(points))
        if k > 1:
            _, near = cKDTree(points).query(points, k=k)
            near = near[:, 1:]
            before = np.linalg.norm(points[near] - points[:, None], axis=2).mean(axis=1)
            after = np.linalg.norm(moved[near] - moved[:, None], axis=2).mean(axis=1)
            stretch = np.clip(after / np.maximum(before, 1e-300), 0.25, 4.0)
        # Where the two faces of a part thinner than 2r meet in one plane,
        # each stands for half the fluid at t = 0 and all of it at t = 2r.
        stretch *= np.sqrt(0.5 * (1.0 + depth / self.r))
        return moved, keep, stretch

    def _depths(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """r, or half the distance to the sample across the solid where less."""
        from scipy.spatial import cKDTree

        depth = np.full(len(points), self.r)
        if len(points) < 2:
            return depth
        pairs = cKDTree(points).query_pairs(2.0 * self.r, output_type="ndarray")
        if len(pairs) == 0:
            return depth
        a, b = pairs[:, 0], pairs[:, 1]
        facing = np.einsum("ij,ij->i", normals[a], normals[b]) < -0.5
        a, b = a[facing], b[facing]
        for i, j in ((a, b), (b, a)):  # j behind i, across the solid
            across = np.einsum("ij,ij->i", normals[i], points[i] - points[j])
            behind = across > 0
            np.minimum.at(depth, i[behind], 0.5 * across[behind])
        return depth

    def _check_coverage(self, index: int, points: np.ndarray, spacing: float) -> None:
        """Refuse samples farther than MAX_HOLE d from some point of the surface."""
        from scipy.spatial import cKDTree

        mesh = self.meshes[index]
        d = 2.0 * self.r
        count = int(min(max(COVERAGE_POINTS * float(mesh.area) / d ** 2, 64), 2_000_000))
        probe, faces = _surface_points(mesh, count, seed=index)
        keep = self._reachable(probe, mesh.face_normals[faces])
        if not keep.any():
            return
        gap, _ = cKDTree(points).query(probe[keep])
        worst = float(gap.max())
        if worst > MAX_HOLE * d:
            x, y, z = probe[keep][int(np.argmax(gap))]
            mode = getattr(self.scene.solids[index], "sampling", "even")
            raise SolidError(
                f"{self.name(index)}: its {mode!r} sampling leaves the surface point "
                f"({x:.3g}, {y:.3g}, {z:.3g}) m {worst:.3g} m from the nearest boundary "
                f"particle, more than {MAX_HOLE:g} of the fluid spacing ({MAX_HOLE * d:.3g} m), "
                "so fluid would pass through there; use "
                + ("" if mode == "even" else "sampling = \"even\" or ")
                + f"a lower spacing (now {spacing:.3g} m)"
                + (", or a finer mesh" if mode == "vertices" else ""))

    def carve(self, positions: np.ndarray) -> np.ndarray:
        """Which fluid particles stay: not inside an obstacle, nor closer than r
        to its surface (2r to an open mesh's, whose samples lie on it).

        Parameters
        ----------
        positions : (n, 3) float array, m

        Returns
        -------
        (n,) bool array
        """
        from scipy.spatial import cKDTree

        keep = np.ones(len(positions), dtype=bool)
        if not self.scene.solids:
            return keep
        keep &= ~self.inside.contains(positions)
        for index, mesh in enumerate(self.meshes):
            # a sheet's samples lie on it, a solid's r inside: 2r from them
            reach = self.r if mesh.is_watertight else 2.0 * self.r
            lo, hi = mesh.bounds[0] - reach, mesh.bounds[1] + reach
            near = np.flatnonzero(keep & np.all((positions >= lo) & (positions <= hi), axis=1))
            if len(near) == 0:
                continue
            step = CARVE_SPACING * self.r
            count = int(min(max(2.0 * float(mesh.area) / step ** 2, 64), 4_000_000))
            surface, _ = _surface_points(mesh, count, seed=1000 + index)
            gap, _ = cKDTree(surface).query(positions[near], distance_upper_bound=reach)
            keep[near[gap < reach - self.tol]] = False
        self.carved = int((~keep).sum())
        return keep


def _two_sided(points: np.ndarray, normals: np.ndarray,
               area: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An open mesh's samples as a sheet with fluid on both sides: left on the
    surface, each twice, once facing either way with half the area. Eq. (5)
    counts the twins, so the masses of eq. (6) halve and the sheet's density
    is one layer's; the baseline's direct forcing finds the twin that faces
    a particle, from either side."""
    both = np.concatenate([points, points])
    return both, np.concatenate([normals, -normals]), np.concatenate([0.5 * area, 0.5 * area])


def _subdivided(mesh: Any, edge: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each triangle of ``mesh`` cut into n^2 equal triangles, n the smallest
    that makes their edges at most ``edge``: their centroids, the face's unit
    normal and their area (the face's over n^2)."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    twice = np.linalg.norm(cross, axis=1)
    tri, cross, twice = tri[twice > 0], cross[twice > 0], twice[twice > 0]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    cuts = np.maximum(np.ceil(longest / edge), 1).astype(np.int64)
    points, normals, area = [], [], []
    for n in np.unique(cuts):
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        up = i + j <= n - 1
        down = i + j <= n - 2
        u = np.concatenate([(3 * i[up] + 1), (3 * i[down] + 2)]) / (3.0 * n)
        v = np.concatenate([(3 * j[up] + 1), (3 * j[down] + 2)]) / (3.0 * n)
        t = tri[cuts == n]
        p = (t[:, None, 0] + u[None, :, None] * (t[:, None, 1] - t[:, None, 0])
             + v[None, :, None] * (t[:, None, 2] - t[:, None, 0]))
        points.append(p.reshape(-1, 3))
        unit = cross[cuts == n] / twice[cuts == n, None]
        normals.append(np.repeat(unit, len(u), axis=0))
        area.append(np.repeat(0.5 * twice[cuts == n] / n**2, len(u)))
    return np.concatenate(points), np.concatenate(normals), np.concatenate(area)


def _merged(points: np.ndarray, normals: np.ndarray, area: np.ndarray,
            cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points of each cube of side ``cell`` whose normals point about the
    same way (3 n rounded) as one: their area-weighted centroid and normal,
    and their total area. A mesh's small triangles then cost no more than
    large ones, while the faces at an edge, and the two faces of a thin
    part, stay apart."""
    if len(points) == 0:
        return points, normals, area
    c = np.floor(points / cell).astype(np.int64)
    c -= c.min(axis=0)
    span = c.max(axis=0) + 1
    way = np.rint(3.0 * normals).astype(np.int64) + 3  # about 20 degrees a bin
    key = ((c[:, 0] * span[1] + c[:, 1]) * span[2] + c[:, 2]) * 343 + way @ [1, 7, 49]
    _, group = np.unique(key, return_inverse=True)
    total = np.bincount(group, area)
    centre = np.stack([np.bincount(group, area * points[:, k]) for k in range(3)], axis=1)
    normal = np.stack([np.bincount(group, area * normals[:, k]) for k in range(3)], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    return centre / total[:, None], normal, total


class _ClosestPoints:
    """Closest points on some faces of a mesh (a bool mask), and the normals
    of those faces, for points within about ``reach`` of them: the exact
    closest point on the faces of the nearest few of a dense set of points
    on those faces."""

    K = 6

    def __init__(self, mesh: Any, reach: float, faces: np.ndarray):
        from scipy.spatial import cKDTree

        self.mesh = mesh
        count = int(min(max(4.0 * float(mesh.area) / (0.5 * reach) ** 2, 64), 4_000_000))
        refs, on = _surface_points(mesh, count, seed=7)
        refs = np.concatenate([refs, mesh.triangles_center])
        on = np.concatenate([on, np.arange(len(mesh.faces))])
        use = faces[on]
        if not use.any():  # nothing to keep clear of: every point is its own closest
            use = np.ones(len(on), dtype=bool)
        self.faces = on[use]
        self.tree = cKDTree(refs[use])

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from trimesh.triangles import closest_point

        k = min(self.K, len(self.faces))
        _, near = self.tree.query(points, k=k)
        candidates = self.faces[np.asarray(near).reshape(len(points), k)]
        c = closest_point(self.mesh.triangles[candidates.ravel()], np.repeat(points, k, axis=0))
        c = c.reshape(len(points), k, 3)
        gap = np.einsum("pkj,pkj->pk", c - points[:, None], c - points[:, None])
        best = np.argmin(gap, axis=1)
        rows = np.arange(len(points))
        return c[rows, best], self.mesh.face_normals[candidates[rows, best]]
