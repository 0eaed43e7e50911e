"""OpenVDB and surface-mesh export (weir.vdb), read back by programs that are
not ours: vdb_print (Debian's libopenvdb-tools), trimesh and plyfile.

The test cloud is a sphere of particles: a cubic lattice of spacing 2r inside
radius R = 16 r (2,109 particles), all moving with one velocity.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from weir import vdb
from weir.errors import WeirError

if not vdb.available():
    pytest.skip("weir._weir_vdb is not built (install libopenvdb-dev libboost-dev, "
                "then `python build.py`)", allow_module_level=True)

R_PARTICLE = 0.01          # r [m]
R_SPHERE = 16 * R_PARTICLE  # lattice points within this radius [m]
VELOCITY = (0.5, -1.0, 2.0)
DX = vdb.default_voxel_size(R_PARTICLE)
FINE = R_PARTICLE / 2       # the finer voxel the accuracy tests also hold at


def lattice_sphere(r: float = R_PARTICLE, radius: float = R_SPHERE) -> np.ndarray:
    """(n, 3) float32 lattice points of spacing 2r within ``radius`` of the origin."""
    g = np.arange(-radius, radius + 1e-9, 2 * r)
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return np.ascontiguousarray(p[np.linalg.norm(p, axis=1) <= radius + 1e-9], np.float32)


@pytest.fixture(scope="module")
def cloud() -> dict:
    pos = lattice_sphere()
    n = len(pos)
    return {"positions": pos,
            "velocities": np.ascontiguousarray(np.tile(np.float32(VELOCITY), (n, 1))),
            "density": np.full(n, 1000.0, np.float32) + np.arange(n, dtype=np.float32) * 1e-3,
            "ids": np.arange(n, dtype=np.int32)[::-1].copy()}


@pytest.fixture(scope="module", params=[DX, FINE], ids=["voxel-default", "voxel-r/2"])
def dx(request) -> float:
    return request.param


@pytest.fixture(scope="module")
def files(cloud, dx, tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("vdb")
    out = {"vdb": d / "frame_0003.vdb", "ply": d / "frame_0003.ply", "obj": d / "frame_0003.obj"}
    vdb.write_vdb(out["vdb"], **cloud, radius=R_PARTICLE, voxel_size=dx,
                  metadata={"frame": 3, "fps": 50.0, "scene": "sphere"})
    for key in ("ply", "obj"):
        vdb.write_surface_mesh(out[key], cloud["positions"], cloud["velocities"],
                               R_PARTICLE, dx)
    return out


def vdb_print_sections(path: Path) -> tuple[str, dict[str, str]]:
    """vdb_print -l -m output: the file-level header, and the text per grid name."""
    exe = shutil.which("vdb_print")
    if exe is None:
        pytest.skip("vdb_print not installed (Debian: libopenvdb-tools)")
    text = subprocess.run([exe, "-l", "-m", str(path)], capture_output=True, text=True,
                          check=True, timeout=30).stdout
    head, *parts = re.split(r"^Name: ", text, flags=re.M)
    return head, {p.split("\n", 1)[0].strip(): p for p in parts}


def active_voxels(section: str) -> int:
    return int(re.search(r"Number of active voxels:\s+([\d,]+)", section).group(1)
               .replace(",", ""))


def test_vdb_print_lists_grids_types_and_metadata(files, cloud, dx):
    head, grids = vdb_print_sections(files["vdb"])
    assert set(grids) == {"surface", "vel", "density", "points"}
    assert "Type: Tree_float_5_4_3" in grids["surface"]
    assert "class: level set" in grids["surface"]
    assert "Type: Tree_vec3s_5_4_3" in grids["vel"]
    assert "Type: Tree_float_5_4_3" in grids["density"]
    assert "class: fog volume" in grids["density"]
    assert "Type: Tree_ptdataidx32_5_4_3" in grids["points"]
    for name in grids:
        assert f"voxel size: {dx:g}" in grids[name]
    n = len(cloud["positions"])
    # one particle per voxel: the spacing 2r is 2 or 4 voxels
    assert active_voxels(grids["points"]) == n
    # a band of 3 voxels each side of a sphere of radius about R + r
    shell = 4 * np.pi * ((R_SPHERE + R_PARTICLE) / dx) ** 2 * 6
    assert 0.6 * shell < active_voxels(grids["surface"]) < 1.4 * shell
    # the fog fills the inside: the particles' rest volume n (2r)^3
    inside = n * (2 * R_PARTICLE / dx) ** 3
    assert 0.85 * inside < active_voxels(grids["density"]) < 1.15 * inside
    # vel covers the surface's narrow band
    assert 0.8 < active_voxels(grids["vel"]) / active_voxels(grids["surface"]) < 1.25
    for line in ("creator: weir ", "frame: 3", "fps: 50", "units: meters", "up_axis: Z",
                 "scene: sphere"):
        assert line in head, (line, head)


def union_exit(pos: np.ndarray, r: float, dirs: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """Per ray from the origin, the last distance at which it leaves the
    union of the particles' balls of radius r."""
    from scipy.spatial import cKDTree
    pts = dirs[:, None, :] * ts[None, :, None]
    d, _ = cKDTree(pos).query(pts.reshape(-1, 3))
    inside = (d.reshape(len(dirs), len(ts)) <= r)
    last = len(ts) - 1 - np.argmax(inside[:, ::-1], axis=1)
    return ts[last]


