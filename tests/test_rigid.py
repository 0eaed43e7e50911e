"""Rigid bodies pushed by the liquid (issue 17, part 2): Archimedes, a
resume that replays Bullet, and the scene's checks."""
import json

import numpy as np
import pytest

from weir.bake import bake
from weir.scene import load_scene
from weir.schema import SceneError

pytest.importorskip("pybullet")

R = 0.01
TANK = """
[simulation]
particle_radius = 0.01
time_step = 0.001
fps = 25
frames = {frames}
threads = 1
[container]
min = [0.0, 0.0, 0.0]
max = [0.5, 0.5, 0.4]
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [0.5, 0.5, 0.2]
[[rigid_body]]                 # wide and low: upright is stable when it floats
shape = "box"
scale = [0.2, 0.2, 0.1]
translation = [0.25, 0.25, {z}]
density = {density}
"""
AREA, TANK_AREA, HEIGHT = 0.2 * 0.2, 0.5 * 0.5, 0.1


def bodies(out, frame):
    return json.loads((out / "bodies" / f"frame_{frame:04d}.json").read_text())["bodies"]


def run(tmp_path, density, z, frames=50, **keys):
    path = tmp_path / "scene.toml"
    path.write_text(TANK.format(frames=frames, z=z, density=density))
    out = tmp_path / "out"
    result = bake(load_scene(path, {"simulation": keys} if keys else None), out, progress=False)
    assert result.status == "complete"
    return out, result


def level(out, frame, bottom):
    """The free surface where the water's volume puts it (it is
    incompressible to the solver's threshold), with the box's submerged
    part: N d^3 + A_box (h - bottom) = A_tank h."""
    from weir.ply import read_ply

    n = len(read_ply(out / f"frame_{frame:04d}.ply")["x"])
    return (n * (2 * R) ** 3 - AREA * bottom) / (TANK_AREA - AREA)


@pytest.mark.slow
def test_a_light_box_floats_at_its_draft(tmp_path):
    """Density 500: half its height under water, upright, the fluid's force
    its weight. Measured (released with 0.025 m under water): a draft of
    0.0551 m at 1 s, 0.0531 at 1.5 s, 0.0499 at 2 s as its heave dies down
    (0.013 m/s left), a tilt of 1.3 degrees, the fluid's force 19.49 N for
    its 19.62 N weight."""
    out, _ = run(tmp_path, 500.0, 0.225)
    body = bodies(out, 50)[0]
    bottom = body["position"][2] - HEIGHT / 2
    draft = level(out, 50, bottom) - bottom
    assert draft == pytest.approx(0.05, rel=0.05)
    w, x, y, z = body["quaternion"]
    assert 2 * np.degrees(np.arccos(min(1.0, abs(w)))) < 5.0
    assert np.linalg.norm(body["velocity"]) < 0.02
    assert body["force"][2] == pytest.approx(9.81 * 500.0 * AREA * HEIGHT, rel=0.05)  # its weight


@pytest.mark.slow
def test_a_heavy_box_sinks_and_stays_on_the_floor(tmp_path):
    """Measured: its bottom 1 mm over the floor at 2 s, at 2e-5 m/s."""
    out, _ = run(tmp_path, 2000.0, 0.12)
    body = bodies(out, 50)[0]
    assert body["position"][2] - HEIGHT / 2 < 2 * R
    assert np.linalg.norm(body["velocity"]) < 0.02


@pytest.mark.slow
def test_a_box_as_dense_as_water_stays_where_it_is_put(tmp_path):
    """Measured: 6.7 mm lower after the first frame (the fluid settling round
    it), 13 mm from where it was put at 2 s, 0.13 of its height."""
    out, _ = run(tmp_path, 1000.0, 0.1)
    start, end = bodies(out, 1)[0]["position"], bodies(out, 50)[0]["position"]
    assert np.linalg.norm(np.subtract(end, [0.25, 0.25, 0.1])) < 0.2 * HEIGHT
    assert np.linalg.norm(np.subtract(start, [0.25, 0.25, 0.1])) < 0.01


