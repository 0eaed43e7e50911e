"""Show a domain's cached frame: particles, surface mesh and VDB volume.

Per domain D the cache objects are ``D.particles`` (a mesh of points with
``velocity``, ``density``, ``pressure`` and ``id`` attributes, rebuilt each
frame, as emitters and sinks change the count; rendered as spheres of
the particle radius by a Mesh to Points modifier), ``D.surface`` (the baked
surface mesh) and ``D.volume`` (a Volume object reading the frame's .vdb).
Rigid Body objects are moved to where the frame's ``bodies/`` file has them.
Blender frame ``frame_start + k - 1`` shows cache frame k. Bulk data goes
through ``foreach_set``.
"""
from __future__ import annotations

import json
from pathlib import Path

import bpy
import mathutils
import numpy as np
from bpy.app.handlers import persistent

from .cache import CacheError, frame_files, read_manifest, read_obj, read_ply
from .scene_export import ExportError, cache_dir

POINTS_GROUP = "Weir Points"
MATERIAL = "Weir Liquid"
SUFFIXES = {"particles": ".particles", "mesh": ".surface", "vdb": ".volume"}


def cache_frame(scene: bpy.types.Scene, domain: bpy.types.Object) -> int:
    """The cache frame (1-based) shown at the scene's current frame."""
    return scene.frame_current - domain.weir.frame_start + 1


def _material() -> bpy.types.Material:
    material = bpy.data.materials.get(MATERIAL)
    if material is None:
        material = bpy.data.materials.new(MATERIAL)
        material.diffuse_color = (0.1, 0.35, 0.9, 1.0)
        if material.node_tree is None:  # Blender before 5.0
            material.use_nodes = True
        bsdf = material.node_tree.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = (0.1, 0.35, 0.9, 1.0)
            bsdf.inputs["Roughness"].default_value = 0.2
    return material


def _points_group() -> bpy.types.NodeTree:
    group = bpy.data.node_groups.get(POINTS_GROUP)
    if group is not None:
        return group
    group = bpy.data.node_groups.new(POINTS_GROUP, "GeometryNodeTree")
    group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    radius = group.interface.new_socket("Radius", in_out="INPUT", socket_type="NodeSocketFloat")
    radius.default_value = 0.025
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = group.nodes, group.links
    given, result = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    to_points = nodes.new("GeometryNodeMeshToPoints")
    set_material = nodes.new("GeometryNodeSetMaterial")
    set_material.inputs["Material"].default_value = _material()
    links.new(given.outputs["Geometry"], to_points.inputs["Mesh"])
    links.new(given.outputs["Radius"], to_points.inputs["Radius"])
    links.new(to_points.outputs["Points"], set_material.inputs["Geometry"])
    links.new(set_material.outputs["Geometry"], result.inputs["Geometry"])
    return group


def _cache_object(domain: bpy.types.Object, kind: str, data) -> bpy.types.Object:
    name = domain.name + SUFFIXES[kind]
    obj = bpy.data.objects.get(name)
    if obj is None:
        obj = bpy.data.objects.new(name, data)
        for collection in domain.users_collection:
            collection.objects.link(obj)
    return obj


def _mesh_object(domain: bpy.types.Object, kind: str) -> bpy.types.Object:
    name = domain.name + SUFFIXES[kind]
    obj = bpy.data.objects.get(name)
    if obj is None:
        obj = _cache_object(domain, kind, bpy.data.meshes.new(name))
        if kind == "particles":
            modifier = obj.modifiers.new("Weir Points", "NODES")
            modifier.node_group = _points_group()
        else:
            obj.data.materials.append(_material())
    return obj


def _set_attribute(mesh: bpy.types.Mesh, name: str, kind: str, values: np.ndarray) -> None:
    attribute = mesh.attributes.get(name) or mesh.attributes.new(name, kind, "POINT")
    field = "vector" if kind == "FLOAT_VECTOR" else "value"
    dtype = np.int32 if kind == "INT" else np.float32
    attribute.data.foreach_set(field, np.ascontiguousarray(values, dtype=dtype).ravel())


def _per_unit(scene: bpy.types.Scene) -> float:
    """Blender units per metre: the cache is in metres."""
    return 1.0 / scene.unit_settings.scale_length


def show_particles(domain: bpy.types.Object, path: Path, scale: float = 1.0) -> bpy.types.Object:
    """Load a particle frame into ``D.particles``; ``scale`` is Blender units per metre."""
    vertices, _ = read_ply(path)
    obj = _mesh_object(domain, "particles")
    mesh = obj.data
    mesh.clear_geometry()
    positions = np.column_stack([vertices["x"], vertices["y"], vertices["z"]]) * scale
    mesh.vertices.add(len(positions))
    mesh.vertices.foreach_set("co", positions.astype(np.float32).ravel())
    if "vx" in vertices:
        velocity = np.column_stack([vertices["vx"], vertices["vy"], vertices["vz"]]) * scale
        _set_attribute(mesh, "velocity", "FLOAT_VECTOR", velocity)
    for name in ("density", "pressure"):
        if name in vertices:
            _set_attribute(mesh, name, "FLOAT", vertices[name])
    if "id" in vertices:  # for life: emitters add ids, sinks take them away
        _set_attribute(mesh, "id", "INT", vertices["id"])
    mesh.update()
    modifier = obj.modifiers.get("Weir Points")
    if modifier is not None:
        socket = next(i.identifier for i in modifier.node_group.interface.items_tree
                      if getattr(i, "name", "") == "Radius" and i.in_out == "INPUT")
        modifier[socket] = float(domain.weir.particle_radius)
    obj.hide_viewport = obj.hide_render = False
    return obj


