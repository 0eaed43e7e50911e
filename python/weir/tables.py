"""The scene's tables: one frozen dataclass per TOML table, whose fields are
the rows of the schema (``schema.key(kind, default, check)``, ``weir.schema``),
and ``TABLES``, which maps each TOML name to its dataclass. A later feature
adds a key by adding one field, and a table by adding one dataclass and one
``TABLES`` entry. Also the lattice the fluid boxes are filled on.
"""
from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import schema
from .errors import WeirError
from .schema import fail as _fail
from .schema import label as _label
from .schema import show as _show
from .methods import FREE_SURFACE, KERNELS
from .methods import NAMES as METHOD_NAMES
from .flow import FACES
from .shapes import DEFAULT_TEXT, SHAPES

#: Lattice counts are floor(extent / spacing + LATTICE_EPS), so that an extent
#: that is a whole number of spacings up to rounding gets all its layers.
LATTICE_EPS = 1e-6


#: Keys that were replaced, and what to write instead.
REPLACED_KEYS = {
    "clamp_pressure": 'free_surface = "clamp" (or the default "corrected_kernel", with which '
                      "the clamp never acted)",
    "corrected_kernel": 'free_surface = "corrected_kernel" (the default), "clamp" or "none"',
    "viscosity": "kinematic_viscosity in m^2/s (water 1e-6, oil 9e-5, honey 5e-3); the old "
                 "XSPH factor acted per time step and is now xsph, a rate in 1/s (the old "
                 "value / time_step: 10 for 0.01 at 1 ms, the default)",
}


def _shape_name(value: str) -> str | None:
    if value in SHAPES:
        return None
    close = difflib.get_close_matches(value, SHAPES, n=1)
    hint = f" (did you mean {json.dumps(close[0])}?)" if close else ""
    return (f"unknown shape{hint}; the built-in shapes are "
            + ", ".join(json.dumps(c) for c in SHAPES))


#: The ranges of the vectors shared by several tables.
SPEED = schema.each_within(1000.0, "m/s")


PLACE = schema.each_within(1e5, "m")
#: Euler angles: float64 sin and cos lose every digit long before 1e300 degrees.
TURN = schema.each_within(36000.0, "degrees")


SCALE: schema.Check = lambda value: (None if all(1e-6 <= v <= 1e5 for v in value)  # noqa: E731
                              else "must be between 1e-06 and 100000 on every axis")


@dataclass(frozen=True)
class Simulation:
    """``[simulation]``: time stepping and the PCISPH solver.

    Attributes
    ----------
    particle_radius : float
        r in m; rest spacing d = 2r, kernel support radius h = 4r.
    time_step : float
        The time step dt in s; with ``adaptive``, the first step.
    fps : float
        Frames per second of the baked animation (1/s).
    frames : int
        Number of frames to bake.
    density_error : float
        PCISPH threshold on the density error, a fraction of rho0.
    min_iterations, max_iterations : int
        Bounds on the PCISPH corrections per step.
    threads : int
        OpenMP threads, 0 = all cores.
    gravity : tuple of 3 float
        Acceleration in m/s^2 (Z up).
    method : str
        Boundary method for solids, one of ``weir.methods.NAMES``: "nie"
        (the paper's weighted boundary particles) or "ihmsen" (the Ihmsen et
        al. 2010 baseline).
    free_surface : str
        What keeps the free surface from clumping: "corrected_kernel" (the
        paper's eqs. (10)-(11)), "clamp" (pressures kept >= 0) or "none".
    density_error_p99 : float
        PCISPH also corrects until 99 % of the particles are compressed by
        less than this fraction of rho0.
    surface_tension : float
        Becker & Teschner 2007 cohesion coefficient kappa, >= 0 (0 = none),
        in the units of ``weir.core.SolverParams.surface_tension``.
    friction : float
        Tangential factor, 0 (free slip) to 1, of the ihmsen baseline's
        velocity correction at solids.
    kernel : str
        The SPH kernel, one of ``weir.methods.KERNELS``: "cubic" (the
        paper's cubic spline) or "wendland" (Wendland C2).
    adaptive : bool
        Each step's size from the flow (``weir.timestep``): at most ``cfl``
        spacings per step at the largest speed, and a step whose corrections
        fail is taken again at half the size.
    cfl : float
        With ``adaptive``: the most of the spacing 2r the fastest particle
        may move in a step.
    min_time_step, max_time_step : float or None
        With ``adaptive``: bounds on the step in s; None: ``time_step`` / 64
        and the frame (1 / fps).
    """

    particle_radius: float = schema.key(schema.number, 0.0125, schema.within(1e-4, 10.0, "m"))
    time_step: float = schema.key(schema.number, 0.001, schema.within(1e-6, 1.0, "s"))
    fps: float = schema.key(schema.number, 25.0, schema.within(0.01, 1000.0))
    frames: int = schema.key(schema.integer, 50, schema.within(1, 10_000_000))
    density_error: float = schema.key(schema.number, 0.01, schema.open_interval(0, 1))
    density_error_p99: float = schema.key(schema.number, 0.01, schema.open_interval(0, 1))
    min_iterations: int = schema.key(schema.integer, 3, schema.within(1, 10_000))
    max_iterations: int = schema.key(schema.integer, 50, schema.within(1, 10_000))
    threads: int = schema.key(schema.integer, 0, schema.at_least(0))
    gravity: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, -9.81),
                                               schema.each_within(1000.0, "m/s^2"))
    method: str = schema.key(schema.string, METHOD_NAMES[0], schema.one_of(*METHOD_NAMES))
    free_surface: str = schema.key(schema.string, FREE_SURFACE[0], schema.one_of(*FREE_SURFACE))
    surface_tension: float = schema.key(schema.number, 0.0, schema.within(0, 1e4))
    friction: float = schema.key(schema.number, 0.0, schema.closed_interval(0, 1))
    kernel: str = schema.key(schema.string, "cubic", schema.one_of(*KERNELS))
    adaptive: bool = schema.key(schema.boolean, True)
    cfl: float = schema.key(schema.number, 0.4, schema.within(0.01, 1.0))
    min_time_step: float | None = schema.key(schema.number, None, schema.within(1e-7, 1.0, "s"))
    max_time_step: float | None = schema.key(schema.number, None, schema.within(1e-6, 10.0, "s"))


