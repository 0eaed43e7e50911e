"""Obstacle and fluid meshes: loaded from a file or a built-in shape, placed,
checked and cleaned.

``load_mesh`` reads an obstacle's (or fluid mesh's) file with trimesh, or
builds its shape (``weir.shapes``), applies its placement
(``transform_matrix``: scale, then rotation, then translation) and returns a
clean mesh, or a ``MeshError`` naming the file and what is wrong with it.
``pseudo_normals`` and ``surface_points`` serve the solids' keep-out and
samples (``weir.solids``, ``weir.deform``).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .errors import WeirError

if TYPE_CHECKING:
    import trimesh

#: Faces with area <= this times the squared bounding-box diagonal are degenerate.
DEGENERATE_AREA = 1e-12


class MeshError(WeirError):
    """A mesh that cannot be used as an obstacle; the message names the file."""



def load_mesh(obstacle: Any, scene_dir: str | os.PathLike) -> "trimesh.Trimesh":
    """The obstacle's surface in world coordinates (m).

    Parameters
    ----------
    obstacle : weir.scene.Obstacle or alike
        Uses ``mesh`` (a file path, relative to ``scene_dir`` unless absolute)
        or ``shape`` and ``text`` (a built-in shape), and ``scale``,
        ``rotation`` (degrees, R = Rz Ry Rx) and ``translation`` (m), applied
        in that order.
    scene_dir : path
        Folder of the scene file.

    Returns
    -------
    trimesh.Trimesh
        Duplicate vertices merged, zero-area faces dropped; neither
        watertightness nor manifoldness is required. A watertight mesh whose
        faces all point inwards is turned outwards. ``metadata["name"]`` holds
        the file path or shape name, for messages.

    Raises
    ------
    MeshError
        The file is missing or unreadable, or the mesh is empty, degenerate or
        has non-finite vertices.
    """
    label = mesh_label(obstacle, scene_dir)
    if getattr(obstacle, "shape", None):
        raw = _make_shape(obstacle, label)
    else:
        raw = _read_mesh(mesh_path(obstacle, scene_dir), label)
    vertices, faces = _check_arrays(raw, label)
    vertices = _transform(vertices, obstacle)
    if _flips(obstacle):
        faces = faces[:, ::-1]
    if not np.isfinite(vertices).all():
        raise MeshError(f"{label}: the transform makes vertex coordinates non-finite")
    mesh = _clean(vertices, faces, label)
    mesh.metadata["name"] = label
    return mesh


def placed_vertices(obstacle: Any, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The vertices (placed as ``load_mesh`` places them, m) and faces of
    the mesh file ``path`` as the file lists them, nothing merged or
    dropped: the frames of a deforming obstacle (``weir.deform``)."""
    label = f"mesh file {path}"
    vertices, faces = _check_arrays(_read_mesh(path, label), label)
    vertices = _transform(vertices, obstacle)
    if not np.isfinite(vertices).all():
        raise MeshError(f"{label}: the transform makes vertex coordinates non-finite")
    return vertices, faces


