"""Inflow and outflow: emitters that add liquid during a bake, sinks and
open container faces that take it away.

An ``[[emitter]]`` is a disc or a rectangle that liquid leaves at ``speed``
along its ``normal``. Its particles lie on a square lattice of the rest
spacing d in its plane, and it emits one such layer each time the liquid
has moved d (at t_k = start + k d / v), so the emitted column has the rest
lattice's spacing in all three directions and reads rho0 from the start: a
disc of radius R adds about pi R^2 v / d^3 particles per second. Layer k is
placed where it would be had it left at t_k exactly (v (t - t_k) along the
normal), so the layers stay d apart whatever the time step. The emitter
holds its newest ``HELD_LAYERS`` layers there, at its velocity, after each
step, as a nozzle does: the liquid in front of it can push on them but not
back through them (free, the last layer is pushed back by the pressure of
the one before it, the next layer is placed closer than d, and each new
layer compresses the stream more). A lattice point
with a fluid particle closer than ``ROOM`` d is skipped (the emitter is
submerged, or the liquid in front of it stalled): liquid is never emitted
into liquid.

Which layers are due depends only on the time, and the room test only on
the particles, so a resumed bake emits exactly what an uninterrupted one
does. New particles get ids from ``Flow.next_id``, which the resume
snapshot keeps: an id is never reused.

A ``[[sink]]`` box removes the particles whose centre lies inside it after a
step; a container face listed in ``[container] open`` removes those that
leave through it. The solver's box reaches one kernel support beyond an
open face (``solver_box``), so the fluid near the face feels no wall there.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .errors import WeirError

#: A lattice point with a particle closer than this many spacings gets none.
ROOM = 0.9
#: Layers an emitter holds on their lattice at its velocity, as a nozzle.
HELD_LAYERS = 2
#: Columns of ``Flow.held``.
HELD_COLUMNS = 9
#: The open container faces, as ``[container] open`` names them.
FACES = ("-x", "+x", "-y", "+y", "-z", "+z")


def emitter_frame(normal: Sequence[float]) -> np.ndarray:
    """(3, 3) rows u, w, n: the emitter's unit normal n and the plane's axes.
    For a normal not along Z, u is horizontal (Z x n); along Z, u is X."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    u = np.cross([0.0, 0.0, 1.0], n)
    if np.linalg.norm(u) < 1e-6:
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    return np.array([u, np.cross(n, u), n])


def emitter_lattice(emitter: Any, spacing: float) -> np.ndarray:
    """(m, 2) the emitter's lattice points in its plane (u, w), m.

    A rectangle of a x b gets round(a / d) x round(b / d) points centred on
    it. A disc gets the points of the square lattice inside its radius, the
    lattice shifted by 0 or d/2 per axis, whichever count is closest to
    pi R^2 / d^2, so that the emitted volume follows the disc's area.
    """
    d = spacing
    if emitter.shape == "rectangle":
        na, nb = (max(1, round(s / d)) for s in emitter.size)
        a = (np.arange(na) - (na - 1) / 2.0) * d
        b = (np.arange(nb) - (nb - 1) / 2.0) * d
        return np.stack(np.meshgrid(a, b, indexing="ij"), -1).reshape(-1, 2)
    radius = emitter.radius
    k = np.arange(-math.ceil(radius / d) - 1, math.ceil(radius / d) + 2, dtype=np.float64)
    want = math.pi * radius * radius / (d * d)
    best = None
    for ou in (0.0, 0.5):
        for ow in (0.0, 0.5):
            p = np.stack(np.meshgrid((k + ou) * d, (k + ow) * d, indexing="ij"), -1).reshape(-1, 2)
            p = p[np.einsum("ij,ij->i", p, p) < radius * radius]
            if best is None or abs(len(p) - want) < abs(len(best) - want):
                best = p
    return best


def lattice_area(emitter: Any, spacing: float) -> float:
    """m^2: the area the emitter's lattice stands for, d^2 per point."""
    return len(emitter_lattice(emitter, spacing)) * spacing * spacing


