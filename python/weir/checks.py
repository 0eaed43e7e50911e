"""The checks across keys of a parsed scene, run in order by
``weir.scene.parse_scene``: each raises the SceneError that names the keys
concerned and the fix (a time step longer than a frame, fluid outside the
container, overlapping fluid, more particles than ids, ...).
"""
from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .schema import fail as _fail
from .schema import label as _label
from .schema import show as _show
from .tables import FluidBox, bound_tolerance, fill_lattice

if TYPE_CHECKING:
    from .scene import Scene

#: Particle ids are int32.
MAX_PARTICLES = 2**31 - 1
#: A particle may cross at most this fraction of the kernel support per step
#: (the bake's blow-up test; an emitter's speed is checked against it).
MAX_SUPPORT_FRACTION = 0.5
#: The viscous term's step condition, dt <= VISCOUS_FACTOR (h / 2)^2 / nu with
#: h / 2 = 2r the smoothing length (Morris, Fox, Zhu 1997).
VISCOUS_FACTOR = 0.125


def viscous_step(radius: float, nu: float) -> float:
    """The longest step the explicit viscous term takes stably, s (inf for nu = 0)."""
    return VISCOUS_FACTOR * (2.0 * radius) ** 2 / nu if nu > 0.0 else math.inf


def smoothing_step(xsph: float) -> float:
    """The longest step in which XSPH's average at rate ``xsph`` (1/s) takes
    at most the whole velocity difference, s (inf for xsph = 0)."""
    return 1.0 / xsph if xsph > 0.0 else math.inf


def _check_has_fluid(scene: Scene) -> None:
    if not scene.fluid_boxes and not scene.fluid_meshes and not scene.emitters:
        _fail(scene.path, "the scene has no fluid: add at least one [[fluid_box]], "
              "[[fluid_mesh]] or [[emitter]]")


def _check_emitters(scene: Scene) -> None:
    """Each emitter emits something, from inside the container (r from its
    walls, wherever its keyframes take it)."""
    from .flow import HELD_LAYERS, MeshEmitter, emitter_frame, emitter_lattice

    c, r, d = scene.container, scene.simulation.particle_radius, scene.spacing
    for i, e in enumerate(scene.emitters, 1):
        label = _label("emitter", i)
        if e.stop is not None and not e.stop > e.start:
            _fail(scene.path, f"{label} stop = {e.stop:g} s is not after start = {e.start:g} s")
        if e.mesh is not None:
            _check_inside(scene, label, _flow_mesh(
                scene, lambda: MeshEmitter(e, scene.spacing, 1.0, label)))
            continue
        if not np.linalg.norm(e.normal) > 0.0:
            _fail(scene.path, f"{label} normal = {_show(e.normal)}: give the direction the "
                  "liquid leaves in (a vector that is not 0)")
        end = scene.simulation.frames / scene.simulation.fps
        if e.start >= end:
            _fail(scene.path, f"{label} start = {e.start:g} s is not before the bake's end "
                  f"({scene.simulation.frames} frames, {end:g} s): it would emit nothing")
        if e.shape == "disc" and not e.radius > 0.0:
            _fail(scene.path, f"{label} is a disc: give its radius (m), e.g. radius = {4 * d:g}")
        if e.shape == "rectangle" and not min(e.size) >= d:
            _fail(scene.path, f"{label} is a rectangle: give its size = [a, b] (m), both at "
                  f"least the spacing {d:g} m (2 * particle_radius)")
        reach = max(e.radius if e.shape == "disc" else max(e.size), 0.0)
        if reach > float(np.linalg.norm(np.subtract(c.max, c.min))):
            _fail(scene.path, f"{label} is {reach:g} m across, larger than the container: "
                  "make it smaller")
        h = 4.0 * r  # the kernel support
        limit = MAX_SUPPORT_FRACTION * h / scene.step_time
        if e.speed > limit:
            _fail(scene.path, f"{label} speed = {e.speed:g} m/s is more than the "
                  f"{limit:.3g} m/s that steps of {scene.step_time:.4g} s allow (half the "
                  f"support 4 * particle_radius per step): lower time_step to "
                  f"{MAX_SUPPORT_FRACTION * h / e.speed:.2g} s or less, or the speed")
        points = emitter_lattice(e, d)
        if len(points) == 0:
            _fail(scene.path, f"{label} radius = {e.radius:g} m holds no particle of the "
                  f"spacing {d:g} m (2 * particle_radius): make it at least {d:g} m")
        frame = emitter_frame(e.normal)
        plane = points @ frame[:2]
        nozzle = plane + HELD_LAYERS * d * frame[2]  # where it lets its liquid go
        centers = [k.center for k in e.keyframe] or [e.center]
        for center in centers:
            p = np.asarray(center) + plane
            out = _beyond(scene, p.min(axis=0), p.max(axis=0), r)
            if out:
                _fail(scene.path, f"{label} at center {_show(tuple(center))} reaches outside "
                      f"the container (min {_show(c.min)}, max {_show(c.max)}, less "
                      f"particle_radius {r:g} m) along {', '.join('xyz'[k] for k in out)}: "
                      "move it or make it smaller")
            q = np.asarray(center) + nozzle
            # along the normal only: beside the walls it fills as a fluid box does
            near = [k for k in _beyond(scene, q.min(axis=0), q.max(axis=0), d)
                    if abs(frame[2][k]) > 1e-6]
            if near:
                _fail(scene.path, f"{label} at center {_show(tuple(center))} faces a container "
                      f"wall along {', '.join('xyz'[k] for k in near)} too closely: it holds "
                      f"the liquid it emits for {HELD_LAYERS} spacings ({HELD_LAYERS * d:g} m), "
                      f"which must end 2 * particle_radius ({d:g} m) from the walls; move it "
                      "back or turn it")