def transform_matrix(scale: Sequence[float], rotation: Sequence[float],
                     translation: Sequence[float]) -> np.ndarray:
    """The 4x4 matrix T @ Rz @ Ry @ Rx @ S of an obstacle's transform.

    Parameters
    ----------
    scale : 3 floats
        Factors per axis.
    rotation : 3 floats
        Euler angles about X, Y, Z in degrees, applied in that order.
    translation : 3 floats
        Offset in m.
    """
    ax, ay, az = np.radians(np.asarray(rotation, dtype=np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    matrix = np.eye(4)
    matrix[:3, :3] = rz @ ry @ rx @ np.diag(np.asarray(scale, dtype=np.float64))
    matrix[:3, 3] = translation
    return matrix


def mesh_label(obstacle: Any, scene_dir: str | os.PathLike) -> str:
    """What messages call the obstacle's mesh: its file, or its shape."""
    if getattr(obstacle, "shape", None):
        return f"shape {obstacle.shape!r}"
    return f"mesh file {mesh_path(obstacle, scene_dir)}"


def mesh_path(obstacle: Any, scene_dir: str | os.PathLike) -> Path:
    """The obstacle's mesh file (relative paths are from ``scene_dir``)."""
    if not getattr(obstacle, "mesh", None):
        raise MeshError("obstacle has neither a mesh file nor a shape")
    path = Path(obstacle.mesh).expanduser()
    return path if path.is_absolute() else Path(scene_dir) / path


def _make_shape(obstacle: Any, label: str) -> "trimesh.Trimesh":
    try:
        from .shapes import make_shape
    except ImportError as e:
        raise MeshError(f"{label}: built-in shapes are not available ({e})") from e
    try:
        return make_shape(obstacle.shape, text=getattr(obstacle, "text", None))
    except WeirError:
        raise
    except Exception as e:
        raise MeshError(f"{label}: cannot be built ({type(e).__name__}: {e})") from e


#: Files that are often renamed or saved as a mesh by mistake, by their first bytes.
_NOT_MESHES = ((b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
               (b"GIF8", "a GIF image"), (b"%PDF", "a PDF document"),
               (b"PK\x03\x04", "a ZIP archive"), (b"BLENDER", "a Blender file (export the "
                                                             "object as OBJ, STL or PLY)"),
               (b"v/1\x01", "an OpenEXR image"))


def _check_mesh_file(path: Path, label: str) -> None:
    """Name what is wrong with a file that cannot be a mesh, before trimesh
    (which said "No module named 'chardet'" for a renamed PNG)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as e:
        raise MeshError(f"{label}: cannot be read ({e.strerror})") from e
    for magic, what in _NOT_MESHES:
        if head.startswith(magic):
            raise MeshError(f"{label}: is {what}, not a mesh")
    suffix = path.suffix.lower()
    if suffix == ".obj" and b"\0" in head:
        raise MeshError(f"{label}: holds binary data; an OBJ file is text")
    if suffix == ".stl" and not head.lstrip().startswith(b"solid") and size >= 84:
        count = int.from_bytes(head[80:84], "little")
        need = 84 + 50 * count
        if size != need:
            raise MeshError(f"{label}: a binary STL of {count:,} triangles has 84 + 50 x "
                            f"{count:,} = {need:,} bytes, this file {size:,}: it is "
                            + ("cut short" if size < need else "damaged") + " or not an STL file")


def _read_mesh(path: Path, label: str) -> "trimesh.Trimesh":
    import trimesh

    if not path.is_file():
        raise MeshError(f"{label}: not found" if not path.exists() else f"{label}: not a file")
    _check_mesh_file(path, label)
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # trimesh raises anything from ValueError to IndexError
        reason = str(e) or type(e).__name__
        raise MeshError(f"{label}: cannot be read as a mesh ({reason})") from e
    if isinstance(loaded, (list, tuple)):
        loaded = [g for g in loaded if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(loaded) if loaded else None
    if not isinstance(loaded, trimesh.Trimesh):
        kind = type(loaded).__name__ if loaded is not None else "nothing"
        raise MeshError(f"{label}: holds no triangle mesh (read {kind})")
    return loaded


def _check_arrays(mesh: "trimesh.Trimesh", label: str) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise MeshError(f"{label}: empty, no faces (is it a mesh file?)")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{label}: faces refer to missing vertices")
    if not np.isfinite(vertices).all():
        raise MeshError(f"{label}: has non-finite vertex coordinates (NaN or infinity)")
    return vertices, faces


def _transform(vertices: np.ndarray, obstacle: Any) -> np.ndarray:
    matrix = transform_matrix(getattr(obstacle, "scale", (1.0, 1.0, 1.0)),
                              getattr(obstacle, "rotation", (0.0, 0.0, 0.0)),
                              getattr(obstacle, "translation", (0.0, 0.0, 0.0)))
    return vertices @ matrix[:3, :3].T + matrix[:3, 3]


def _flips(obstacle: Any) -> bool:
    """A mirroring scale turns faces inside out; their order is reversed to compensate."""
    return bool(np.prod(getattr(obstacle, "scale", (1.0, 1.0, 1.0))) < 0)


def _clean(vertices: np.ndarray, faces: np.ndarray, label: str) -> "trimesh.Trimesh":
    """Merge duplicate vertices, drop zero-area faces; refuse a mesh without area."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True)
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices[np.unique(mesh.faces)], axis=0)))
    area = mesh.area_faces
    keep = area > DEGENERATE_AREA * diagonal ** 2
    if diagonal == 0.0 or not keep.any():
        raise MeshError(f"{label}: degenerate, its faces have no area "
                        f"(total {float(area.sum()):.3g} m^2)")
    if not keep.all():
        mesh.update_faces(keep)
        mesh.remove_unreferenced_vertices()
    if mesh.is_watertight and mesh.is_winding_consistent and mesh.volume < 0:
        mesh.invert()
    return mesh


