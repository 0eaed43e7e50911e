"""Rigid bodies that the liquid pushes, through Bullet (pybullet).

A ``[[rigid_body]]`` is a solid with its own boundary particles, as an
obstacle's, that moves. Each step the core sums the pressure force of the
fluid on its boundary particles (the reaction to the boundary force of Nie
et al. eq. (9) on the fluid, as Akinci et al. 2012, "Versatile rigid-fluid
coupling for incompressible SPH", ACM TOG 31(4), sum it) into a force and a
torque (``weir.core.Solver.body_forces``); Bullet, the engine behind
Blender's own rigid bodies, integrates each body under that, gravity, and
its contacts with the container, the static obstacles and the other bodies,
and the core places the body where Bullet says for the next step (one
explicit exchange per step).

Bullet is deterministic when its world is built afresh and stepped with the
same inputs, not across a saved and restored state with contacts; so the
fluid's force on each body is kept for every step, and a resumed bake
builds the world again and replays those forces up to where it resumes.
With adaptive steps a step taken again at half the size (``weir.timestep``)
puts the bodies back where it started (``mark`` and ``rewind``), and the
replay makes the same attempts in the same order.
"""
from __future__ import annotations

import contextlib
import os
from typing import Any, Sequence

import numpy as np

from .extras import needs_extra

#: Thickness of the container's walls in Bullet, in particle radii.
WALL = 8.0


@contextlib.contextmanager
def _quiet():
    """pybullet prints its build time and argv on stdout: keep it off the progress lines."""
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for f in saved + [null]:
            os.close(f)


def _bullet():
    with needs_extra("[[rigid_body]]", "bodies"), _quiet():
        import pybullet
        from pybullet_utils import bullet_client
        client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    return pybullet, client