def _flow_mesh(scene: Scene, make: Callable[[], Any]):
    """``make()``, a mesh emitter or sink, or the SceneError that says what
    is wrong with its mesh."""
    from .errors import WeirError

    try:
        return make()
    except WeirError as e:
        _fail(scene.path, str(e))


def _beyond(scene: Scene, lo, hi, margin: float) -> list[int]:
    """The axes along which the box lo..hi comes closer than ``margin`` (m)
    to the container's walls, or past them (to rounding)."""
    c = scene.container
    tol = bound_tolerance(c.min, c.max)
    return [k for k in range(3)
            if lo[k] < c.min[k] + margin - tol or hi[k] > c.max[k] - margin + tol]


def _check_inside(scene: Scene, label: str, shape) -> None:
    c, r = scene.container, scene.simulation.particle_radius
    out = _beyond(scene, shape.lo, shape.hi, r)
    if out:
        _fail(scene.path, f"{label} mesh (min {_show(tuple(shape.lo.tolist()))}, max "
              f"{_show(tuple(shape.hi.tolist()))}) reaches outside the container (min "
              f"{_show(c.min)}, max {_show(c.max)}, less particle_radius {r:g} m) along "
              f"{', '.join('xyz'[k] for k in out)}: move it or make it smaller")


def _check_sinks(scene: Scene) -> None:
    from .flow import SinkMesh

    for i, sink in enumerate(scene.sinks, 1):
        if sink.mesh is not None:
            _flow_mesh(scene, lambda: SinkMesh(sink, _label("sink", i)))
        if sink.mesh is None and _bad_axes(sink.min, sink.max):
            _fail(scene.path, f"{_label('sink', i)} min = {_show(sink.min)} must be below max "
                  f"= {_show(sink.max)} on every axis (not on {_bad_axes(sink.min, sink.max)})")


def _check_iterations(scene: Scene) -> None:
    sim = scene.simulation
    if sim.max_iterations < sim.min_iterations:
        _fail(scene.path, f"[simulation] max_iterations = {sim.max_iterations} is less than "
              f"min_iterations = {sim.min_iterations}")


#: The voxel sizes the OpenVDB export accepts, in particle radii
#: (csrc/vdb/weir_vdb.cpp refuses others).
VOXEL_RADII = (1 / 8, 4 / 3)


def voxel_grid_bytes(voxel_size: float, radius: float, particles: int) -> float:
    """The least memory a frame's VDB grid takes at ``voxel_size`` (> 0): the
    fluid's volume, each particle's (2r)^3, in float voxels."""
    return particles * (2.0 * radius / voxel_size) ** 3 * 4.0


def voxel_size_problem(voxel_size: float, radius: float,
                       particles: int | None = None) -> str | None:
    """What is wrong with a VDB and mesh voxel size (0: the default), or None;
    with ``particles``, a too fine one says the memory it would need."""
    lo, hi = VOXEL_RADII[0] * radius, VOXEL_RADII[1] * radius
    if voxel_size == 0 or lo <= voxel_size <= hi:
        return None
    need = ""
    if particles and voxel_size < lo:
        need = (f" (a grid that fine needs at least "
                f"{voxel_grid_bytes(voxel_size, radius, particles) / 1e9:.3g} GB a frame for "
                f"{particles:,} particles)")
    return (f"voxel size {voxel_size:g} m is too {'fine' if voxel_size < lo else 'coarse'} for "
            f"particle radius {radius:g} m{need}: use {lo:.3g} to {hi:.3g} m (r / 8 to 4/3 r), "
            f"or 0 for the default {radius:g} m")


