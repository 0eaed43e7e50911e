"""Deforming obstacles (issue 17, part 3): a mesh per frame, boundary
particles attached to its triangles, the water they push, and the
sequence's checks."""
import json

import numpy as np
import pytest
import trimesh

from weir import assemble
from weir.bake import bake
from weir.inside import Inside
from weir.ply import read_ply
from weir.scene import load_scene
from weir.schema import SceneError
from weir.solids import SolidError

TANK = """
[simulation]
particle_radius = {r}
time_step = 0.001
fps = 25
frames = {frames}
threads = 1
[container]
min = [0.0, 0.0, 0.0]
max = {top}
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = {water}
"""


def write_boxes(folder, name, frames, size, centre):
    """OBJ files NAME_0000.obj ...: a box of size(k) at centre(k) per frame k."""
    (folder / "meshes").mkdir(exist_ok=True)
    for k in range(frames):
        box = trimesh.creation.box(size(k))
        box.apply_translation(centre(k))
        box.export(folder / "meshes" / f"{name}_{k:04d}.obj")


def growing(tmp_path, spacing=0.01, method="nie"):
    """A box standing in a tank that grows from 0.1 to 0.2 m along x over
    0.4 s (its right face at 0.25 m/s), 15 frames."""
    write_boxes(tmp_path, "wall", 11, lambda k: [0.1 + 0.01 * k, 0.2, 0.3],
                lambda k: [0.2 + (0.1 + 0.01 * k) / 2, 0.25, 0.15])
    path = tmp_path / "scene.toml"
    path.write_text(TANK.format(r=0.01, frames=15, top=[0.8, 0.5, 0.4], water=[0.8, 0.5, 0.15])
                    + f'[[obstacle]]\nmesh_sequence = "meshes/wall_####.obj"\n'
                    + (f"spacing = {spacing}\n" if spacing else ""))
    return load_scene(path, {"simulation": {"method": method}})


def test_the_boundary_follows_the_surface_with_its_velocity(tmp_path):
    """Sampled on the first file, the particles stay r inside the box as it
    grows, their normals its faces', the area each stands for stretched as
    its face, and they move at the velocity of the surface where they are."""
    setup = assemble.start(growing(tmp_path))
    (d, _), = setup.solids.deforming
    p0, n0, a0 = d.particles(0.0)

    def depth(p, t):
        lo, hi = np.array([0.2, 0.15, 0.0]), np.array([0.3 + 0.25 * t, 0.35, 0.3])
        return np.minimum(p - lo, hi - p).min(axis=1)

    assert np.median(depth(p0, 0.0)) == pytest.approx(0.01)
    for t in (0.2, 0.4):
        p, n, a = d.particles(t)
        w = 0.1 + 0.25 * t
        assert np.allclose(depth(p, t), depth(p0, 0.0), atol=1e-9)
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0) and np.allclose(n, n0, atol=1e-9)
        side = np.abs(n0[:, 1]) > 0.5  # the faces at y = 0.15 and 0.35 stretch along x
        assert np.allclose(a[side], a0[side] * w / 0.1, rtol=1e-9)
        assert np.allclose(a[~side & (np.abs(n0[:, 0]) > 0.5)], a0[~side & (np.abs(n0[:, 0]) > 0.5)])
    # the right face moves at 0.25 m/s, the left one not, the sides in proportion
    p1, p2 = d.particles(0.2)[0], d.particles(0.201)[0]
    v = (p2 - p1) / 0.001
    fraction = np.where(np.abs(n0[:, 0]) > 0.5, n0[:, 0] > 0, (p0[:, 0] - 0.2) / 0.1)
    assert np.allclose(v[:, 0], 0.25 * fraction, atol=1e-6)
    assert np.allclose(v[:, 1:], 0.0, atol=1e-9)


def test_a_sequence_that_moves_rigidly_bakes_as_its_keyframes(tmp_path):
    """The same paddle moved by its files and by keyframes (linear in both):
    the water matches to 5e-5 m after 4 frames (float rounding). Before the
    keep-out took a deforming surface's velocity it was 9 cm off."""
    write_boxes(tmp_path, "paddle", 6, lambda k: [0.05, 0.3, 0.3],
                lambda k: [0.2 + 0.04 * k, 0.15, 0.2])
    tank = TANK.format(r=0.0125, frames=4, top=[1.0, 0.3, 0.5], water=[1.0, 0.3, 0.15])
    (tmp_path / "seq.toml").write_text(tank + '[[obstacle]]\nmesh_sequence = "meshes/paddle_####.obj"\n')
    (tmp_path / "keys.toml").write_text(tank + """[[obstacle]]
mesh = "meshes/paddle_0000.obj"
[[obstacle.keyframe]]
time = 0.0
[[obstacle.keyframe]]
time = 0.2
translation = [0.2, 0.0, 0.0]
""")
    frames = []
    for name in ("seq", "keys"):
        bake(load_scene(tmp_path / f"{name}.toml"), tmp_path / name, progress=False)
        d = read_ply(tmp_path / name / "frame_0004.ply")
        order = np.argsort(d["id"])
        frames.append(np.stack([d[k][order] for k in "xyz"], axis=1))
    assert np.abs(frames[0] - frames[1]).max() < 1e-3