def _principal(mesh: Any, density: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Mass, centre of mass, principal moments and axes (columns, a rotation)
    of a closed mesh of uniform density."""
    mesh = mesh.copy()
    mesh.density = density
    moments, axes = np.linalg.eigh(np.asarray(mesh.moment_inertia, dtype=np.float64))
    if np.linalg.det(axes) < 0.0:
        axes[:, 2] = -axes[:, 2]
    return float(mesh.mass), np.asarray(mesh.center_mass, dtype=np.float64), moments, axes


def _quaternion(matrix: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return [float(v) for v in Rotation.from_matrix(matrix).as_quat()]  # x, y, z, w


def _matrix(quaternion: Sequence[float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(quaternion).as_matrix()


class World:
    """Bullet's world for a scene's rigid bodies.

    Parameters
    ----------
    bodies : sequence of (RigidBody, trimesh.Trimesh)
        Each entry and its closed mesh at t = 0, world coordinates in m.
    statics : sequence of trimesh.Trimesh
        The static obstacles, which the bodies collide with.
    kinematic : sequence of (trimesh.Trimesh, weir.motion.Motion)
        The animated obstacles at t = 0 and their motions: Bullet moves
        them as kinematic bodies (mass 0, placed and given their velocity
        each step), so they push the bodies and are not pushed back.
    container : (lo, hi)
        The container's interior corners, m.
    gravity : 3 floats, m/s^2
    time_step : float, s
        The first step (Bullet's own size follows each ``step``).
    particle_radius : float, m
    """

    def __init__(self, bodies: Sequence[tuple[Any, Any]], statics: Sequence[Any],
                 container: tuple[Sequence[float], Sequence[float]], gravity: Sequence[float],
                 time_step: float, particle_radius: float,
                 kinematic: Sequence[tuple[Any, Any]] = ()):
        self.pb, self.client = _bullet()
        c, pb = self.client, self.pb
        c.setGravity(*gravity)
        c.setPhysicsEngineParameter(fixedTimeStep=time_step, numSubSteps=0,
                                    deterministicOverlappingPairs=1)
        lo, hi = (np.asarray(v, dtype=np.float64) for v in container)
        wall = WALL * particle_radius
        for axis in range(3):  # six static slabs outside the faces
            for side in (-1.0, 1.0):
                half = (hi - lo) / 2.0 + wall
                half[axis] = wall / 2.0
                centre = (hi + lo) / 2.0
                centre[axis] = (hi[axis] + wall / 2.0) if side > 0 else (lo[axis] - wall / 2.0)
                shape = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist())
                c.createMultiBody(0.0, shape, basePosition=centre.tolist())
        for mesh in statics:
            c.createMultiBody(0.0, self._concave(mesh))
        self.time_step = time_step
        self._marked: list[Any] = []
        self.motions = [m for _, m in kinematic]
        self.kinematic = [c.createMultiBody(0.0, self._concave(mesh)) for mesh, _ in kinematic]
        self.ids, self.mass, self.start, self.axes0 = [], [], [], []
        for entry, mesh in bodies:
            density = entry.density if entry.density > 0.0 else entry.mass / float(mesh.volume)
            mass, com, moments, axes = _principal(mesh, density)
            local = (np.asarray(mesh.vertices) - com) @ axes  # in the principal frame
            shape = c.createCollisionShape(pb.GEOM_MESH, vertices=local.tolist())
            body = c.createMultiBody(mass, shape, basePosition=com.tolist(),
                                     baseOrientation=_quaternion(axes))
            c.changeDynamics(body, -1, localInertiaDiagonal=moments.tolist(),
                             lateralFriction=entry.friction, restitution=entry.restitution,
                             linearDamping=0.0, angularDamping=0.0,
                             activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING)
            c.resetBaseVelocity(body, list(entry.velocity), list(entry.angular_velocity))
            self.ids.append(body)
            self.mass.append(mass)
            self.start.append(com)
            self.axes0.append(axes)
        #: (nbody, 3, 4) [R | t]: each body's move from its pose at t = 0, now.
        self.pose = self.poses()

    def _concave(self, mesh: Any) -> int:
        """A collision shape of ``mesh`` as it is (world coordinates)."""
        return self.client.createCollisionShape(
            self.pb.GEOM_MESH, vertices=mesh.vertices.tolist(),
            indices=mesh.faces.ravel().tolist(), flags=self.pb.GEOM_FORCE_CONCAVE_TRIMESH)

    def _place_kinematic(self, time: float, dt: float) -> None:
        """The animated obstacles where the step of ``dt`` that ends at
        ``time`` (s) ends, moving as over that step."""
        from scipy.spatial.transform import Rotation

        c = self.client
        for body, m in zip(self.kinematic, self.motions):
            (r1, t1), (r0, t0) = m.pose(time), m.pose(time - dt)
            turn = Rotation.from_matrix(r1 @ r0.T).as_rotvec() / dt
            c.resetBasePositionAndOrientation(body, t1.tolist(), _quaternion(r1))
            c.resetBaseVelocity(body, ((t1 - t0) / dt).tolist(), turn.tolist())

    def step(self, forces: np.ndarray, time: float, dt: float) -> None:
        """Advance one time step of ``dt``, which ends at ``time`` (s), with
        the fluid's ``forces`` (nbody, 6: force in N, moment about the
        origin in N m) on the bodies."""
        c = self.client
        if dt != self.time_step:
            c.setPhysicsEngineParameter(fixedTimeStep=dt)
            self.time_step = dt
        self._place_kinematic(time, dt)
        for body, f in zip(self.ids, np.asarray(forces, dtype=np.float64)):
            com = np.asarray(c.getBasePositionAndOrientation(body)[0])
            torque = f[3:] - np.cross(com, f[:3])  # about the centre of mass
            c.applyExternalForce(body, -1, f[:3].tolist(), com.tolist(), self.pb.WORLD_FRAME)
            c.applyExternalTorque(body, -1, torque.tolist(), self.pb.WORLD_FRAME)
        c.stepSimulation()
        self.pose = self.poses()

    def mark(self) -> None:
        """Keep the bodies' places and velocities, for ``rewind``. Bullet's
        own saveState serializes every collision mesh (about 90 ms for a
        20K-triangle obstacle), too slow for every step."""
        c = self.client
        self._marked = [(c.getBasePositionAndOrientation(b), c.getBaseVelocity(b))
                        for b in self.ids]

    def rewind(self) -> None:
        """The bodies back where ``mark`` kept them."""
        c = self.client
        for body, ((com, q), (v, w)) in zip(self.ids, self._marked):
            c.resetBasePositionAndOrientation(body, com, q)
            c.resetBaseVelocity(body, v, w)
        self.pose = self.poses()

    def _turn(self, k: int, quaternion: Sequence[float]) -> np.ndarray:
        """Body k's rotation from t = 0 at Bullet's orientation ``quaternion``
        of its principal frame."""
        return _matrix(quaternion) @ self.axes0[k].T

    def poses(self) -> np.ndarray:
        """(nbody, 3, 4) [R | t]: each body's move from its pose at t = 0."""
        out = np.empty((len(self.ids), 3, 4))
        for k, body in enumerate(self.ids):
            com, q = self.client.getBasePositionAndOrientation(body)
            r = self._turn(k, q)
            out[k, :, :3], out[k, :, 3] = r, np.asarray(com) - r @ self.start[k]
        return out

    def summary(self, names: Sequence[str]) -> list[dict]:
        """Each body for the manifest: its mass and its centre of mass at
        t = 0, from which ``bodies/`` gives its moves."""
        return [{"name": name, "mass": float(m), "centre_of_mass": [float(v) for v in c]}
                for name, m, c in zip(names, self.mass, self.start)]

    def state(self, names: Sequence[str], forces: np.ndarray, owed: np.ndarray) -> list[dict]:
        """Each body for ``bodies/frame_NNNN.json``: its centre of mass, the
        orientation of its move from t = 0 as a quaternion [w, x, y, z],
        velocities, ``forces`` (nbody, 6), the fluid's mean over the frame,
        and ``owed`` (nbody, 6), the impulse of the frame's last step, which
        Bullet gives the body over the next step: the water has already
        taken its reaction, so the body's momentum plus that impulse is what
        the exchange conserves."""
        out = []
        for k, (body, name) in enumerate(zip(self.ids, names)):
            com, q = self.client.getBasePositionAndOrientation(body)
            v, w = self.client.getBaseVelocity(body)
            x, y, z, s = _quaternion(self._turn(k, q))
            out.append({"name": name, "position": [float(a) for a in com],
                        "quaternion": [s, x, y, z], "velocity": [float(a) for a in v],
                        "angular_velocity": [float(a) for a in w],
                        "force": [float(a) for a in forces[k, :3]],
                        "impulse": [float(a) for a in owed[k, :3]]})
        return out
