"""Binary little-endian PLY: the frame writer and a reader for our own files.

A frame holds one ``vertex`` element with float32 properties
``x y z vx vy vz density pressure`` and an int32 ``id``. The writer builds a
numpy structured array column by column from the solver's structure-of-arrays
data and writes header and body in one write, atomically.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np

from .atomic import write_atomic
from .errors import WeirError

#: One vertex of a frame file.
PARTICLE_DTYPE = np.dtype([
    ("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
    ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4"),
    ("density", "<f4"), ("pressure", "<f4"), ("id", "<i4"),
])

_PLY_NAME = {"f4": "float", "f8": "double", "i1": "char", "u1": "uchar",
             "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint"}
_NUMPY_TYPE = {**{v: "<" + k for k, v in _PLY_NAME.items()},
               "int8": "<i1", "uint8": "<u1", "int16": "<i2", "uint16": "<u2",
               "int32": "<i4", "uint32": "<u4", "float32": "<f4", "float64": "<f8"}
_END = b"end_header\n"


class PlyError(WeirError):
    """A PLY file this module cannot read."""


def particle_vertices(pos: np.ndarray, vel: np.ndarray, density: np.ndarray,
                      pressure: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Pack solver arrays into a (n,) structured array of ``PARTICLE_DTYPE``.

    Parameters
    ----------
    pos, vel : (3, n) arrays
        Positions (m) and velocities (m/s), rows x, y, z.
    density, pressure : (n,) arrays
        kg/m^3 and Pa.
    ids : (n,) int array
    """
    n = ids.shape[0]
    for name, a, shape in (("pos", pos, (3, n)), ("vel", vel, (3, n)),
                           ("density", density, (n,)), ("pressure", pressure, (n,))):
        if a.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    v = np.empty(n, PARTICLE_DTYPE)
    for k, axis in enumerate("xyz"):
        v[axis] = pos[k]
        v["v" + axis] = vel[k]
    v["density"] = density
    v["pressure"] = pressure
    v["id"] = ids
    return v


def ply_header(vertices: np.ndarray, comments: Iterable[str] = ()) -> bytes:
    """The header of a binary little-endian PLY holding ``vertices``."""
    lines = ["ply", "format binary_little_endian 1.0"]
    lines += [f"comment {c}" for c in comments]
    lines.append(f"element vertex {vertices.shape[0]}")
    for name in vertices.dtype.names:
        t = vertices.dtype.fields[name][0]
        key = f"{t.kind}{t.itemsize}"
        if key not in _PLY_NAME or t.str.startswith(">"):
            raise ValueError(f"property {name}: no little-endian PLY type for {t}")
        lines.append(f"property {_PLY_NAME[key]} {name}")
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def write_ply(path: str | os.PathLike, vertices: np.ndarray,
              comments: Iterable[str] = ()) -> None:
    """Write a (n,) structured array as a binary little-endian PLY, atomically.

    The file appears complete under its name or not at all (see ``write_atomic``).
    """
    write_atomic(path, ply_header(vertices, comments) + vertices.tobytes())


def read_ply(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read the vertex element of a binary little-endian PLY with scalar properties.

    Returns
    -------
    dict
        Property name -> (n,) array, in file order.
    """
    data = Path(path).read_bytes()
    end = data.find(_END)
    if not data.startswith(b"ply\n") or end < 0:
        raise PlyError(f"{path}: not a PLY file")
    n, dtype = _parse_header(data[:end].decode("ascii").splitlines()[1:], path)
    body = data[end + len(_END):]
    if len(body) != n * dtype.itemsize:
        raise PlyError(f"{path}: expected {n * dtype.itemsize} bytes of vertex data, "
                       f"found {len(body)}")
    vertices = np.frombuffer(body, dtype, count=n)
    return {name: vertices[name].copy() for name in dtype.names}


def _parse_header(lines: list[str], path) -> tuple[int, np.dtype]:
    n, fields = None, []
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and words[1:] != ["binary_little_endian", "1.0"]:
            raise PlyError(f"{path}: only binary_little_endian 1.0 is supported")
        if words[0] == "element":
            if n is not None or words[1] != "vertex":
                raise PlyError(f"{path}: only a single vertex element is supported")
            n = int(words[2])
        if words[0] == "property":
            if len(words) != 3 or words[1] not in _NUMPY_TYPE:
                raise PlyError(f"{path}: unsupported property '{line}'")
            fields.append((words[2], _NUMPY_TYPE[words[1]]))
    if n is None:
        raise PlyError(f"{path}: no vertex element")
    return n, np.dtype(fields)