def show_surface(domain: bpy.types.Object, path: Path, scale: float = 1.0) -> bpy.types.Object:
    """Load a surface mesh frame (PLY or OBJ) into ``D.surface``; ``scale`` as above."""
    if path.suffix == ".obj":
        positions, faces = read_obj(path)
        vertices = {}
    else:
        vertices, faces = read_ply(path)
        positions = np.column_stack([vertices["x"], vertices["y"], vertices["z"]])
        faces = faces if faces is not None else np.zeros((0, 3), np.int32)
    obj = _mesh_object(domain, "mesh")
    mesh = obj.data
    mesh.clear_geometry()
    mesh.vertices.add(len(positions))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(positions * scale, np.float32).ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    if "vx" in vertices:
        velocity = np.column_stack([vertices["vx"], vertices["vy"], vertices["vz"]]) * scale
        _set_attribute(mesh, "velocity", "FLOAT_VECTOR", velocity)
    mesh.update()
    obj.hide_viewport = obj.hide_render = False
    return obj


def show_volume(domain: bpy.types.Object, path: Path, scale: float = 1.0) -> bpy.types.Object:
    """Point ``D.volume`` at a frame's .vdb file, scaled to Blender units."""
    name = domain.name + SUFFIXES["vdb"]
    obj = bpy.data.objects.get(name)
    if obj is None:
        obj = _cache_object(domain, "vdb", bpy.data.volumes.new(name))
    volume = obj.data
    if bpy.path.abspath(volume.filepath) != str(path):
        volume.filepath = str(path)
    obj.scale = (scale, scale, scale)
    obj.hide_viewport = obj.hide_render = False
    return obj


def _hide(domain: bpy.types.Object, kinds) -> None:
    for kind in kinds:
        obj = bpy.data.objects.get(domain.name + SUFFIXES[kind])
        if obj is not None:
            obj.hide_viewport = obj.hide_render = True


def load_frame(scene: bpy.types.Scene, domain: bpy.types.Object) -> dict[str, bpy.types.Object]:
    """Show the domain's cache at the scene's current frame; kinds without a
    file for that frame (or frames outside the bake) are hidden.

    Returns the cache objects shown, by kind ("particles", "mesh", "vdb").
    """
    try:
        folder = cache_dir(domain)
        manifest = read_manifest(folder)
    except (ExportError, CacheError):  # no usable cache folder: nothing to show
        _hide(domain, SUFFIXES)
        return {}
    files = frame_files(manifest, cache_frame(scene, domain)) if manifest else {}
    shown: dict[str, bpy.types.Object] = {}
    loaders = {"particles": show_particles, "mesh": show_surface, "vdb": show_volume}
    for kind, loader in loaders.items():
        path = folder / files[kind] if kind in files else None
        if path is not None and path.is_file():
            try:
                shown[kind] = loader(domain, path, _per_unit(scene))
            except CacheError as e:
                domain.weir.bake_message = str(e)
    _hide(domain, [k for k in SUFFIXES if k not in shown])
    place_bodies(scene, folder, manifest, files)
    return shown


def place_bodies(scene: bpy.types.Scene, folder: Path, manifest: dict | None,
                 files: dict[str, str]) -> None:
    """Each Rigid Body object where the cache's frame has it: its pose when
    the scene was exported, moved by the body's turn R and its centre of
    mass c from c0 (x -> R (x - c0) + c, in metres); at that pose again
    outside the baked frames."""
    rest_of = {b["name"]: b["centre_of_mass"] for b in (manifest or {}).get("rigid_bodies", [])}
    moves = {}
    if "bodies" in files and (folder / files["bodies"]).is_file():
        try:
            moves = {b["name"]: b for b in json.loads((folder / files["bodies"]).read_text())
                     ["bodies"]}
        except (OSError, ValueError, KeyError):
            moves = {}
    unit = scene.unit_settings.scale_length
    for obj in (o for o in scene.objects if o.weir.role == "RIGID_BODY"):
        if "weir_rest_matrix" not in obj or obj.name not in rest_of:
            continue
        start = np.array(obj["weir_rest_matrix"], dtype=np.float64).reshape(4, 4)
        move = np.eye(4)
        if obj.name in moves:
            w, x, y, z = moves[obj.name]["quaternion"]
            turn = np.array(mathutils.Quaternion((w, x, y, z)).to_matrix())
            c0, c = np.asarray(rest_of[obj.name]), np.asarray(moves[obj.name]["position"])
            move[:3, :3], move[:3, 3] = turn, (c - turn @ c0) / unit
        obj.matrix_world = mathutils.Matrix((move @ start).tolist())


@persistent
def on_frame_change(scene: bpy.types.Scene, depsgraph=None) -> None:
    """``frame_change_post`` handler: every domain shows its cached frame."""
    for domain in [o for o in scene.objects if o.weir.role == "DOMAIN"]:
        load_frame(scene, domain)


def register() -> None:
    """Install the frame-change handler."""
    if on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(on_frame_change)


def unregister() -> None:
    """Remove the frame-change handler."""
    while on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(on_frame_change)
