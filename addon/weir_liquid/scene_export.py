"""A Blender scene's Weir objects as a scene TOML plus mesh files.

Meshes are evaluated (modifiers applied), transformed to world space and
scaled to metres (the scene's unit scale); Blender is Z up like Weir.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import bpy
import numpy as np

from .presets import single, toml_text

#: Where in the cache folder the add-on writes the scene and its meshes.
INPUT_DIR = "input"
SCENE_FILE = "scene.toml"


class ExportError(Exception):
    """The Blender scene cannot become a Weir scene; the message says what to fix."""


def cache_dir(domain: bpy.types.Object) -> Path:
    """The domain's cache folder, absolute."""
    settings = domain.weir
    if not settings.cache_dir.strip():
        raise ExportError(f"domain {domain.name!r} has no cache folder: set Cache in the "
                          "Weir Liquid panel")
    if settings.cache_dir.startswith("//") and not bpy.data.filepath:
        raise ExportError(f"domain {domain.name!r}: the cache folder {settings.cache_dir!r} is "
                          "relative to the .blend file, which is not saved yet: save the file "
                          "or choose an absolute cache folder")
    return Path(bpy.path.abspath(settings.cache_dir)).resolve()


def objects_with_role(scene: bpy.types.Scene, role: str) -> list[bpy.types.Object]:
    """The scene's objects of a role, in name order."""
    return sorted((o for o in scene.objects if o.weir.role == role), key=lambda o: o.name)


def world_triangles(obj: bpy.types.Object, depsgraph, unit: float) -> tuple[np.ndarray, np.ndarray]:
    """The evaluated mesh of ``obj`` in world space, metres: (n, 3) float64, (m, 3) int64."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.calc_loop_triangles()
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        tri = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tri)
    finally:
        evaluated.to_mesh_clear()
    matrix = np.array(obj.matrix_world, dtype=np.float64)
    points = co.reshape(-1, 3).astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    return points * unit, tri.reshape(-1, 3).astype(np.int64)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write an OBJ file (positions and 1-based triangles) atomically."""
    temporary = path.with_name(f".{path.name}.tmp")
    with open(temporary, "w", encoding="ascii") as f:
        np.savetxt(f, vertices, fmt="v %.9g %.9g %.9g")
        np.savetxt(f, faces + 1, fmt="f %d %d %d")
    os.replace(temporary, path)