def crossings(pos: np.ndarray, dirs: np.ndarray, ts: np.ndarray,
              dx: float) -> tuple[np.ndarray, np.ndarray]:
    """The level set along rays from the origin, and where each first turns positive."""
    pts = np.ascontiguousarray((dirs[:, None, :] * ts[None, :, None]).reshape(-1, 3), np.float32)
    phi = vdb.sample_surface(pos, R_PARTICLE, dx, pts).reshape(len(dirs), len(ts))
    return phi, ts[np.argmax(phi > 0, axis=1)]


def test_zero_crossing_within_two_voxels_of_particle_surface(cloud, dx):
    pos = cloud["positions"]
    ts = np.arange(0.0, R_SPHERE + 4 * R_PARTICLE, dx / 8)
    # Rays through the outermost particles (those whose ball is the last one
    # the ray leaves): there the particles' surface is at |p| + r. The level
    # set never cuts into such a ball, lies within a voxel of it at most
    # tips, and within 2r where the tip sits in a concave step of the
    # lattice, which the closing by balls of radius 2r fills by design (plus a
    # quarter voxel: measured 1.89 r at voxel r / 2, 2.14 r at voxel r).
    outer = pos[np.linalg.norm(pos, axis=1) > R_SPHERE - 3 * R_PARTICLE]
    dist = np.linalg.norm(outer, axis=1)
    dirs = outer / dist[:, None]
    tip = np.abs(union_exit(pos, R_PARTICLE, dirs, ts) - (dist + R_PARTICLE)) < dx / 4
    assert tip.sum() > 100
    _, level_set = crossings(pos, dirs[tip], ts, dx)
    error = (level_set - (dist[tip] + R_PARTICLE)) / dx
    assert error.min() >= -0.5, error.min()
    assert np.median(np.abs(error)) <= 0.5
    assert np.percentile(np.abs(error), 85) <= 2.0
    assert error.max() <= 2 * R_PARTICLE / dx + 0.25

    # Any direction: negative inside (closed: no tunnels or bubbles between the
    # lattice's touching balls), and one crossing, at most half a voxel
    # beyond R + r (the ball of radius R + r holds every particle's ball) and
    # at most 2.5 r inside it (measured: 2.2 r; a cubic lattice leaves up to
    # half a cell diagonal, sqrt(3) r, between the sphere of radius R and the
    # nearest lattice point inside, and the closing fills part of that).
    dirs = np.random.default_rng(1).normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    phi, level_set = crossings(pos, dirs, ts, dx)
    assert (phi[:, ts < R_SPHERE - 2 * R_PARTICLE] < 0).all()
    assert (np.count_nonzero(np.diff(np.sign(phi), axis=1), axis=1) == 1).all()
    assert level_set.min() >= R_SPHERE - 1.5 * R_PARTICLE
    assert level_set.max() <= R_SPHERE + R_PARTICLE + dx / 2