@dataclass(frozen=True)
class Fluid:
    """``[fluid]``: material of the liquid.

    Attributes
    ----------
    rest_density : float
        rho0 in kg/m^3.
    kinematic_viscosity : float
        nu in m^2/s (water at 20 C 1e-6, olive oil 1e-4, honey 2e-3 to
        1e-2), against the liquid itself, the solids and the walls (no slip).
    xsph : float
        XSPH smoothing rate in 1/s, 0 (off) to 1000: each particle's
        velocity relaxes towards its neighbours' average at this rate, the
        same at any time step. It calms the particles at the kernel's scale
        and fades as the resolution grows (on a smooth flow it acts as a
        viscosity of xsph 0.6 r^2).
    mass : float
        Particle mass in kg; 0 derives the mass at which the rest lattice
        of spacing 2r reads rho0 (rho0 * (2r)^3 for the cubic spline).
    """

    rest_density: float = schema.key(schema.number, 1000.0, schema.within(1.0, 1e5, "kg/m^3"))
    kinematic_viscosity: float = schema.key(schema.number, 1e-6, schema.closed_interval(0, 1))
    xsph: float = schema.key(schema.number, 10.0, schema.within(0.0, 1000.0, "1/s"))
    mass: float = schema.key(schema.number, 0.0, schema.zero_or_within(1e-12, 1e6, "kg"))


@dataclass(frozen=True)
class Container:
    """``[container]``: the axis-aligned box holding the fluid.

    Attributes
    ----------
    min, max : tuple of 3 float
        Opposite corners of the interior in m.
    open : tuple of str
        Faces without a wall ("-x", "+x", "-y", "+y", "-z", "+z"): the
        fluid that leaves through one is removed (``weir.flow``).
    """

    min: tuple[float, float, float] = schema.key(schema.vec3, check=schema.each_within(1e5, "m"))
    max: tuple[float, float, float] = schema.key(schema.vec3, check=schema.each_within(1e5, "m"))
    open: tuple[str, ...] = schema.key(schema.strings, (), schema.each_one_of(*FACES))


@dataclass(frozen=True)
class FluidBox:
    """``[[fluid_box]]``: a block filled with fluid at rest spacing.

    Attributes
    ----------
    min, max : tuple of 3 float
        Opposite corners in m.
    velocity : tuple of 3 float
        Initial velocity in m/s.
    """

    min: tuple[float, float, float] = schema.key(schema.vec3, check=schema.each_within(1e5, "m"))
    max: tuple[float, float, float] = schema.key(schema.vec3, check=schema.each_within(1e5, "m"))
    velocity: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), SPEED)