def _check_output(scene: Scene) -> None:
    o = scene.output
    if not (o.particles or o.vdb or o.mesh):
        warnings.warn("[output] particles, vdb and mesh are all false: the bake writes no "
                      "frames, only its manifest and resume snapshots", stacklevel=4)


def _check_voxel_size(scene: Scene) -> None:
    problem = voxel_size_problem(scene.output.voxel_size, scene.simulation.particle_radius,
                                 scene.particle_count)
    if problem:
        _fail(scene.path, f"[output] voxel_size: {problem}")


#: Relative slack of "time_step fills a frame": decimal steps such as 0.001 at
#: 25 fps are not exact in binary.
STEP_SLACK = 1e-9


def _check_steps_per_frame(scene: Scene) -> None:
    sim = scene.simulation
    if sim.time_step * sim.fps > 1.0 + STEP_SLACK:
        _fail(scene.path, f"[simulation] time_step = {sim.time_step!r} s is longer than a frame "
              f"(1/fps = {1 / sim.fps:.4g} s at fps = {sim.fps:g}); set time_step to at most "
              f"{1 / sim.fps:.4g} s or lower fps")


def _check_viscous_step(scene: Scene) -> None:
    sim, nu, xsph = scene.simulation, scene.fluid.kinematic_viscosity, scene.fluid.xsph
    limit = viscous_step(sim.particle_radius, nu)
    # adaptive: its shortest step, then its first (weir.timestep keeps the
    # others within both limits); fixed: the one step
    steps = ((("min_time_step", scene.min_step, ""),
              ("time_step", sim.time_step, ", the first step,"))
             if sim.adaptive else (("time_step", scene.step_time, ""),))
    for what, dt, which in steps:
        if dt > limit * (1.0 + STEP_SLACK):
            _fail(scene.path, f"[simulation] {what} = {dt:.4g} s{which} is longer than the "
                  f"{limit:.3g} s that [fluid] kinematic_viscosity = {nu:g} m^2/s allows at "
                  f"particle_radius = {sim.particle_radius:g} m (0.125 (2r)^2 / nu, Morris et "
                  f"al. 1997); set {what} to at most {limit:.3g} s"
                  + ("" if sim.adaptive else " or adaptive = true") + ", or lower the viscosity")
        if dt > smoothing_step(xsph) * (1.0 + STEP_SLACK):
            _fail(scene.path, f"[fluid] xsph = {xsph:g} 1/s would smooth more than a particle's "
                  f"whole velocity in a step of {dt:.4g} s ({what}{which.rstrip(',')}); set xsph "
                  f"to at most "
                  f"{1.0 / dt:.3g} 1/s or {what} to at most {1.0 / xsph:.3g} s")


def _check_adaptive(scene: Scene) -> None:
    sim = scene.simulation
    if not sim.adaptive:
        given = [k for k, unset in (("cfl", sim.cfl == 0.4), ("min_time_step",
                                    sim.min_time_step is None),
                                    ("max_time_step", sim.max_time_step is None)) if not unset]
        if given:
            one = len(given) == 1
            _fail(scene.path, f"[simulation] {', '.join(given)} appl{'ies' if one else 'y'} to "
                  f"adaptive steps only: set adaptive = true, or remove "
                  f"{'it' if one else 'them'}")
        return
    lo, hi, dt = scene.min_step, scene.max_step, scene.step_time
    if lo > hi:
        _fail(scene.path, f"[simulation] min_time_step ({lo:.4g} s) is above max_time_step "
              f"({hi:.4g} s); set min_time_step below max_time_step")
    if not lo <= dt <= hi:
        _fail(scene.path, f"[simulation] time_step = {sim.time_step!r} s, the first step, must lie "
              f"between min_time_step ({lo:.4g} s) and max_time_step ({hi:.4g} s); change "
              "time_step or the bound")
    if hi * sim.fps > 1.0 + STEP_SLACK:
        _fail(scene.path, f"[simulation] max_time_step = {hi!r} s is longer than a frame "
              f"(1/fps = {1 / sim.fps:.4g} s); set it to at most {1 / sim.fps:.4g} s")


def _bad_axes(lo: tuple[float, ...], hi: tuple[float, ...]) -> str:
    return ", ".join("xyz"[k] for k in range(3) if not lo[k] < hi[k])


def _check_container(scene: Scene) -> None:
    c = scene.container
    if _bad_axes(c.min, c.max):
        _fail(scene.path, f"[container] min = {_show(c.min)} must be below max = {_show(c.max)} "
              f"on every axis (not on {_bad_axes(c.min, c.max)})")