class Emitter:
    """One ``[[emitter]]`` at work: its lattice, its schedule of layers.

    Parameters
    ----------
    table : weir.tables.Emitter
    spacing : float
        d in m.
    end : float
        s, the end of the bake (the default ``stop``).
    """

    def __init__(self, table: Any, spacing: float, end: float):
        self.table, self.d = table, spacing
        self.frame = emitter_frame(table.normal)
        self.points = emitter_lattice(table, spacing) @ self.frame[:2]  # (m, 3) about the centre
        self.speed = table.speed
        self.start = table.start
        self.stop = end if table.stop is None else min(table.stop, end)
        keys = table.keyframe
        self.times = np.array([k.time for k in keys]) if keys else None
        self.centers = np.array([k.center for k in keys]) if keys else None

    def layers_by(self, time: float) -> int:
        """Layers due by ``time`` (s): k with t_k <= time and t_k < stop."""
        if time < self.start - 1e-12:
            return 0
        period = self.d / self.speed
        due = math.floor((time - self.start) / period + 1e-9) + 1
        last = math.ceil((self.stop - self.start) / period - 1e-9)
        return max(0, min(due, last))

    def center(self, time: float) -> np.ndarray:
        """m: where the emitter's centre is at ``time`` (linear between keys)."""
        if self.times is None:
            return np.asarray(self.table.center, dtype=np.float64)
        return np.array([np.interp(time, self.times, self.centers[:, k]) for k in range(3)])

    def motion(self, time: float) -> np.ndarray:
        """m/s: the centre's velocity at ``time``."""
        if self.times is None:
            return np.zeros(3)
        h = 1e-4
        return (self.center(time + h) - self.center(time - h)) / (2.0 * h)

    def time_of(self, k) -> np.ndarray:
        """s: when layer k (int or array) leaves."""
        return self.start + np.asarray(k) * self.d / self.speed

    def layer(self, k: int, time: float) -> tuple[np.ndarray, np.ndarray]:
        """Layer k's positions and velocities (m, 3) at ``time``."""
        tk = float(self.time_of(k))
        n = self.frame[2]
        velocity = self.speed * n + self.motion(tk)
        where = self.center(tk) + velocity * (time - tk)
        return where + self.points, np.broadcast_to(velocity, self.points.shape)

    @property
    def rate(self) -> float:
        """Particles per second while it runs."""
        return len(self.points) * self.speed / self.d

    def most(self) -> int:
        """The most particles it can add in the bake."""
        return len(self.points) * self.layers_by(self.stop)


class ClosedMesh:
    """A closed mesh of an emitter or sink table, placed: its inside test.

    Parameters
    ----------
    table : weir.tables.Emitter or weir.tables.Sink
        With ``mesh``.
    label : str
        ``[[emitter]] #N`` or ``[[sink]] #N``, for messages.
    lacks : str
        What a mesh that is not closed has not, and what to do instead.
    """

    def __init__(self, table: Any, label: str, lacks: str):
        from types import SimpleNamespace

        from .inside import RayCrossings
        from .mesh import load_mesh

        mesh = load_mesh(SimpleNamespace(mesh=table.mesh, shape=None, scale=table.scale,
                                         rotation=table.rotation,
                                         translation=table.translation), ".")
        if not mesh.is_watertight:
            raise WeirError(f"{label} mesh {table.mesh}: not closed (watertight), so it has no "
                            f"{lacks}")
        self.table = table
        self.inside = RayCrossings(mesh)
        self.lo, self.hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
        self.volume = float(mesh.volume)

    def holding(self, pos: np.ndarray) -> np.ndarray:
        """(n,) whether each (3, n) position is inside the mesh."""
        near = _in_box(pos, self.lo, self.hi)
        out = np.zeros(pos.shape[1], dtype=bool)
        if near.any():
            out[near] = self.inside.contains(pos[:, near].T)
        return out


class SinkMesh(ClosedMesh):
    """A ``[[sink]]`` that is a closed mesh."""

    def __init__(self, table: Any, label: str = "[[sink]]"):
        super().__init__(table, label, "inside; close its holes, or use a box (min, max)")