@dataclass(frozen=True, kw_only=True)
class Placement:
    """Where a mesh goes in the scene: scaled, then rotated, then translated
    (``weir.mesh.transform_matrix``). The keys of every table that places a mesh.

    Attributes
    ----------
    scale : tuple of 3 float
        Scale factors per axis (a single number scales uniformly).
    rotation : tuple of 3 float
        Euler angles in degrees, about X, then Y, then Z.
    translation : tuple of 3 float
        Offset in m.
    """

    scale: tuple[float, float, float] = schema.key(schema.scale3, (1.0, 1.0, 1.0), SCALE)
    rotation: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), TURN)
    translation: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), PLACE)


@dataclass(frozen=True, kw_only=True)
class FluidMesh(Placement):
    """``[[fluid_mesh]]``: a closed mesh filled with fluid at rest spacing.

    The mesh is placed (``Placement``) and filled on the container's lattice
    (``weir.fill``).

    Attributes
    ----------
    mesh : str
        Closed mesh file (OBJ, STL, PLY); relative to the scene file, stored resolved.
    velocity : tuple of 3 float
        Initial velocity in m/s.
    """

    mesh: str = schema.key(schema.string)
    velocity: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), SPEED)


def tables(value: Any) -> tuple:
    """An array of tables (``[[obstacle.keyframe]]``), each checked later."""
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, dict) for v in value):
        raise schema.BadType("an array of tables, one [[obstacle.keyframe]] per key")
    return tuple(value)


@dataclass(frozen=True)
class Keyframe:
    """``[[obstacle.keyframe]]``: where an animated obstacle is at a time
    (``weir.motion``).

    Attributes
    ----------
    time : float
        s, from the start of the bake.
    translation : tuple of 3 float
        Offset in m.
    rotation : tuple of 3 float
        Euler angles in degrees, about X, then Y, then Z.
    """

    time: float = schema.key(schema.number, check=schema.within(0.0, 1e7, "s"))
    translation: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), PLACE)
    rotation: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), TURN)


@dataclass(frozen=True, kw_only=True)
class Obstacle(Placement):
    """``[[obstacle]]``: a static solid, a mesh file or a built-in shape.

    Exactly one of ``mesh`` and ``shape`` is given. The solid is placed
    (``Placement``).

    Attributes
    ----------
    mesh : str or None
        Mesh file (OBJ, STL, PLY); relative to the scene file, stored resolved.
    shape : str or None
        A built-in shape, one of ``weir.shapes.SHAPES``.
    text : str
        The text of ``shape = "letters"`` (ignored otherwise).
    sampling : str
        Boundary particle sampling: "even", "vertices" or "random".
    spacing : float
        Boundary particle spacing in m; 0 means the fluid's spacing 2r
        (see ``Scene.boundary_spacing``).
    seed : int
        Seed of the "random" sampling.
    keyframe : tuple of Keyframe
        Two or more make it an animated obstacle (``weir.motion``); its
        translation and rotation are then its pose at t = 0.
    mesh_sequence : str or None
        A deforming obstacle (``weir.deform``): a mesh file per frame, the
        run of ``#`` in the name standing for the frame number; relative to
        the scene file, stored resolved. Instead of ``mesh`` or ``shape``.
    """

    mesh: str | None = schema.key(schema.string, None)
    shape: str | None = schema.key(schema.string, None, _shape_name)
    text: str = schema.key(schema.string, DEFAULT_TEXT, schema.visible)
    sampling: str = schema.key(schema.string, "even", schema.one_of("even", "vertices", "random"))
    spacing: float = schema.key(schema.number, 0.0, schema.at_least(0))
    seed: int = schema.key(schema.integer, 0, schema.at_least(0))
    keyframe: tuple = schema.key(tables, ())
    mesh_sequence: str | None = schema.key(schema.string, None)

    @property
    def moving(self) -> bool:
        """Whether keyframes move it or it deforms."""
        return len(self.keyframe) > 0 or self.mesh_sequence is not None