def _check_boxes(scene: Scene) -> None:
    c, d = scene.container, scene.spacing
    for i, (box, shape) in enumerate(zip(scene.fluid_boxes, scene.box_counts()), 1):
        label = _label("fluid_box", i)
        if _bad_axes(box.min, box.max):
            _fail(scene.path, f"{label} min = {_show(box.min)} must be below max = "
                  f"{_show(box.max)} on every axis (not on {_bad_axes(box.min, box.max)})")
        tol = bound_tolerance(c.min, c.max)
        outside = [k for k in range(3)
                   if box.min[k] < c.min[k] - tol or box.max[k] > c.max[k] + tol]
        if outside:
            _fail(scene.path, f"{label} (min {_show(box.min)}, max {_show(box.max)}) is not "
                  f"inside the container (min {_show(c.min)}, max {_show(c.max)}) along "
                  + ", ".join("xyz"[k] for k in outside))
        for k in range(3):
            if shape[k] == 0:
                _fail(scene.path, f"{label} is {box.max[k] - box.min[k]:.4g} m thick along "
                      f"{'xyz'[k]}, less than one particle spacing (2 * particle_radius = "
                      f"{d:.4g} m): it holds no particles")


def _overlap(a: FluidBox, b: FluidBox, tol: float = 0.0) -> bool:
    return all(a.min[k] < b.max[k] - tol and b.min[k] < a.max[k] - tol for k in range(3))


def _check_overlaps(scene: Scene) -> None:
    boxes = scene.fluid_boxes
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            if _overlap(boxes[i], boxes[j], bound_tolerance(scene.container.min,
                                                            scene.container.max)):
                _fail(scene.path, f"{_label('fluid_box', i + 1)} and {_label('fluid_box', j + 1)} "
                      "overlap: fluid boxes must not share volume")


def _check_fluid_meshes(scene: Scene) -> None:
    """Each fluid mesh lies inside the container, holds particles and shares
    none with a box or an earlier mesh (all meshes use one lattice)."""
    c, r, d = scene.container, scene.simulation.particle_radius, scene.spacing
    origin = np.asarray(c.min) + r
    taken: list[np.ndarray] = []
    for i, fluid in enumerate(scene.fluid_meshes, 1):
        label = _label("fluid_mesh", i)
        index, bounds = fill_lattice(scene, fluid, i)
        tolerance = bound_tolerance(c.min, c.max)
        outside = [k for k in range(3) if bounds[0][k] < c.min[k] - tolerance
                   or bounds[1][k] > c.max[k] + tolerance]
        if outside:
            _fail(scene.path, f"{label} mesh {_show(fluid.mesh)} (bounds min "
                  f"{_show([round(v, 6) for v in bounds[0]])}, max "
                  f"{_show([round(v, 6) for v in bounds[1]])}) is not inside the container "
                  f"(min {_show(c.min)}, max {_show(c.max)}) along "
                  + ", ".join("xyz"[k] for k in outside) + "; move or shrink it")
        if len(index) == 0:
            _fail(scene.path, f"{label} mesh {_show(fluid.mesh)} holds no particles: it is "
                  f"thinner than one particle spacing (2 * particle_radius = {d:.4g} m); "
                  "make it larger or lower particle_radius")
        points = origin + index * d
        for j, box in enumerate(scene.fluid_boxes, 1):
            if np.any(np.all((points > np.asarray(box.min)) & (points < np.asarray(box.max)),
                             axis=1)):
                _fail(scene.path, f"{_label('fluid_box', j)} and {label} overlap: fluid must "
                      "not share volume")
        for j, earlier in enumerate(taken, 1):
            if _shares_rows(earlier, index):
                _fail(scene.path, f"{_label('fluid_mesh', j)} and {label} overlap: fluid "
                      "must not share volume")
        taken.append(index)


def _shares_rows(a: np.ndarray, b: np.ndarray) -> bool:
    rows = np.dtype([("x", np.int64), ("y", np.int64), ("z", np.int64)])
    return bool(len(np.intersect1d(np.ascontiguousarray(a).view(rows),
                                   np.ascontiguousarray(b).view(rows))))


def _check_count(scene: Scene) -> None:
    n = scene.particle_count
    if n > MAX_PARTICLES:
        _fail(scene.path, f"the fluid boxes hold {n:,} particles, more than the {MAX_PARTICLES:,} "
              "Weir supports; increase [simulation] particle_radius")


SCENE_CHECKS: tuple[Callable[[Scene], None], ...] = (
    _check_has_fluid, _check_iterations, _check_steps_per_frame, _check_adaptive,
    _check_viscous_step,
    _check_output,
    _check_voxel_size,
    _check_container,
    _check_boxes, _check_overlaps, _check_fluid_meshes, _check_count, _check_emitters,
    _check_sinks)