def test_a_resumed_bake_replays_the_bodies_and_writes_the_same_bytes(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(TANK.format(frames=4, z=0.23, density=500.0))
    whole, part = tmp_path / "whole", tmp_path / "part"
    bake(load_scene(path), whole, progress=False)
    bake(load_scene(path), part, frames=2, progress=False, threads=2)
    assert bake(load_scene(path), part, progress=False, resume=True).status == "complete"
    names = [f"frame_{f:04d}.ply" for f in range(1, 5)] + [
        f"bodies/frame_{f:04d}.json" for f in range(1, 5)]
    differ = [n for n in names if (whole / n).read_bytes() != (part / n).read_bytes()]
    assert not differ
    body = bodies(whole, 4)[0]
    assert body["name"] == "rigid_body_1" and set(body) == {
        "name", "position", "quaternion", "velocity", "angular_velocity", "force"}


PUSHED = """
[simulation]
particle_radius = 0.01
time_step = 0.001
fps = 25
frames = 15
threads = 1
[container]
min = [0.0, 0.0, 0.0]
max = [0.6, 0.3, 0.3]
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [0.6, 0.3, 0.04]
[[obstacle]]                 # a paddle along the floor at 0.5 m/s
shape = "box"
scale = [0.04, 0.3, 0.2]
[[obstacle.keyframe]]
time = 0.0
translation = [0.04, 0.15, 0.12]
[[obstacle.keyframe]]
time = 1.0
translation = [0.54, 0.15, 0.12]
[[rigid_body]]               # a heavy box on the floor in its way
shape = "box"
scale = [0.08, 0.08, 0.08]
translation = [0.2, 0.15, 0.04]
density = 2000.0
"""


def test_an_animated_obstacle_pushes_a_rigid_body(tmp_path):
    """The paddle is a kinematic body in Bullet's world. Measured: the box
    waits until the paddle reaches it at 0.2 s, then goes at 0.48-0.51 m/s
    with 2 mm between them; resumed, it writes the same bytes."""
    path = tmp_path / "scene.toml"
    path.write_text(PUSHED)
    whole, part = tmp_path / "whole", tmp_path / "part"
    bake(load_scene(path), whole, progress=False)
    for frame in (1, 3):
        assert bodies(whole, frame)[0]["position"][0] == pytest.approx(0.2, abs=1e-3)
    for frame in range(6, 16):
        body = bodies(whole, frame)[0]
        face = 0.06 + 0.5 * frame / 25  # the paddle's front
        assert 0.0 <= body["position"][0] - 0.04 - face < 2 * R
        assert body["velocity"][0] == pytest.approx(0.5, abs=0.05)
        assert abs(body["position"][2] - 0.04) < 0.005  # on the floor
    bake(load_scene(path), part, frames=8, progress=False)
    assert bake(load_scene(path), part, progress=False, resume=True).status == "complete"
    names = [f"frame_{f:04d}.ply" for f in range(9, 16)] + [
        f"bodies/frame_{f:04d}.json" for f in range(9, 16)]
    assert [n for n in names if (whole / n).read_bytes() != (part / n).read_bytes()] == []


@pytest.mark.parametrize("keys,message", [
    ("density = 500.0\nmass = 2.0", "needs one of density (kg/m^3) and mass (kg), got both"),
    ("", "needs one of density (kg/m^3) and mass (kg), got neither"),
    ("density = 500.0\n[[rigid_body.keyframe]]\ntime = 0.0\n[[rigid_body.keyframe]]\ntime = 1.0",
     "has keyframes: a rigid body moves as the liquid"),
])
def test_a_rigid_body_needs_a_mass_and_no_keyframes(tmp_path, keys, message):
    path = tmp_path / "scene.toml"
    path.write_text(TANK.format(frames=1, z=0.23, density=0.0).replace("density = 0.0", keys))
    with pytest.raises(SceneError) as e:
        load_scene(path)
    assert "[[rigid_body]] #1" in str(e.value) and message in str(e.value)


def test_an_open_mesh_cannot_be_a_rigid_body(tmp_path):
    import trimesh

    from weir.errors import WeirError

    cup = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    cup.update_faces(cup.face_normals[:, 2] < 0.5)  # no lid
    cup.export(tmp_path / "cup.obj")
    path = tmp_path / "scene.toml"
    path.write_text(TANK.format(frames=1, z=0.3, density=500.0)
                    .replace('shape = "box"', 'mesh = "cup.obj"'))
    with pytest.raises(WeirError, match=r"\[\[rigid_body\]\] #1 \(mesh .*cup.obj'\) is not a "
                                        "closed mesh, so it has no volume to weigh"):
        bake(load_scene(path), tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / "frame_0001.ply").exists()