@dataclass(frozen=True, kw_only=True)
class RigidBody(Obstacle):
    """``[[rigid_body]]``: a solid that the liquid pushes, and that pushes it
    (``weir.rigid``). Placed and sampled as an obstacle; its motion comes
    from Bullet, so it has no keyframes.

    Attributes
    ----------
    name : str
        Its name in ``bodies/frame_NNNN.json`` (default ``rigid_body_N``).
    density : float
        kg/m^3 of the solid; or
    mass : float
        kg; give one of them.
    velocity, angular_velocity : tuple of 3 float
        At t = 0, m/s and rad/s.
    friction, restitution : float
        Of its contacts with other solids and the container (Bullet's).
    """

    name: str = schema.key(schema.string, "")
    density: float = schema.key(schema.number, 0.0, schema.zero_or_within(1.0, 1e5, "kg/m^3"))
    mass: float = schema.key(schema.number, 0.0, schema.zero_or_within(1e-9, 1e9, "kg"))
    velocity: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), SPEED)
    angular_velocity: tuple[float, float, float] = schema.key(
        schema.vec3, (0.0, 0.0, 0.0), schema.each_within(1000.0, "rad/s"))
    friction: float = schema.key(schema.number, 0.5, schema.within(0.0, 10.0))
    restitution: float = schema.key(schema.number, 0.1, schema.closed_interval(0, 1))

    @property
    def moving(self) -> bool:
        return True


@dataclass(frozen=True)
class EmitterKey:
    """``[[emitter.keyframe]]``: where an animated emitter's centre is at a time.

    Attributes
    ----------
    time : float
        s, from the start of the bake.
    center : tuple of 3 float
        m.
    """

    time: float = schema.key(schema.number, check=schema.within(0.0, 1e7, "s"))
    center: tuple[float, float, float] = schema.key(schema.vec3, check=PLACE)


@dataclass(frozen=True, kw_only=True)
class Emitter(Placement):
    """``[[emitter]]``: a disc, a rectangle or a closed mesh that adds liquid
    while it runs (``weir.flow``).

    Attributes
    ----------
    shape : str
        "disc" (``radius``) or "rectangle" (``size``); ignored with ``mesh``.
    center : tuple of 3 float
        m; with keyframes, the first key's.
    normal : tuple of 3 float
        The direction the liquid leaves in (any length but 0).
    radius : float
        m, of a disc.
    size : tuple of 2 float
        m, of a rectangle: along the plane's horizontal axis (X for a
        vertical normal), then the other (``weir.flow.emitter_frame``).
    speed : float
        m/s along the normal, of a disc or rectangle.
    mesh : str or None
        A closed mesh (OBJ, STL, PLY), placed (``Placement``), whose inside
        it keeps full of liquid moving at ``velocity``; relative to the
        scene file, stored resolved.
    velocity : tuple of 3 float
        m/s, of a mesh emitter's liquid.
    start, stop : float
        s: it runs from start to stop (None: to the end of the bake).
    keyframe : tuple of EmitterKey
        Two or more move a disc's or rectangle's centre (linear between
        them, held outside).
    """

    speed: float | None = schema.key(schema.number, None, schema.within(1e-3, 1000.0, "m/s"))
    center: tuple[float, float, float] | None = schema.key(schema.vec3, None, PLACE)
    shape: str = schema.key(schema.string, "disc", schema.one_of("disc", "rectangle"))
    normal: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, -1.0), PLACE)
    radius: float = schema.key(schema.number, 0.0, schema.within(0.0, 1e5, "m"))
    size: tuple[float, float] = schema.key(schema.vec2, (0.0, 0.0), PLACE)
    mesh: str | None = schema.key(schema.string, None)
    velocity: tuple[float, float, float] = schema.key(schema.vec3, (0.0, 0.0, 0.0), SPEED)
    start: float = schema.key(schema.number, 0.0, schema.within(0.0, 1e7, "s"))
    stop: float | None = schema.key(schema.number, None, schema.within(0.0, 1e7, "s"))
    keyframe: tuple = schema.key(tables, ())


@dataclass(frozen=True, kw_only=True)
class Sink(Placement):
    """``[[sink]]``: an axis-aligned box, or a closed mesh, that removes the
    fluid whose centre enters it (``weir.flow``).

    Attributes
    ----------
    min, max : tuple of 3 float or None
        Opposite corners of the box in m; or
    mesh : str or None
        A closed mesh (OBJ, STL, PLY), placed (``Placement``); relative to
        the scene file, stored resolved.
    """

    min: tuple[float, float, float] | None = schema.key(schema.vec3, None, PLACE)
    max: tuple[float, float, float] | None = schema.key(schema.vec3, None, PLACE)
    mesh: str | None = schema.key(schema.string, None)


