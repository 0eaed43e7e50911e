"""OpenVDB and surface-mesh caches of one frame; the only module that imports
``weir._weir_vdb`` (the C++ unit csrc/vdb/weir_vdb.cpp).

The surface is the level set of the particles' balls of radius r, closed
morphologically so that it has no tunnels between lattice neighbours: the
union of balls of radius 2r (the rest spacing), moved r inwards. It is
computed only in the OpenVDB leaves near the surface (csrc/vdb/surface.cpp);
see the C++ header comments for the method and the grids a .vdb file holds.

Arrays are (n, 3) rows x, y, z, float32, C-contiguous (unlike the core's
(3, n) layout). Every writer writes a hidden temporary file in the target's
folder, fsyncs it and renames it into place, so no half-written file is ever
visible; on failure the temporary file is removed and a ``WeirError`` names
the path.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .atomic import temp_name
from .core import check_array
from .errors import WeirError

try:
    from ._weir_vdb import ffi, lib
except ImportError:  # built only where the OpenVDB headers are installed
    ffi = lib = None

MESH_FORMATS = {".ply": 0, ".obj": 1}

#: Metadata every .vdb file gets unless ``metadata`` overrides it.
DEFAULT_METADATA = {"creator": f"weir {__version__}", "units": "meters", "up_axis": "Z"}


def available() -> bool:
    """Whether the OpenVDB export was built."""
    return lib is not None


def _lib():
    if lib is None:
        raise WeirError("OpenVDB export is not built: install libopenvdb-dev and libboost-dev "
                        "(Debian; .ci/setup does), then rebuild with `python build.py` or "
                        "`pip install -e .`")
    return lib


def default_voxel_size(radius: float) -> float:
    """Voxel size in m for particles of radius ``radius`` m: r.

    The particle spacing 2r spans 2 voxels. Measured on a lattice sphere of
    radius 16 r (tests/test_vdb.py): at r the surface cuts at most 0.23 r
    into the outermost particles' balls (median 0.12 r off) and the mesh
    holds the particles' rest volume within 2.6 %; at r / 2, 0.06 r (median
    0.02 r) and 3.4 %, for about four times the time and file size (96K
    particles of a dam break, .vdb and mesh together, bench/
    bench_export_share.py: 7 % of the simulation time per frame at r, 13 %
    in the worst frame; 28 % and 51 % at r / 2). A lone particle (spray) keeps a droplet of radius r,
    one voxel at r: it keeps 8 % of its volume there, 72 % at r / 2. Pass
    voxel_size = r / 2 for close-ups and spray. The C++ side
    refuses voxels above 4/3 r and below r / 8.
    """
    if not radius > 0:
        raise WeirError(f"particle radius must be positive, got {radius}")
    return radius


def _particles(positions, velocities, density, ids, radius: float, voxel_size: float, keep: list):
    n = positions.shape[0] if isinstance(positions, np.ndarray) and positions.ndim == 2 else -1
    check_array("positions", positions, np.float32, (-1, 3), writeable=False)
    check_array("velocities", velocities, np.float32, (n, 3), writeable=False)
    p = ffi.new("weir_vdb_particles *")
    p.n = n
    p.pos = ffi.cast("const float *", ffi.from_buffer(positions))
    p.vel = ffi.cast("const float *", ffi.from_buffer(velocities))
    keep += [positions, velocities]
    if density is not None:
        check_array("density", density, np.float32, (n,), writeable=False)
        p.density = ffi.cast("const float *", ffi.from_buffer(density))
        keep.append(density)
    if ids is not None:
        check_array("ids", ids, np.int32, (n,), writeable=False)
        p.id = ffi.cast("const int32_t *", ffi.from_buffer(ids))
        keep.append(ids)
    p.radius = float(radius)
    p.voxel_size = float(voxel_size)
    return p


def _metadata(metadata: dict[str, Any], keep: list):
    entries = {**DEFAULT_METADATA, **metadata}
    meta = ffi.new("weir_vdb_meta[]", max(len(entries), 1))
    for m, (key, value) in zip(meta, entries.items()):
        k = ffi.new("char[]", str(key).encode())
        keep.append(k)
        m.key = k
        if isinstance(value, (bool, np.bool_)):
            m.kind, m.integer = 3, int(value)
        elif isinstance(value, (int, np.integer)):
            m.kind, m.integer = 1, int(value)
        elif isinstance(value, (float, np.floating)):
            m.kind, m.real = 2, float(value)
        elif isinstance(value, str):
            t = ffi.new("char[]", value.encode())
            keep.append(t)
            m.kind, m.text = 0, t
        else:
            raise WeirError(f"metadata {key!r}: expected str, int, float or bool, "
                            f"got {type(value).__name__}")
    return meta, len(entries)


def _target_named(message: str, targets: list[Path]) -> str:
    """The target whose temporary file the C++ message names (else all)."""
    for path in targets:
        if str(temp_name(path)) in message:
            return str(path)
    return " and ".join(str(p) for p in targets)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_frame(vdb_path, mesh_path, positions, velocities, density, ids, radius: float,
                voxel_size: float, metadata: dict) -> None:
    """Write a frame's .vdb file and/or surface mesh, building the surface once.

    Either path may be None; arguments as in ``write_vdb`` and
    ``write_surface_mesh`` (density and ids may be None without a .vdb path).
    Writing both costs little more than either alone: the surface (the
    particles rasterised, closed and rebuilt) is most of the time.
    """
    lib_ = _lib()
    if vdb_path is None and mesh_path is None:
        raise WeirError("write_frame: nothing to write (no vdb_path, no mesh_path)")
    fmt = 0
    if mesh_path is not None:
        suffix = Path(mesh_path).suffix.lower()
        if suffix not in MESH_FORMATS:
            raise WeirError(f"{mesh_path}: mesh format must be .ply or .obj, "
                            f"not {suffix or 'none'!r}")
        fmt = MESH_FORMATS[suffix]
    keep: list = []
    if vdb_path is not None:
        if density is None or ids is None:
            raise WeirError("write_frame: a .vdb file needs density and ids")
    p = _particles(positions, velocities, density, ids, radius, voxel_size, keep)
    meta, n_meta = _metadata(dict(metadata or {}), keep)
    targets = [Path(x) for x in (vdb_path, mesh_path) if x is not None]
    temps = {path: temp_name(path) for path in targets}
    vdb_tmp = os.fsencode(temps[Path(vdb_path)]) if vdb_path is not None else ffi.NULL
    mesh_tmp = os.fsencode(temps[Path(mesh_path)]) if mesh_path is not None else ffi.NULL
    try:
        status = lib_.weir_vdb_write_frame(vdb_tmp, mesh_tmp, fmt, p, meta, n_meta)
        if status != 0:
            message = ffi.string(lib_.weir_vdb_last_error()).decode(errors="replace")
            raise WeirError(f"cannot write {_target_named(message, targets)}: {message}")
        for path, tmp in temps.items():
            try:
                _fsync(tmp)
                os.replace(tmp, path)
            except OSError as e:
                raise WeirError(f"cannot write {path}: {e.strerror or e}") from e
    finally:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)


def write_vdb(path, positions, velocities, density, ids, radius: float, voxel_size: float,
              metadata: dict) -> None:
    """Write one frame as a .vdb file with grids ``surface``, ``vel``, ``density``, ``points``.

    Parameters
    ----------
    path : str or PathLike
        The .vdb file; written to a temporary name beside it and renamed.
    positions, velocities : ndarray, (n, 3) float32, C-contiguous
        Particle positions [m] and velocities [m/s].
    density : ndarray, (n,) float32
        SPH density [kg/m^3].
    ids : ndarray, (n,) int32
        Particle ids.
    radius : float
        Particle radius r [m].
    voxel_size : float
        Voxel size [m] of every grid (see ``default_voxel_size``).
    metadata : dict
        File metadata (str, int, float or bool values), e.g. ``frame``, ``fps``;
        ``creator`` ("weir <version>"), ``units`` ("meters") and ``up_axis`` ("Z")
        are added unless given.
    """
    write_frame(path, None, positions, velocities, density, ids, radius, voxel_size, metadata)


def write_surface_mesh(path, positions, velocities, radius: float, voxel_size: float) -> None:
    """Write the particles' surface mesh (triangles, outward normals).

    The format follows the suffix: ``.ply`` is binary little-endian PLY with
    float x y z vx vy vz per vertex (velocity [m/s] sampled from the ``vel``
    grid) and ``list uchar int vertex_indices`` faces; ``.obj`` holds
    positions and 1-based faces only. Arrays as in ``write_vdb``. To write a
    frame's .vdb file too, ``write_frame`` builds the surface only once.
    """
    write_frame(None, path, positions, velocities, None, None, radius, voxel_size, {})


def sample_surface(positions, radius: float, voxel_size: float, points) -> np.ndarray:
    """The surface level set [m, negative inside] at ``points`` (m, 3) float32; for tests."""
    lib_ = _lib()
    keep: list = []
    velocities = np.zeros_like(positions) if isinstance(positions, np.ndarray) else positions
    p = _particles(positions, velocities, None, None, radius, voxel_size, keep)
    check_array("points", points, np.float32, (-1, 3), writeable=False)
    out = np.empty(points.shape[0], np.float32)
    status = lib_.weir_vdb_sample_surface(p, ffi.cast("const float *", ffi.from_buffer(points)),
                                          points.shape[0],
                                          ffi.cast("float *", ffi.from_buffer(out)))
    if status != 0:
        raise WeirError(ffi.string(lib_.weir_vdb_last_error()).decode(errors="replace"))
    return out