def free_level(out, frame, width):
    """The water's volume by its surface: the mean column top (+ r) over
    the tank's floor outside the box (its width along x at that frame),
    times that area."""
    d = read_ply(out / f"frame_{frame:04d}.ply")
    x = np.stack([d["x"], d["y"], d["z"]], axis=1)
    cell = np.floor(x[:, :2] / 0.02).astype(int)
    key = cell[:, 0] * 1000 + cell[:, 1]
    order = np.argsort(key)
    starts = np.r_[0, np.flatnonzero(np.diff(key[order])) + 1]
    tops, k = np.maximum.reduceat(x[order, 2], starts), key[order][starts]
    cx, cy = (k // 1000 + 0.5) * 0.02, (k % 1000 + 0.5) * 0.02
    free = ~((cx > 0.2) & (cx < 0.2 + width) & (np.abs(cy - 0.25) < 0.1))
    return tops[free].mean(), (tops[free].mean() + 0.01) * (0.8 * 0.5 - width * 0.2)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_a_growing_solid_pushes_the_water_up_and_none_enters_it(tmp_path, method):
    """The box doubles its width in the water: the level rises as the volume
    it takes says, against the same tank with the box as it starts. Measured
    at 0.6 s: the water's volume within 1.0 % (nie) and 0.5 % (ihmsen) of
    the static tank's, its level 6.0 mm (6.8 mm) higher for 7.5 mm expected
    (the waves still running); nothing inside it in any frame."""
    out = tmp_path / "out"
    bake(growing(tmp_path, method=method), out, progress=False)
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert [f["stats"]["leaks"] for f in frames] == [0] * 15
    static = tmp_path / "static"
    text = (tmp_path / "scene.toml").read_text().replace(
        'mesh_sequence = "meshes/wall_####.obj"', 'mesh = "meshes/wall_0000.obj"')
    (tmp_path / "static.toml").write_text(text)
    bake(load_scene(tmp_path / "static.toml", {"simulation": {"method": method}}), static,
         progress=False)
    (top, volume), (top0, volume0) = free_level(out, 15, 0.2), free_level(static, 15, 0.1)
    assert volume == pytest.approx(volume0, rel=0.025)
    expected = (top0 + 0.01) * (0.38 / 0.36 - 1.0)
    assert 0.7 * expected < top - top0 < 1.2 * expected


def test_a_deforming_solid_is_tested_in_its_shape_for_leaks():
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    grown = box.vertices * [2.0, 1.0, 1.0]
    inside = Inside([box], shape=[lambda t: box.vertices + t * (grown - box.vertices)])
    point = np.array([[0.08, 0.0, 0.0]])
    assert not inside.contains(point, 0.0)[0] and inside.contains(point, 1.0)[0]


def test_a_resumed_bake_of_a_deforming_solid_writes_the_same_bytes(tmp_path):
    scene = growing(tmp_path).with_overrides({"simulation": {"frames": 4}})
    whole, part = tmp_path / "whole", tmp_path / "part"
    bake(scene, whole, progress=False)
    bake(scene, part, frames=2, progress=False, threads=2)
    assert bake(scene, part, progress=False, resume=True).status == "complete"
    names = [f"frame_{f:04d}.ply" for f in range(1, 5)]
    assert [n for n in names if (whole / n).read_bytes() != (part / n).read_bytes()] == []


def test_a_stretch_that_would_open_the_sampling_is_refused(tmp_path):
    with pytest.raises(SolidError) as e:
        assemble.start(growing(tmp_path, spacing=None))  # 0.015 m apart, stretched 2-fold
    assert "wall_0010.obj stretches its surface 2-fold" in str(e.value)
    assert "set spacing = 0.01 or less" in str(e.value)


@pytest.mark.parametrize("change,message", [
    ("missing", "frame 3 is missing"),
    ("vertices", "wall_0002.obj: 26 vertices where wall_0000.obj has 8"),
    ("single", "a sequence needs two frames or more"),
    ("no run", "put one run of # in the file name"),
    ("keyframes", "has both a mesh_sequence and keyframes"),
    ("mesh", "has both mesh = "),
    ("rigid", "a rigid body keeps its shape"),
])
def test_bad_sequences_are_named(tmp_path, change, message):
    write_boxes(tmp_path, "wall", 5, lambda k: [0.1, 0.1, 0.1], lambda k: [0.3, 0.25, 0.1])
    meshes = tmp_path / "meshes"
    table, keys = "obstacle", 'mesh_sequence = "meshes/wall_####.obj"\n'
    if change == "missing":
        (meshes / "wall_0003.obj").unlink()
    elif change == "vertices":  # remeshed
        trimesh.creation.box([0.1, 0.1, 0.1]).subdivide().export(meshes / "wall_0002.obj")
    elif change == "single":
        for k in range(1, 5):
            (meshes / f"wall_{k:04d}.obj").unlink()
    elif change == "no run":
        keys = 'mesh_sequence = "meshes/wall_0000.obj"\n'
    elif change == "keyframes":
        keys += "[[obstacle.keyframe]]\ntime = 0.0\n[[obstacle.keyframe]]\ntime = 1.0\n"
    elif change == "mesh":
        keys += 'mesh = "meshes/wall_0000.obj"\n'
    elif change == "rigid":
        table, keys = "rigid_body", keys + "density = 500.0\n"
    path = tmp_path / "scene.toml"
    path.write_text(TANK.format(r=0.01, frames=2, top=[0.6, 0.5, 0.4], water=[0.6, 0.5, 0.05])
                    + f"[[{table}]]\n" + keys)
    with pytest.raises((SceneError, SolidError)) as e:
        assemble.start(load_scene(path))
    assert f"[[{table}]] #1" in str(e.value) and message in str(e.value)
