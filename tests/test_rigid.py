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
    0.055 m at 1 s, 0.0499 at 2 s as its heave dies down (0.011 m/s left),
    a tilt of 2.2 degrees, the fluid's force 19.50 N for its 19.62 N
    weight."""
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
    it), 14 mm from where it was put at 2 s, 0.14 of its height."""
    out, _ = run(tmp_path, 1000.0, 0.1)
    start, end = bodies(out, 1)[0]["position"], bodies(out, 50)[0]["position"]
    assert np.linalg.norm(np.subtract(end, [0.25, 0.25, 0.1])) < 0.2 * HEIGHT
    assert np.linalg.norm(np.subtract(start, [0.25, 0.25, 0.1])) < 0.01


@pytest.mark.parametrize("adaptive", [True, False])
def test_a_resumed_bake_replays_the_bodies_and_writes_the_same_bytes(tmp_path, adaptive):
    path = tmp_path / "scene.toml"
    path.write_text(TANK.format(frames=4, z=0.23, density=500.0))
    scene = load_scene(path, {"simulation": {"adaptive": adaptive}})
    whole, part = tmp_path / "whole", tmp_path / "part"
    bake(scene, whole, progress=False)
    bake(scene, part, frames=2, progress=False, threads=2)
    assert bake(scene, part, progress=False, resume=True).status == "complete"
    names = [f"frame_{f:04d}.ply" for f in range(1, 5)] + [
        f"bodies/frame_{f:04d}.json" for f in range(1, 5)]
    differ = [n for n in names if (whole / n).read_bytes() != (part / n).read_bytes()]
    assert not differ
    body = bodies(whole, 4)[0]
    assert body["name"] == "rigid_body_1" and set(body) == {
        "name", "position", "quaternion", "velocity", "angular_velocity", "force", "impulse"}
    assert np.linalg.norm(body["impulse"]) > 0.0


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
    waits until the paddle reaches it at 0.2 s, then goes with it, 2.5 mm
    ahead, at 0.500 m/s from 0.28 to 0.6 s (0.45-0.50 at the frames, as the
    water it pushes kicks it); resumed, it writes the same bytes."""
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
        assert abs(body["position"][2] - 0.04) < 0.005  # on the floor
    went = bodies(whole, 15)[0]["position"][0] - bodies(whole, 7)[0]["position"][0]
    assert went / (8 / 25) == pytest.approx(0.5, rel=0.01)
    bake(load_scene(path), part, frames=8, progress=False)
    assert bake(load_scene(path), part, progress=False, resume=True).status == "complete"
    names = [f"frame_{f:04d}.ply" for f in range(9, 16)] + [
        f"bodies/frame_{f:04d}.json" for f in range(9, 16)]
    assert [n for n in names if (whole / n).read_bytes() != (part / n).read_bytes()] == []


SPHERE = """
[simulation]
particle_radius = 0.01
time_step = 0.001
gravity = {gravity}
fps = {fps}
frames = {frames}
threads = 2
[container]
min = [0.0, 0.0, 0.0]
max = [0.6, 0.6, {top}]
[[fluid_box]]
min = {water_min}
max = {water_max}
[[rigid_body]]
shape = "sphere"
scale = [0.08, 0.08, 0.08]
translation = [0.3, 0.3, {z}]
velocity = [0.0, 0.0, {speed}]
density = 2000.0
"""
FALL = (2 * 9.81 * 0.5) ** 0.5  # m/s after 0.5 m


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_a_sphere_dropped_half_a_metre_into_a_tank_sinks_without_leaks(tmp_path, method):
    """Measured: it enters at 3.14 m/s, is slowed to 2.3 m/s (2.1 with the
    baseline) in 0.04 s, rests on the floor from 0.44 s; nothing inside it
    in any frame."""
    path = tmp_path / "scene.toml"
    path.write_text(SPHERE.format(gravity="[0.0, 0.0, -9.81]", fps=25, frames=15, top=0.8,
                                  water_min=[0.0, 0.0, 0.0], water_max=[0.6, 0.6, 0.2],
                                  z=0.74, speed=0.0))  # its bottom 0.5 m over the water
    out = tmp_path / "out"
    bake(load_scene(path, {"simulation": {"method": method}}), out, progress=False)
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert [f["stats"]["leaks"] for f in frames] == [0] * 15
    fastest = min(bodies(out, f)[0]["velocity"][2] for f in range(1, 16))
    assert fastest == pytest.approx(-FALL, rel=0.02)  # it reached the water falling freely
    body = bodies(out, 15)[0]
    assert body["position"][2] < 0.04 + R and abs(body["velocity"][2]) < 0.01


def test_adaptive_steps_move_the_bodies_and_resume_to_the_same_bytes(tmp_path):
    """A step taken again at half the size puts the bodies back where it
    started, and the resume replays those tries. Measured: 1 to 2 retries a
    frame in frames 1-8 (the tank settling), the sphere at 3.1 m/s when it
    meets the water, on the floor at rest by frame 15, nothing inside it."""
    path = tmp_path / "scene.toml"
    path.write_text(SPHERE.format(gravity="[0.0, 0.0, -9.81]", fps=25, frames=15, top=0.8,
                                  water_min=[0.0, 0.0, 0.0], water_max=[0.6, 0.6, 0.2],
                                  z=0.74, speed=0.0))
    scene = load_scene(path, {"simulation": {"adaptive": True}})
    whole, part = tmp_path / "whole", tmp_path / "part"
    bake(scene, whole, progress=False)
    frames = [json.loads(line)["stats"] for line in (whole / "frames.jsonl").read_text()
              .splitlines()]
    assert sum(f["retries"] for f in frames[:6]) > 0  # the replay has tries to make
    assert [f["leaks"] for f in frames] == [0] * 15
    assert min(bodies(whole, f)[0]["velocity"][2] for f in range(1, 16)) == pytest.approx(
        -FALL, rel=0.02)
    body = bodies(whole, 15)[0]
    assert body["position"][2] < 0.04 + R and abs(body["velocity"][2]) < 0.01
    bake(scene, part, frames=6, progress=False, threads=1)
    assert bake(scene, part, progress=False, resume=True).status == "complete"
    names = [f"frame_{f:04d}.ply" for f in range(7, 16)] + [
        f"bodies/frame_{f:04d}.json" for f in range(7, 16)]
    assert [n for n in names if (whole / n).read_bytes() != (part / n).read_bytes()] == []


def momentum(out, frame, body_mass):
    from weir.ply import read_ply

    d = read_ply(out / f"frame_{frame:04d}.ply")
    v = np.stack([d["vx"], d["vy"], d["vz"]], 1).astype(np.float64)
    x = np.stack([d["x"], d["y"], d["z"]], 1)
    fluid = json.loads((out / "manifest.json").read_text())["derived"]["particle_mass"]
    body = np.asarray(bodies(out, frame)[0]["velocity"]) * body_mass
    return fluid * v.sum(axis=0) + body, min(x.min(), (0.6 - x).min())


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_a_sphere_hitting_water_hands_it_its_momentum(tmp_path, method):
    """Without gravity (no floor to push back), a sphere at the speed of a
    0.5 m fall goes through a slab of water held by nothing: its momentum,
    the water's and the impulse it is owed (the fluid's force of the last
    step, which Bullet applies over the next) add up to what it brought
    until the water comes within h of a wall. Measured: to 3e-8 (nie) and
    4e-8 (ihmsen) of it, float rounding, the sphere leaving at 1.8 (1.6) of
    its 3.13 m/s. Before the solids took the reaction to the keep-out and
    to the baseline's direct forcing: 1.1 % and 44 % off."""
    path = tmp_path / "scene.toml"
    path.write_text(SPHERE.format(gravity="[0.0, 0.0, 0.0]", fps=100, frames=16, top=0.6,
                                  water_min=[0.1, 0.1, 0.1], water_max=[0.5, 0.5, 0.3],
                                  z=0.4, speed=-FALL))
    out = tmp_path / "out"
    bake(load_scene(path, {"simulation": {"method": method}}), out, progress=False)
    mass = json.loads((out / "manifest.json").read_text())["rigid_bodies"][0]["mass"]
    brought = np.array([0.0, 0.0, -FALL * mass])
    checked = 0
    for frame in range(1, 17):
        total, wall = momentum(out, frame, mass)
        if wall < 4 * R:
            break
        owed = np.asarray(bodies(out, frame)[0]["impulse"])
        assert np.linalg.norm(total + owed - brought) < 1e-4 * np.linalg.norm(brought)
        checked += 1
    assert checked >= 10
    assert bodies(out, checked)[0]["velocity"][2] > -0.7 * FALL  # it gave the water a good part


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