class MeshEmitter(ClosedMesh):
    """A closed mesh that keeps its inside full of liquid moving at its
    velocity v: each step it adds a particle at every point of a lattice of
    spacing d that moves with v (so the new particles fall into the rows of
    those already there, d from them) where the mesh holds the point and
    there is room, and it holds the particles it emitted at v, on that
    lattice, while they are inside.

    Parameters
    ----------
    table : weir.tables.Emitter
        With ``mesh``.
    spacing : float
        d in m.
    end : float
        s, the end of the bake.
    label : str
        ``[[emitter]] #N``, for messages.
    """

    def __init__(self, table: Any, spacing: float, end: float, label: str):
        super().__init__(table, label,
                         "inside to fill; close its holes, or use a disc or rectangle")
        self.d = spacing
        self.velocity = np.asarray(table.velocity, dtype=np.float64)
        self.start = table.start
        self.stop = end if table.stop is None else min(table.stop, end)
        # cell centres: a box a whole number of spacings wide holds that many
        axes = [(np.arange(-1, math.ceil((h - l) / spacing) + 1) + 0.5) * spacing
                for l, h in zip(self.lo, self.hi)]
        self.grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + self.lo

    def running(self, time: float) -> bool:
        return self.start - 1e-12 <= time < self.stop

    def points(self, time: float) -> np.ndarray:
        """(m, 3) the moving lattice's points inside the mesh at ``time``."""
        shift = np.mod(self.velocity * (time - self.start), self.d)
        p = self.grid + shift
        return p[self.inside.contains(p)]

    def most(self, gravity: np.ndarray) -> int:
        """At most the particles it can add: every point of its box's
        lattice, then, per axis k, a slab of that lattice each time the
        liquid moves d along k, at |v_k| plus what falling the mesh's height
        under ``gravity`` (m/s^2) adds along k (an upper bound, for the
        memory estimate)."""
        counts = np.array([len(np.unique(self.grid[:, k].round(12))) for k in range(3)])
        g = np.asarray(gravity, dtype=np.float64)
        fall = np.sqrt(2.0 * np.abs(g) * float(np.max(self.hi - self.lo)))
        rate = sum(len(self.grid) / counts[k] * (abs(self.velocity[k]) + fall[k]) / self.d
                   for k in range(3))
        return int(math.ceil(len(self.grid) + rate * (self.stop - self.start)))

def _in_box(pos: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n,) whether each (3, n) position lies in the box lo..hi."""
    inside = np.ones(pos.shape[1], dtype=bool)
    for k in range(3):
        inside &= (pos[k] >= lo[k]) & (pos[k] <= hi[k])
    return inside


def solver_box(container: Any, support: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The solver's container: ``container`` reaching one kernel support
    beyond each open face, so that no wall acts on the fluid there."""
    lo, hi = list(container.min), list(container.max)
    for face in container.open:
        k = "xyz".index(face[1])
        if face[0] == "-":
            lo[k] -= support
        else:
            hi[k] += support
    return tuple(lo), tuple(hi)