def test_surface_mesh_is_closed_and_holds_the_particles_volume(files, cloud, dx):
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.load(files["ply"])
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.body_count == 1
    # The particles stand for their rest volume: n cubes of side 2r, a ball
    # of radius (3 n / 4 pi)^(1/3) 2r. The ball of radius R + r through the
    # outermost particles' surfaces overestimates it: along most directions
    # the outermost lattice point lies inside R, so it is only an upper bound.
    n = len(cloud["positions"])
    rest = n * (2 * R_PARTICLE) ** 3
    assert mesh.volume == pytest.approx(rest, rel=0.05)
    assert mesh.volume < 4 / 3 * np.pi * (R_SPHERE + R_PARTICLE) ** 3
    radii = np.linalg.norm(mesh.vertices, axis=1)
    assert radii.max() <= R_SPHERE + R_PARTICLE + 0.5 * dx


def test_a_lone_particle_keeps_its_own_droplet(cloud, dx, tmp_path):
    """Spray: the closing leaves a lone particle its ball of radius r, a body
    of its own, which the voxels resolve well at r / 2 and barely at r."""
    trimesh = pytest.importorskip("trimesh")
    drop = np.array([R_SPHERE + 10 * R_PARTICLE, 0.0, 0.0], np.float32)
    pos = np.ascontiguousarray(np.vstack([cloud["positions"], drop]), np.float32)
    vdb.write_surface_mesh(tmp_path / "m.ply", pos, np.zeros_like(pos), R_PARTICLE, dx)
    bodies = trimesh.load(tmp_path / "m.ply").split(only_watertight=True)
    assert len(bodies) == 2
    droplet = min(bodies, key=lambda b: b.volume)
    assert np.linalg.norm(droplet.vertices - drop, axis=1).max() <= R_PARTICLE * 1.001
    ball = 4 / 3 * np.pi * R_PARTICLE ** 3
    # measured: 0.72 of the ball at voxel r / 2, 0.08 at voxel r (one voxel radius)
    assert droplet.volume >= (0.6 if dx <= FINE else 0.05) * ball


def test_ply_has_per_vertex_velocity_and_obj_the_same_mesh(files):
    plyfile = pytest.importorskip("plyfile")
    trimesh = pytest.importorskip("trimesh")
    ply = plyfile.PlyData.read(str(files["ply"]))
    assert ply.text is False and ply.byte_order == "<"
    vertex = ply["vertex"]
    assert [p.name for p in vertex.properties] == ["x", "y", "z", "vx", "vy", "vz"]
    assert all(p.val_dtype in ("f4", "float32", "float") for p in vertex.properties)
    v = np.stack([vertex["vx"], vertex["vy"], vertex["vz"]], axis=1)
    np.testing.assert_allclose(v, np.broadcast_to(VELOCITY, v.shape), rtol=1e-6, atol=1e-6)
    faces = np.stack(ply["face"]["vertex_indices"])
    assert faces.shape[1] == 3 and faces.min() == 0 and faces.max() == len(v) - 1
    obj = trimesh.load(files["obj"], process=False)
    assert len(obj.vertices) == len(v) and len(obj.faces) == len(faces)
    assert obj.is_watertight


def test_argument_checks(cloud, tmp_path):
    pos, vel = cloud["positions"], cloud["velocities"]
    with pytest.raises(WeirError, match="dtype"):
        vdb.write_surface_mesh(tmp_path / "m.ply", pos.astype(np.float64), vel, R_PARTICLE, DX)
    with pytest.raises(WeirError, match="shape"):
        vdb.write_surface_mesh(tmp_path / "m.ply", pos, vel[:-1], R_PARTICLE, DX)
    with pytest.raises(WeirError, match="contiguous"):
        vdb.write_surface_mesh(tmp_path / "m.ply", np.asfortranarray(pos), vel, R_PARTICLE, DX)
    with pytest.raises(WeirError, match="ids"):
        vdb.write_vdb(tmp_path / "f.vdb", pos, vel, cloud["density"],
                      cloud["ids"].astype(np.int64), R_PARTICLE, DX, {})
    with pytest.raises(WeirError, match=r"\.ply or \.obj"):
        vdb.write_surface_mesh(tmp_path / "m.stl", pos, vel, R_PARTICLE, DX)
    with pytest.raises(WeirError, match="too coarse"):
        vdb.write_surface_mesh(tmp_path / "m.ply", pos, vel, R_PARTICLE, 2 * R_PARTICLE)
    with pytest.raises(WeirError, match="too fine"):
        vdb.write_surface_mesh(tmp_path / "m.ply", pos, vel, R_PARTICLE, R_PARTICLE / 60)
    with pytest.raises(WeirError, match="metadata 'bad'"):
        vdb.write_vdb(tmp_path / "f.vdb", pos, vel, cloud["density"], cloud["ids"],
                      R_PARTICLE, DX, {"bad": [1, 2]})
    assert list(tmp_path.iterdir()) == []


