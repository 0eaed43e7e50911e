"""``[[fluid_mesh]]``: closed meshes filled with particles at rest spacing."""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import SMALL_SCENE, SMALL_SCENE_PARTICLES, frame_names, read_manifest, run_command
from weir.fill import fill_indices
from weir import assemble
from weir.scene import SceneError, load_scene


def _box_file(folder: Path, lo, hi, name: str = "box.obj") -> Path:
    box = trimesh.creation.box(bounds=[lo, hi])
    path = folder / name
    box.export(path)
    return path


def _sphere_file(folder: Path, radius: float, name: str = "sphere.ply") -> Path:
    path = folder / name
    trimesh.creation.icosphere(subdivisions=4, radius=radius).export(path)
    return path


def _mesh_scene(mesh: Path, **keys) -> dict:
    scene = copy.deepcopy(SMALL_SCENE)
    del scene["fluid_box"]
    scene["fluid_mesh"] = [{"mesh": mesh.name, **keys}]
    return scene


def test_box_mesh_fills_like_the_same_fluid_box(tmp_path, write_scene):
    # The fluid box starts at the container's corner, so both use one lattice.
    _box_file(tmp_path, [0.0, 0.0, 0.0], [0.3, 0.3, 0.4])
    from_mesh = load_scene(write_scene(_mesh_scene(Path("box.obj")), "mesh.toml"))
    from_box = load_scene(write_scene(copy.deepcopy(SMALL_SCENE), "box.toml"))
    assert from_mesh.particle_count == SMALL_SCENE_PARTICLES
    p_mesh, _ = assemble.fluid_particles(from_mesh)
    p_box, _ = assemble.fluid_particles(from_box)
    order = lambda p: p[np.lexsort(p.T[::-1])]  # noqa: E731
    np.testing.assert_allclose(order(p_mesh), order(p_box), atol=1e-12)


def test_sphere_fill_matches_the_lattice_points_inside(tmp_path, write_scene):
    radius, centre = 0.12, np.array([0.3, 0.15, 0.25])
    _sphere_file(tmp_path, radius)
    scene = load_scene(write_scene(_mesh_scene(Path("sphere.ply"),
                                               translation=centre.tolist())))
    positions, _ = assemble.fluid_particles(scene)
    distance = np.linalg.norm(positions - centre, axis=1)
    assert distance.max() < radius
    # Every lattice point clearly inside the (inscribed) icosphere is filled.
    r, d = 0.025, 0.05
    grid = np.stack(np.meshgrid(*[np.arange(r, hi, d) for hi in (0.6, 0.3, 0.5)],
                                indexing="ij"), -1).reshape(-1, 3)
    clearly = np.linalg.norm(grid - centre, axis=1) < 0.99 * radius
    assert len(positions) >= clearly.sum() > 0
    # The count matches the volume to within the lattice's resolution.
    volume = 4 / 3 * np.pi * radius ** 3
    assert abs(len(positions) * d ** 3 - volume) / volume < 0.25


def test_fill_indices_equals_a_brute_force_inside_test(tmp_path):
    torus = trimesh.creation.torus(major_radius=0.3, minor_radius=0.1, major_sections=48,
                                   minor_sections=24)
    spacing = 0.02
    index = fill_indices(torus, (0.0, 0.0, 0.0), spacing)
    grid = np.stack(np.meshgrid(*[np.arange(-25, 26)] * 3, indexing="ij"), -1).reshape(-1, 3)
    points = grid * spacing
    # Exact for a torus: distance to the core circle below the minor radius,
    # away from the tessellation error band.
    core = np.hypot(np.hypot(points[:, 0], points[:, 1]) - 0.3, points[:, 2])
    filled = {tuple(i) for i in index}
    assert all(tuple(g) in filled for g in grid[core < 0.095])
    assert not any(tuple(g) in filled for g in grid[core > 0.101])
    assert len(index) == len(filled)


def test_velocity_rotation_and_scale_are_applied(tmp_path, write_scene):
    _box_file(tmp_path, [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5])
    # A unit cube scaled to 0.3 x 0.1 x 0.2 and turned 90 degrees about z is 0.1 x 0.3 x 0.2.
    scene = load_scene(write_scene(_mesh_scene(
        Path("box.obj"), scale=[0.3, 0.1, 0.2], rotation=[0.0, 0.0, 90.0],
        translation=[0.3, 0.15, 0.2], velocity=[1.0, -2.0, 0.5])))
    positions, velocities = assemble.fluid_particles(scene)
    extent = np.ptp(positions, axis=0) + 0.05
    np.testing.assert_allclose(extent, [0.1, 0.3, 0.2], atol=1e-9)
    assert len(positions) == 2 * 6 * 4
    np.testing.assert_array_equal(velocities, np.tile([1.0, -2.0, 0.5], (len(positions), 1)))