class Flow:
    """The emitters, sinks and open faces of a scene, applied around each
    solver step (``before`` adds, ``after`` removes).

    Parameters
    ----------
    scene : weir.scene.Scene
    next_id : int
        The first id to give (one past every id used so far).
    """

    def __init__(self, scene: Any, next_id: int):
        self.d = scene.spacing
        end = scene.simulation.frames * scene.frame_time
        self.gravity = np.asarray(scene.simulation.gravity, dtype=np.float64)
        self.emitters = [Emitter(e, self.d, end) for e in scene.emitters if e.mesh is None]
        self.meshes = [MeshEmitter(e, self.d, end, f"[[emitter]] #{i}")
                       for i, e in enumerate(scene.emitters, 1) if e.mesh is not None]
        self.sinks = [(np.asarray(s.min), np.asarray(s.max)) for s in scene.sinks
                      if s.mesh is None]
        self.sink_meshes = [SinkMesh(s, f"[[sink]] #{i}") for i, s in enumerate(scene.sinks, 1)
                            if s.mesh is not None]
        c = scene.container
        self.open = [("xyz".index(f[1]), f[0] == "+", (c.max if f[0] == "+" else c.min)
                      ["xyz".index(f[1])]) for f in c.open]
        self.next_id = next_id
        self.added = 0
        self.removed = 0
        #: (m, HELD_COLUMNS) float64: the particles the emitters hold, by
        #: increasing id (``hold``).
        self.held = np.zeros((0, HELD_COLUMNS))

    @property
    def any(self) -> bool:
        return bool(self.emitters or self.meshes or self.sinks or self.sink_meshes or self.open)

    def most(self) -> int:
        """The most particles the emitters can add in the bake."""
        return (sum(e.most() for e in self.emitters)
                + sum(e.most(self.gravity) for e in self.meshes))

    def before(self, solver: Any, time: float, dt: float) -> int:
        """Add the layers that fall due at ``time`` (s, the step's start)
        since ``time - dt``; returns how many particles were added."""
        added = 0
        for e in self.emitters:
            first, last = e.layers_by(time - dt), e.layers_by(time)
            for k in range(first, last):
                pos, vel = e.layer(k, time)
                room = self._room(solver, pos)
                m = int(room.sum())
                if m:
                    release = float(e.time_of(k + HELD_LAYERS))
                    self._add(solver, pos[room], vel[room], time, -1, release)
                    added += m
        for index, e in enumerate(self.meshes):
            if not e.running(time):
                continue
            pos = e.points(time)
            room = self._room(solver, pos) if len(pos) else np.zeros(0, dtype=bool)
            m = int(room.sum())
            if m:
                self._add(solver, pos[room], np.broadcast_to(e.velocity, (m, 3)), time, index,
                          math.inf)
                added += m
        self.added += added
        return added

    def _add(self, solver: Any, pos: np.ndarray, vel: np.ndarray, time: float, mesh: int,
             release: float) -> None:
        """Emit particles at ``pos`` (m, 3) with ``vel`` at ``time``, held
        at vel until ``release`` (s) or, by mesh emitter ``mesh`` (>= 0),
        while inside it."""
        m = len(pos)
        ids = np.arange(self.next_id, self.next_id + m)
        solver.add(pos, vel, ids)
        rows = np.empty((m, HELD_COLUMNS))
        rows[:, 0], rows[:, 1], rows[:, 2] = ids, mesh, release
        rows[:, 3:6], rows[:, 6:9] = pos - vel * time, vel
        self.held = np.concatenate([self.held, rows])
        self.next_id += m

    def hold(self, solver: Any, time: float) -> None:
        """Put the held particles where their emitter has them at ``time``
        (s, the step's end), at its velocity, as a nozzle does: a disc's or
        rectangle's until they are ``HELD_LAYERS`` out, a mesh emitter's
        while inside it. Each row of ``held`` is id, mesh emitter (-1: none),
        release time, then x0 and v (3 each): the particle is at x0 + v t."""
        if not len(self.held):
            return
        held = self.held
        for index, e in enumerate(self.meshes):  # let go of what left its mesh
            mine = held[:, 1] == index
            if mine.any():
                where = held[mine, 3:6] + held[mine, 6:9] * time
                rows = np.flatnonzero(mine)
                stop = math.inf if e.table.stop is None else e.table.stop  # not the bake's end
                gone = ~e.inside.contains(where) | (time >= stop)
                held[rows[gone], 2] = -math.inf
        held = held[held[:, 2] > time + 1e-12]
        ids = solver.ids
        near = np.flatnonzero(ids >= held[0, 0]) if len(held) else np.zeros(0, np.int64)
        at = np.searchsorted(held[:, 0], ids[near])
        found = at < len(held)
        found[found] = held[at[found], 0] == ids[near[found]]
        near, at = near[found], at[found]
        solver.pos[:, near] = (held[at, 3:6] + held[at, 6:9] * time).T
        solver.vel[:, near] = held[at, 6:9].T
        alive = np.zeros(len(held), dtype=bool)
        alive[at] = True  # a sink may have taken some
        self.held = held[alive]

    def _room(self, solver: Any, points: np.ndarray) -> np.ndarray:
        """(m,) whether no fluid particle lies within ROOM d of each point."""
        from scipy.spatial import cKDTree

        reach = ROOM * self.d
        lo, hi = points.min(axis=0) - reach, points.max(axis=0) + reach
        pos = solver.pos
        near = _in_box(pos, lo, hi)
        if not near.any():
            return np.ones(len(points), dtype=bool)
        gap, _ = cKDTree(pos[:, near].T).query(points, distance_upper_bound=reach)
        return ~(gap < reach)

    def after(self, solver: Any) -> int:
        """Remove the particles in a sink or past an open face; returns how many."""
        if not (self.sinks or self.sink_meshes or self.open):
            return 0
        pos = solver.pos
        gone = np.zeros(solver.n, dtype=bool)
        for sink in self.sink_meshes:
            gone |= sink.holding(pos)
        for lo, hi in self.sinks:
            gone |= _in_box(pos, lo, hi)
        for k, upper, face in self.open:
            gone |= pos[k] > face if upper else pos[k] < face
        removed = solver.keep(~gone) if gone.any() else 0
        self.removed += removed
        return removed