def _no_temp_files(folder: Path) -> bool:
    return not any(p.name.endswith(".tmp") for p in folder.iterdir()) if folder.is_dir() else True


@pytest.mark.parametrize("writer", ["vdb", "ply", "obj"])
def test_missing_folder_is_an_error_naming_the_path(cloud, tmp_path, writer):
    path = tmp_path / "missing" / f"frame.{writer}"
    with pytest.raises(WeirError, match=re.escape(str(path))):
        _write(writer, path, cloud)
    assert list(tmp_path.iterdir()) == []


def _write(writer: str, path: Path, cloud: dict) -> None:
    if writer == "vdb":
        vdb.write_vdb(path, **cloud, radius=R_PARTICLE, voxel_size=DX, metadata={"frame": 0})
    else:
        vdb.write_surface_mesh(path, cloud["positions"], cloud["velocities"], R_PARTICLE, DX)


def test_read_only_folder_is_an_error_naming_the_path(cloud, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        if os.access(folder, os.W_OK):
            pytest.skip("running as root: a read-only mode does not stop writes")
        path = folder / "frame.vdb"
        with pytest.raises(WeirError, match=re.escape(str(path))):
            _write("vdb", path, cloud)
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o700)


@pytest.fixture
def tiny_fs(tmp_path) -> Path:
    """A 64 KiB tmpfs mounted for the test (needs root), for ENOSPC."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                       check=True, capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True, timeout=10)


@pytest.mark.parametrize("writer", ["vdb", "ply"])
def test_full_disk_is_an_error_naming_the_path(cloud, tiny_fs, writer):
    earlier = tiny_fs / "frame_0001.txt"
    earlier.write_bytes(b"earlier frame")
    path = tiny_fs / f"frame_0002.{writer}"
    with pytest.raises(WeirError, match=re.escape(str(path)) + ".*No space left"):
        _write(writer, path, cloud)
    assert sorted(p.name for p in tiny_fs.iterdir()) == ["frame_0001.txt"]
    assert earlier.read_bytes() == b"earlier frame"


def test_replaces_an_existing_file_whole(cloud, tmp_path):
    path = tmp_path / "frame.ply"
    path.write_bytes(b"old")
    _write("ply", path, cloud)
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    assert _no_temp_files(tmp_path)


def test_default_voxel_size():
    assert vdb.default_voxel_size(0.02) == pytest.approx(0.02)
    with pytest.raises(WeirError):
        vdb.default_voxel_size(0.0)


def test_write_frame_writes_both_from_one_surface(cloud, tmp_path):
    trimesh = pytest.importorskip("trimesh")
    vdb.write_frame(tmp_path / "f.vdb", tmp_path / "f.obj", **cloud, radius=R_PARTICLE,
                    voxel_size=DX, metadata={"frame": 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.obj", "f.vdb"]
    assert trimesh.load(tmp_path / "f.obj").is_watertight
    _, grids = vdb_print_sections(tmp_path / "f.vdb")
    assert set(grids) == {"surface", "vel", "density", "points"}


def test_without_the_extension_the_error_says_what_to_install(monkeypatch, cloud, tmp_path):
    monkeypatch.setattr(vdb, "lib", None)
    assert not vdb.available()
    with pytest.raises(WeirError, match="libopenvdb-dev"):
        vdb.write_surface_mesh(tmp_path / "m.ply", cloud["positions"], cloud["velocities"],
                               R_PARTICLE, DX)