@dataclass(frozen=True)
class Output:
    """``[output]``: what a bake writes.

    Attributes
    ----------
    particles : bool
        Write a PLY file of the particles per frame (``frame_NNNN.ply``).
    vdb : bool
        Write an OpenVDB file per frame (``vdb/frame_NNNN.vdb``).
    mesh : bool
        Write a surface mesh per frame (``mesh/frame_NNNN.ply`` or ``.obj``).
    mesh_format : str
        "ply" (binary, with per-vertex velocity) or "obj".
    voxel_size : float
        VDB and mesh voxel size in m; 0 = the particle radius.
    state_every : int
        Frames between resume snapshots (``state/``), >= 1.
    """

    particles: bool = schema.key(schema.boolean, True)
    vdb: bool = schema.key(schema.boolean, False)
    mesh: bool = schema.key(schema.boolean, False)
    mesh_format: str = schema.key(schema.string, "ply", schema.one_of("ply", "obj"))
    voxel_size: float = schema.key(schema.number, 0.0, schema.at_least(0))
    state_every: int = schema.key(schema.integer, 1, schema.at_least(1))


@dataclass(frozen=True)
class Table:
    """How a TOML table maps onto a ``Scene`` attribute."""

    cls: type
    attr: str
    array: bool = False
    missing: str | None = None  # message when absent; None: optional


TABLES: dict[str, Table] = {
    "simulation": Table(Simulation, "simulation"),
    "fluid": Table(Fluid, "fluid"),
    "container": Table(Container, "container", missing="missing table [container]"),
    "fluid_box": Table(FluidBox, "fluid_boxes", array=True),
    "fluid_mesh": Table(FluidMesh, "fluid_meshes", array=True),
    "obstacle": Table(Obstacle, "obstacles", array=True),
    "rigid_body": Table(RigidBody, "rigid_bodies", array=True),
    "emitter": Table(Emitter, "emitters", array=True),
    "sink": Table(Sink, "sinks", array=True),
    "output": Table(Output, "output"),
}


def bound_tolerance(*values: Any) -> float:
    """A length in m below which two coordinates are the same point: 64 times
    the float32 rounding of the largest of them (Blender writes float32), at
    least that of 1 m."""
    scale = max([1.0] + [abs(float(v)) for v in np.ravel(values)])
    return 64.0 * float(np.finfo(np.float32).eps) * scale


def clipped_box(box: FluidBox, container: Container) -> tuple[np.ndarray, np.ndarray]:
    """A fluid box's corners, clipped to the container: a box that reaches
    past it by rounding only (a float32 0.800000012 for 0.8) fills up to it."""
    return (np.maximum(np.asarray(box.min, dtype=np.float64), container.min),
            np.minimum(np.asarray(box.max, dtype=np.float64), container.max))


def lattice_shape(box: FluidBox, spacing: float, container: Container) -> tuple[int, int, int]:
    lo, hi = clipped_box(box, container)
    tol = bound_tolerance(container.min, container.max)
    return tuple(max(int(math.floor((h - l + tol) / spacing + LATTICE_EPS)), 0)
                 for l, h in zip(lo, hi))


def fill_lattice(scene: Any, fluid: FluidMesh, index: int) -> tuple[np.ndarray, np.ndarray]:
    """A fluid mesh's lattice indices and bounds, or a SceneError naming it."""
    from .fill import fill_mesh

    c, r, d = scene.container, scene.simulation.particle_radius, scene.spacing
    try:
        lattice, bounds = fill_mesh(fluid.mesh, fluid.scale, fluid.rotation, fluid.translation,
                                    np.asarray(c.min) + r, d)
    except WeirError as e:
        _fail(scene.path, f"{_label('fluid_mesh', index)} mesh {_show(fluid.mesh)}: "
              + str(e).removeprefix(f"mesh file {fluid.mesh}: "))
    # A lattice point on a face of the mesh counts as inside: one on a face
    # that lies on a wall would start on the wall. None may lie closer than
    # r to the walls.
    points = np.asarray(c.min) + r + lattice * d
    tol = bound_tolerance(c.min, c.max)
    inner = np.all((points >= np.asarray(c.min) + r - tol)
                   & (points <= np.asarray(c.max) - r + tol), axis=1)
    return (lattice if inner.all() else lattice[inner]), bounds