def test_boxes_and_meshes_combine(tmp_path, write_scene):
    _box_file(tmp_path, [0.4, 0.0, 0.0], [0.6, 0.2, 0.2])
    scene = copy.deepcopy(SMALL_SCENE)
    scene["fluid_mesh"] = [{"mesh": "box.obj"}]
    loaded = load_scene(write_scene(scene))
    assert loaded.particle_count == SMALL_SCENE_PARTICLES + 4 * 4 * 4
    positions, _ = assemble.fluid_particles(loaded)
    assert positions.shape == (SMALL_SCENE_PARTICLES + 64, 3)


@pytest.mark.parametrize("case, expected", [
    ("open", ["[[fluid_mesh]] #1", "not a closed mesh", "close it"]),
    ("outside", ["[[fluid_mesh]] #1", "is not inside the container", "along x", "move or shrink"]),
    ("tiny", ["[[fluid_mesh]] #1", "holds no particles", "lower particle_radius"]),
    ("huge", ["[[fluid_mesh]] #1", "lattice points", "increase [simulation] particle_radius"]),
    ("box overlap", ["[[fluid_box]] #1 and [[fluid_mesh]] #1 overlap"]),
    ("mesh overlap", ["[[fluid_mesh]] #1 and [[fluid_mesh]] #2 overlap"]),
    ("missing", ["[[fluid_mesh]] #1 mesh \"nothing.obj\": file not found"]),
    ("no mesh key", ["[[fluid_mesh]] #1 is missing the key 'mesh'"]),
    ("typo", ["[[fluid_mesh]] #1 unknown key 'velocty'", "did you mean 'velocity'?"]),
    ("no fluid", ["the scene has no fluid", "[[fluid_box]], [[fluid_mesh]] or [[emitter]]"]),
])
def test_bad_fluid_meshes_are_refused_with_the_reason(tmp_path, write_scene, case, expected):
    _box_file(tmp_path, [0.1, 0.1, 0.1], [0.25, 0.25, 0.25])
    scene = _mesh_scene(Path("box.obj"))
    if case == "open":
        box = trimesh.creation.box(bounds=[[0.1, 0.1, 0.1], [0.25, 0.25, 0.25]])
        box.update_faces(np.arange(len(box.faces)) > 1)
        box.export(tmp_path / "open.obj")
        scene["fluid_mesh"][0]["mesh"] = "open.obj"
    elif case == "outside":
        scene["fluid_mesh"][0]["translation"] = [0.5, 0.0, 0.0]
    elif case == "tiny":
        scene["fluid_mesh"][0]["scale"] = 0.1
    elif case == "huge":
        scene["simulation"]["particle_radius"] = 1e-4
    elif case == "box overlap":
        scene["fluid_box"] = [{"min": [0.0, 0.0, 0.0], "max": [0.2, 0.2, 0.2]}]
    elif case == "mesh overlap":
        scene["fluid_mesh"].append({"mesh": "box.obj", "translation": [0.05, 0.0, 0.0]})
    elif case == "missing":
        scene["fluid_mesh"][0]["mesh"] = "nothing.obj"
    elif case == "no mesh key":
        del scene["fluid_mesh"][0]["mesh"]
    elif case == "typo":
        scene["fluid_mesh"][0]["velocty"] = [0.0, 0.0, 0.0]
    elif case == "no fluid":
        del scene["fluid_mesh"]
    with pytest.raises(SceneError) as error:
        load_scene(write_scene(scene))
    for text in expected:
        assert text in str(error.value)


def test_cli_bakes_a_fluid_mesh_with_its_velocity(tmp_path, write_scene):
    _sphere_file(tmp_path, 0.1)
    scene = _mesh_scene(Path("sphere.ply"), translation=[0.3, 0.15, 0.2],
                        velocity=[0.5, 0.0, 0.0])
    scene["simulation"]["frames"] = 2
    path = write_scene(scene)
    count = load_scene(path).particle_count
    out = tmp_path / "bake"
    result = run_command("bake", path, "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    assert frame_names(out) == ["frame_0001.ply", "frame_0002.ply"]
    manifest = read_manifest(out)
    assert manifest["particles"] == count > 20
    assert manifest["parameters"]["fluid_mesh"][0]["velocity"] == [0.5, 0.0, 0.0]
    from plyfile import PlyData

    vertex = PlyData.read(str(out / "frame_0001.ply"))["vertex"]
    assert len(vertex) == count
    # After 0.04 s of free flight the cloud still moves along +x at about 0.5 m/s.
    assert 0.3 < float(np.mean(vertex["vx"])) < 0.6


def test_cli_refuses_a_bad_fluid_mesh_and_writes_nothing(tmp_path, write_scene):
    (tmp_path / "broken.obj").write_text("this is not a mesh\n")
    path = write_scene(_mesh_scene(Path("broken.obj")))
    out = tmp_path / "bake"
    result = run_command("bake", path, "--out", out)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "[[fluid_mesh]] #1" in lines[0], result.stderr
    assert not out.exists()