def obstacle_motion(scene: bpy.types.Scene, obj: bpy.types.Object, first: int, last: int,
                    unit: float) -> tuple[list[np.ndarray], list[np.ndarray] | None, np.ndarray]:
    """The evaluated world transform of ``obj`` at each frame first..last
    (object animation, parenting, constraints), and, if its shape changes
    too (armature, shape keys, modifiers, a changing scale), its world
    vertices at each frame (metres), else None; and its triangles.

    Raises
    ------
    ExportError
        Its vertex count changes (a modifier that remeshes it)."""
    current = scene.frame_current
    matrices, shapes = [], []
    try:
        for frame in range(first, last + 1):
            scene.frame_set(frame)
            matrices.append(np.array(obj.matrix_world, dtype=np.float64))
            shapes.append(world_triangles(obj, bpy.context.evaluated_depsgraph_get(), unit))
    finally:
        scene.frame_set(current)
    for k, (v, f) in enumerate(shapes[1:], 1):
        if v.shape != shapes[0][0].shape or not np.array_equal(f, shapes[0][1]):
            raise ExportError(f"Obstacle object {obj.name!r} has {len(v)} vertices at frame "
                              f"{first + k} and {len(shapes[0][0])} at frame {first}: a "
                              "deforming obstacle must keep its vertices; apply or remove the "
                              "modifier that remeshes it")
    start = matrices[0]
    rigid = [(m @ np.linalg.inv(start))[:3, :3] for m in matrices]
    # its shape in its own frame, and whether its transform only moves and turns
    local = [(v / unit - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
             for (v, _), m in zip(shapes, matrices)]
    if all(np.allclose(t @ t.T, np.eye(3), atol=1e-5) for t in rigid) and all(
            np.allclose(x, local[0], rtol=0.0, atol=1e-7) for x in local):
        return matrices, None, shapes[0][1]
    return matrices, [v for v, _ in shapes], shapes[0][1]


def obstacle_keyframes(matrices: list[np.ndarray], fps: float, unit: float) -> list[dict]:
    """The rigid motion of world transforms ``matrices`` (one per frame,
    the first at t = 0, where the mesh is written) as ``[[obstacle.keyframe]]``
    tables, one per frame at k / fps; none if it does not move."""
    import mathutils

    start = matrices[0]
    if all(np.allclose(m, start, rtol=0.0, atol=1e-9) for m in matrices):
        return []
    keys = [{"time": 0.0, "translation": [0.0, 0.0, 0.0], "rotation": [0.0, 0.0, 0.0]}]
    for k, m in enumerate(matrices[1:], 1):
        move = m @ np.linalg.inv(start)
        turn = move[:3, :3]
        euler = mathutils.Matrix(turn.tolist()).to_euler("XYZ")
        keys.append({"time": single(k / fps),
                     "translation": [single(v * unit) for v in move[:3, 3]],
                     "rotation": [single(np.degrees(a)) for a in euler]})
    return keys


def domain_bounds(domain: bpy.types.Object, unit: float) -> tuple[list[float], list[float]]:
    """World-space bounds of the domain's bounding box in metres."""
    matrix = np.array(domain.matrix_world, dtype=np.float64)
    corners = np.array([list(c) for c in domain.bound_box], dtype=np.float64)
    world = (corners @ matrix[:3, :3].T + matrix[:3, 3]) * unit
    return world.min(axis=0).round(9).tolist(), world.max(axis=0).round(9).tolist()


def _emitter_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The in-plane axes u, w Weir gives an emitter of ``normal`` (weir.flow.emitter_frame)."""
    u = np.cross([0.0, 0.0, 1.0], normal)
    if np.linalg.norm(u) < 1e-6:
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def flat_emitter(vertices: np.ndarray, faces: np.ndarray) -> dict | None:
    """A flat mesh (world metres) as an ``[[emitter]]``'s shape: a rectangle
    if it is one whose sides lie along the emitter's axes, else a disc of its
    area about its centroid, facing along its faces' normal; None if the mesh
    is not flat (a closed one fills its inside instead)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    total = float(area.sum())
    normal = cross.sum(axis=0)
    size = float(np.ptp(vertices, axis=0).max())
    if total <= 0.0 or np.linalg.norm(normal) < 1e-9 * size * size:
        return None
    normal /= np.linalg.norm(normal)
    centre = ((a + b + c) / 3.0 * area[:, None]).sum(axis=0) / total
    if np.abs((vertices - centre) @ normal).max() > 1e-5 * max(size, 1e-9):
        return None
    u, w = _emitter_axes(normal)
    corners = np.unique(vertices.round(9), axis=0)
    pu, pw = (corners - centre) @ u, (corners - centre) @ w
    tol = 1e-6 * size
    if len(corners) == 4 and all(len(np.unique((p / tol).round())) == 2 for p in (pu, pw)):
        shape = {"shape": "rectangle", "size": [single(np.ptp(pu)), single(np.ptp(pw))]}
    else:
        shape = {"shape": "disc", "radius": single(np.sqrt(total / np.pi))}
    return {**shape, "center": [single(v) for v in centre],
            "normal": [single(v) for v in normal]}


def _runs(on: list[bool], fps: float) -> list[dict]:
    """The ``start``/``stop`` (s) of each run of frames an inflow is on in:
    frame k of ``on`` (k = 0 at t = 0) covers k / fps to (k + 1) / fps."""
    runs, k = [], 0
    while k < len(on):
        if not on[k]:
            k += 1
            continue
        end = k
        while end < len(on) and on[end]:
            end += 1
        run = {"start": single(k / fps)} if k else {}
        if end < len(on):
            run["stop"] = single(end / fps)
        runs.append(run)
        k = end
    return runs


def inflow_tables(scene: bpy.types.Scene, obj: bpy.types.Object, first: int, last: int,
                  unit: float, fps: float, folder: Path) -> list[dict]:
    """An Inflow object as ``[[emitter]]`` tables, one per run of frames its
    Emitting switch is on in: a flat mesh emits along its normal at its
    speed (and may move, not turn), a closed one keeps its inside full at
    its velocity (and may not move)."""
    current = scene.frame_current
    shapes, on = [], []
    try:
        for frame in range(first, last + 1):
            scene.frame_set(frame)
            on.append(bool(obj.weir.inflow_on))
            shapes.append(world_triangles(obj, bpy.context.evaluated_depsgraph_get(), unit))
    finally:
        scene.frame_set(current)
    vertices, faces = shapes[0]
    if not len(faces):
        raise ExportError(f"Inflow object {obj.name!r} has no faces")
    moves = any(v.shape != vertices.shape or not np.allclose(v, vertices, rtol=0.0, atol=1e-7)
                for v, _ in shapes[1:])
    flat = flat_emitter(vertices, faces)
    if flat is None:
        if moves:
            raise ExportError(f"Inflow object {obj.name!r} is a closed mesh that moves: a "
                              "closed inflow must stay in place; use a flat one (a plane or a "
                              "circle) to move it")
        name = f"inflow_{_safe(obj.name)}.obj"
        write_obj(folder / name, vertices, faces)
        table = {"mesh": name,
                 "velocity": [single(v * unit) for v in obj.weir.initial_velocity]}
    else:
        table = {**flat, "speed": single(obj.weir.inflow_speed * unit)}
        if moves:
            later = [flat_emitter(v, f) for v, f in shapes]
            if any(e is None or not np.allclose(e["normal"], flat["normal"], atol=1e-3)
                   or e.get("radius") != flat.get("radius") or e.get("size") != flat.get("size")
                   for e in later):
                raise ExportError(f"Inflow object {obj.name!r} turns or changes shape: a flat "
                                  "inflow may move but keeps its orientation and size")
            table["keyframe"] = [{"time": single(k / fps), "center": e["center"]}
                                 for k, e in enumerate(later)]
            del table["center"]
    return [{**table, **run} for run in _runs(on, fps)]


def outflow_table(scene: bpy.types.Scene, obj: bpy.types.Object, frame: int, unit: float,
                  folder: Path) -> dict:
    """An Outflow object as a ``[[sink]]`` mesh, as it is at ``frame``."""
    current = scene.frame_current
    try:
        scene.frame_set(frame)
        vertices, faces = world_triangles(obj, bpy.context.evaluated_depsgraph_get(), unit)
    finally:
        scene.frame_set(current)
    if not len(faces):
        raise ExportError(f"Outflow object {obj.name!r} has no faces")
    name = f"outflow_{_safe(obj.name)}.obj"
    write_obj(folder / name, vertices, faces)
    return {"mesh": name}


def _role(obj: bpy.types.Object) -> str:
    """How messages name an object's role: "Fluid", "Rigid Body"."""
    return obj.weir.role.replace("_", " ").title()


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def scene_tables(scene: bpy.types.Scene, domain: bpy.types.Object) -> dict:
    """The Weir scene of the domain's settings (without mesh files) as TOML tables."""
    s = domain.weir
    if s.frame_end < s.frame_start:
        raise ExportError(f"domain {domain.name!r}: frame range {s.frame_start}-{s.frame_end} "
                          "is empty; set End at or after Start")
    unit = scene.unit_settings.scale_length
    lo, hi = domain_bounds(domain, unit)
    fps = scene.render.fps / scene.render.fps_base
    return {
        "simulation": {"particle_radius": single(s.particle_radius * unit),
                       "time_step": single(s.time_step), "fps": float(fps),
                       "frames": s.frame_end - s.frame_start + 1, "threads": int(s.threads),
                       "method": s.method, "surface_tension": single(s.surface_tension),
                       "gravity": [single(g * unit) for g in scene.gravity],
                       "adaptive": bool(s.adaptive_steps)},
        "fluid": {"rest_density": single(s.rest_density),
                  "kinematic_viscosity": single(s.kinematic_viscosity)},
        "container": {"min": lo, "max": hi},
        "output": {"particles": bool(s.write_particles), "vdb": bool(s.write_vdb),
                   "mesh": bool(s.write_mesh)},
    }


def export_scene(scene: bpy.types.Scene, domain: bpy.types.Object) -> Path:
    """Write ``CACHE/input/scene.toml`` and the meshes it names; returns the TOML path.

    Raises
    ------
    ExportError
        No Fluid or Inflow object, a Weir object that is not a mesh, an
        Inflow that turns or a closed one that moves, or an empty frame range.
    """
    fluids = objects_with_role(scene, "FLUID")
    obstacles = objects_with_role(scene, "OBSTACLE")
    bodies = objects_with_role(scene, "RIGID_BODY")
    inflows = objects_with_role(scene, "INFLOW")
    outflows = objects_with_role(scene, "OUTFLOW")
    if not fluids and not inflows:
        raise ExportError("no Fluid or Inflow object: mark a closed mesh as Fluid, or a mesh "
                          "as Inflow, in the Weir Liquid panel (Physics tab)")
    for obj in fluids + obstacles + bodies + inflows + outflows:
        if obj.type != "MESH":
            raise ExportError(f"{_role(obj)} object {obj.name!r} is a "
                              f"{obj.type.lower()}, not a mesh: convert it to a mesh")
    tables = scene_tables(scene, domain)
    folder = cache_dir(domain) / INPUT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    unit = scene.unit_settings.scale_length
    s = domain.weir
    fps = tables["simulation"]["fps"]
    # The cache's frame 1 (t = 1 / fps) shows at frame_start, so the bake
    # starts (t = 0) at the frame before it: every mesh as it is then.
    zero = s.frame_start - 1
    motion, sequences = {}, {}
    for obj in obstacles:
        matrices, shapes, faces = obstacle_motion(scene, obj, zero, s.frame_end, unit)
        if shapes is None:
            motion[obj.name] = obstacle_keyframes(matrices, fps, unit)
            continue
        # deforming: a mesh file per frame from t = 0 (weir.deform)
        digits = max(4, len(str(len(shapes) - 1)))
        stem = f"obstacle_{_safe(obj.name)}_"
        for old in folder.glob(f"{stem}*.obj"):  # an earlier export's, maybe longer
            if re.fullmatch(re.escape(stem) + r"\d+\.obj", old.name):
                old.unlink()
        for k, vertices in enumerate(shapes):
            write_obj(folder / f"{stem}{k:0{digits}d}.obj", vertices, faces)
        sequences[obj.name] = stem + "#" * digits + ".obj"
    entries = {"fluid_mesh": [], "obstacle": [], "rigid_body": []}
    current = scene.frame_current
    scene.frame_set(zero)
    try:
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for obj in bodies:  # playback places them from here (playback.place_bodies)
            obj["weir_rest_matrix"] = [v for row in obj.matrix_world for v in row]
        for kind, objects in (("fluid_mesh", fluids), ("obstacle", obstacles),
                              ("rigid_body", bodies)):
            for obj in objects:
                if obj.name in sequences:
                    entries[kind].append({"mesh_sequence": sequences[obj.name]})
                    continue
                name = f"{kind}_{_safe(obj.name)}.obj"
                vertices, faces = world_triangles(obj, depsgraph, unit)
                if not len(faces):
                    raise ExportError(f"{_role(obj)} object {obj.name!r} has no "
                                      "faces")
                write_obj(folder / name, vertices, faces)
                entry = {"mesh": name}
                if kind != "obstacle":
                    entry["velocity"] = [single(v * unit) for v in obj.weir.initial_velocity]
                if kind == "rigid_body":
                    entry.update(name=obj.name, density=single(obj.weir.density),
                                 friction=single(obj.weir.friction),
                                 restitution=single(obj.weir.restitution))
                elif kind == "obstacle" and motion[obj.name]:
                    entry["keyframe"] = motion[obj.name]
                entries[kind].append(entry)
    finally:
        scene.frame_set(current)
    emitters = [t for obj in inflows
                for t in inflow_tables(scene, obj, zero, s.frame_end, unit, fps, folder)]
    if emitters:
        tables["emitter"] = emitters
    if outflows:
        tables["sink"] = [outflow_table(scene, obj, zero, unit, folder) for obj in outflows]
    if entries["fluid_mesh"]:
        tables["fluid_mesh"] = entries["fluid_mesh"]
    for kind in ("obstacle", "rigid_body"):
        if entries[kind]:
            tables[kind] = entries[kind]
    path = folder / SCENE_FILE
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(f"# Written by the Weir Liquid add-on from {domain.name!r}\n\n"
                         + toml_text(tables), encoding="utf-8")
    os.replace(temporary, path)
    return path