def pseudo_normals(mesh: Any) -> np.ndarray:
    """(m, 7, 3) unit pseudo-normals of each face: its own, those of its
    corners a, b, c (angle-weighted face normals around them) and those of
    its edges ab, bc, ca (the sum of the faces' on them), which tell a point
    inside from one outside wherever its closest surface point lies
    (Baerentzen and Aanaes 2005); zero on an open border."""
    return pseudo_normals_of(np.asarray(mesh.vertices, dtype=np.float64),
                             np.asarray(mesh.faces), np.asarray(mesh.faces_unique_edges),
                             len(mesh.edges_unique))


def pseudo_normals_of(vertices: np.ndarray, faces: np.ndarray, face_edges: np.ndarray,
                      nedges: int) -> np.ndarray:
    """``pseudo_normals`` of the faces (m, 3) over ``vertices`` (nv, 3), with
    each face's edges ab, bc, ca as indices (m, 3) into ``nedges`` edges: a
    mesh whose vertices move and whose faces stay (``weir.deform``)."""
    from trimesh.triangles import angles

    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])

    def unit(v: np.ndarray) -> np.ndarray:
        length = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / np.where(length > 0, length, 1.0)

    fn = unit(fn)
    corner = np.zeros((len(vertices), 3))
    np.add.at(corner, faces.ravel(), (angles(tri)[:, :, None] * fn[:, None, :]).reshape(-1, 3))
    edge = np.zeros((nedges, 3))
    np.add.at(edge, face_edges.ravel(), np.repeat(fn, 3, axis=0))
    # An open border (an edge of one face) has no inside: beside a sheet's
    # rim a point below its plane has not gone through it. Zero there, so
    # that the keep-out (surface.c) holds only the gap, not a side.
    border = np.bincount(face_edges.ravel(), minlength=nedges)[face_edges] == 1  # (m, 3)
    rim = np.zeros(len(vertices), dtype=bool)
    for j in range(3):
        rim[faces[border[:, j], j]] = rim[faces[border[:, j], (j + 1) % 3]] = True
    corner[rim] = 0.0
    edge[face_edges[border]] = 0.0
    corners = unit(corner)[faces]                              # (m, 3, 3)
    edges = unit(edge)[face_edges]                             # (m, 3, 3): ab, bc, ca
    return np.concatenate([fn[:, None, :], corners, edges], axis=1)


def surface_points(mesh: Any, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` area-uniform points on a mesh (stratified by face), and their faces."""
    rng = np.random.default_rng(seed)
    area = mesh.area_faces
    per_face = np.floor(area / area.sum() * count + rng.random(len(area))).astype(np.int64)
    faces = np.repeat(np.arange(len(area)), per_face)
    root_u, v = np.sqrt(rng.random(len(faces))), rng.random(len(faces))
    weights = np.stack([1.0 - root_u, root_u * (1.0 - v), root_u * v], axis=1)
    return np.einsum("ij,ijk->ik", weights, mesh.triangles[faces]), faces
