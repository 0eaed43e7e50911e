"""Animated obstacles (issue 17, part 1): keyframes, the core's moving
boundary, and a paddle pushed through a resting tank."""
import json
import math

import numpy as np
import pytest

from weir import assemble, core
from weir.bake import bake
from weir.motion import Motion
from weir.scene import load_scene
from weir.schema import SceneError
from weir.tables import Keyframe

PADDLE = """
[simulation]
particle_radius = 0.0125
time_step = 0.001
fps = 25
frames = 10
[container]
min = [0.0, 0.0, 0.0]
max = [1.0, 0.3, 0.5]
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [1.0, 0.3, 0.15]
[[obstacle]]                 # a paddle across the channel, pushed at 1 m/s
shape = "box"
scale = [0.05, 0.3, 0.3]
[[obstacle.keyframe]]
time = 0.0
translation = [0.2, 0.15, 0.2]
[[obstacle.keyframe]]
time = 0.4
translation = [0.6, 0.15, 0.2]
"""


def test_keyframes_interpolate_linearly_and_by_the_shortest_turn():
    m = Motion([Keyframe(0.5, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                Keyframe(1.5, (1.0, 2.0, 0.0), (0.0, 0.0, 90.0))])
    r, t = m.pose(1.0)  # half way: half the offset, 45 degrees about z
    c = math.cos(math.radians(45.0))
    assert np.allclose(r, [[c, -c, 0.0], [c, c, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)
    assert np.allclose(t, [0.5, 1.0, 0.0], atol=1e-12)
    # held before the first key and after the last
    assert np.allclose(m.pose(0.0)[0], np.eye(3)) and np.allclose(m.pose(0.0)[1], 0.0)
    r, t = m.pose(9.0)
    assert np.allclose(r, [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)
    assert np.allclose(t, [1.0, 2.0, 0.0])
    # from the pose at t = 0, which is not the origin here
    m = Motion([Keyframe(0.0, (1.0, 0.0, 0.0), (0.0, 0.0, 90.0)),
                Keyframe(1.0, (1.0, 0.0, 0.0), (0.0, 0.0, 180.0))])
    r, t = m.pose(1.0)
    x0 = np.array([1.0, 1.0, 0.0])  # the body's point 1 m along its local x, at t = 0
    assert np.allclose(r @ x0 + t, [0.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("keys,message", [
    ("[[obstacle.keyframe]]\ntime = 0.0\n", "has one [[obstacle.keyframe]]"),
    ("[[obstacle.keyframe]]\ntime = 0.5\n[[obstacle.keyframe]]\ntime = 0.5\n",
     "keyframe #2 time = 0.5 s is not after keyframe #1's 0.5 s"),
    ("[[obstacle.keyframe]]\ntime = -1.0\n[[obstacle.keyframe]]\ntime = 0.5\n",
     "keyframe #1 time = -1.0: must be between 0 and 1e7 s"),
])
def test_bad_keyframes_are_named(tmp_path, keys, message):
    path = tmp_path / "scene.toml"
    path.write_text(PADDLE[:PADDLE.index("[[obstacle.keyframe]]")] + keys)
    with pytest.raises(SceneError) as e:
        load_scene(path)
    assert "[[obstacle]] #1" in str(e.value) and message in str(e.value)


def test_keyframes_and_a_static_place_are_refused(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(PADDLE.replace('scale = [0.05, 0.3, 0.3]',
                                   'scale = [0.05, 0.3, 0.3]\ntranslation = [0.2, 0.15, 0.2]'))
    with pytest.raises(SceneError, match="both keyframes and a static translation"):
        load_scene(path)


def test_an_animated_scene_survives_its_overrides(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(PADDLE)
    scene = load_scene(path)
    assert scene.obstacles[0].moving and scene.obstacles[0].translation == (0.2, 0.15, 0.2)
    again = scene.with_overrides({"simulation": {"frames": 3}})
    assert again.obstacles[0].keyframe == scene.obstacles[0].keyframe


def test_the_core_moves_the_boundary_with_its_masses(tmp_path):
    """After move_bodies the boundary particles sit at R x_rest + t, carry
    their masses (re-sorted with them: a rigid move far from the walls
    leaves eqs. (5)-(6) as they were) and move at their displacement / dt."""
    path = tmp_path / "scene.toml"
    path.write_text(PADDLE)
    sim = assemble.start(load_scene(path)).solver
    from scipy.spatial import cKDTree

    rest = sim.boundary_pos.T.astype(np.float64).copy()
    mass = sim.boundary_mass.copy()
    a = math.radians(30.0)
    r = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0],
                  [-math.sin(a), 0.0, math.cos(a)]])
    pose, prev = np.zeros((1, 3, 4)), np.zeros((1, 3, 4))
    centre = np.array([0.2, 0.15, 0.2])  # turned about the paddle's centre, then moved
    pose[0, :, :3], pose[0, :, 3] = r, centre - r @ centre + [0.1, 0.0, 0.02]
    prev[0, :, :3] = np.eye(3)
    sim.move_bodies(pose, prev)
    moved = sim.boundary_pos.T.astype(np.float64)
    back = (moved - pose[0, :, 3]) @ r  # R^T (x - t): where each came from
    gap, source = cKDTree(rest).query(back)
    assert gap.max() < 2e-6 and len(np.unique(source)) == len(rest)
    assert np.allclose(sim.boundary_mass, mass[source], rtol=2e-6, atol=0.0)
    vel = sim.boundary_vel.T
    assert np.allclose(vel, (moved - back) / 0.001, atol=0.01)
    assert np.allclose(np.linalg.norm(sim.boundary_normal, axis=0), 1.0, atol=1e-6)


SLIDE = """
[simulation]
particle_radius = 0.01
time_step = 0.001
fps = 25
frames = 10
threads = 2
[container]
min = [0.0, 0.0, 0.0]
max = [1.0, 0.3, 0.3]
[[fluid_box]]
min = [0.0, 0.0, 0.04]
max = [1.0, 0.3, 0.14]
[[obstacle]]                 # a slab on the floor sliding along x at 0.5 m/s
shape = "box"
scale = [0.6, 0.3, 0.04]
[[obstacle.keyframe]]
time = 0.0
translation = [0.3, 0.15, 0.02]
[[obstacle.keyframe]]
time = 0.8
translation = [0.7, 0.15, 0.02]
"""


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_a_sliding_solid_drags_the_water_beside_it(tmp_path, method):
    """The viscosity sees the solid's velocity: after 0.4 s the water within
    3 spacings above the slab moves with it at 0.19 m/s (0.21 with the
    baseline), the water at the top at 0.09 (0.11); with no viscous term at
    solids it was 0.10 (0.13 with the baseline's friction alone)."""
    path = tmp_path / "scene.toml"
    path.write_text(SLIDE)
    out = tmp_path / "out"
    bake(load_scene(path, {"simulation": {"method": method}}), out, progress=False)
    from weir.ply import read_ply

    d = read_ply(out / "frame_0010.ply")
    over = np.abs(d["x"] - 0.5) < 0.2  # over the slab's middle, which is at x = 0.5 m then
    near, top = d["vx"][over & (d["z"] < 0.07)].mean(), d["vx"][over & (d["z"] > 0.1)].mean()
    assert 0.16 < near < 0.25 and top < near
    frames = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    assert [f["stats"]["leaks"] for f in frames] == [0] * 10


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
@pytest.mark.parametrize("sampling", ["even", "random"])
def test_a_paddle_pushes_water_and_none_crosses_it(tmp_path, method, sampling):
    """Measured: no particle inside the paddle or through it in any frame,
    the water ahead of it up from 0.15 m to 0.33-0.45 m at 0.2 s, behind it
    down to 0.09-0.11 m; the largest speed 2.0-2.1 m/s, 3.9 for the
    baseline on the random sampling (its masses follow the sampling's
    spread: a splash particle, no blow-up). At fixed 1 ms steps: adaptive
    ones damp the bow wave by about a tenth (test_timestep.py's paddle)."""
    path = tmp_path / "scene.toml"
    path.write_text(PADDLE.replace('scale = [0.05, 0.3, 0.3]',
                                   f'scale = [0.05, 0.3, 0.3]\nsampling = "{sampling}"')
                    .replace("frames = 10", "frames = 5"))
    scene = load_scene(path, {"simulation": {"method": method, "threads": 1, "adaptive": False}})
    out = tmp_path / "out"
    bake(scene, out)
    rows = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    stats = [r["stats"] for r in rows if "stats" in r]
    assert len(stats) == 5 and all(s["leaks"] == 0 for s in stats)
    assert max(s["max_speed"] for s in stats) < (5.0 if (method, sampling) == ("ihmsen", "random") else 3.0)
    from weir.ply import read_ply
    last = read_ply(out / "frame_0005.ply")  # t = 0.2 s: the paddle at x = 0.4 m
    x, z = last["x"], last["z"]
    assert not np.any((np.abs(x - 0.4) < 0.025 - 0.0125) & (z > 0.05) & (z < 0.35))
    assert z[(x > 0.425) & (x < 0.525)].max() > 0.3
    assert z[(x > 0.275) & (x < 0.375)].max() < 0.13


def test_a_solid_moved_beside_a_wall_counts_the_wall_in_its_masses(tmp_path):
    """Nie et al. eqs. (5)-(6) where a moving solid comes within h of the
    floor: each mass as set times rho_n at rest over rho_n now, rho_n now
    with the particles mirrored into the floor (boundary_nie.c), so the
    floor and the solid do not stand for the same fluid twice."""
    from scipy.spatial import cKDTree

    path = tmp_path / "scene.toml"
    path.write_text(PADDLE.replace("max = [1.0, 0.3, 0.5]", "max = [0.6, 0.6, 0.5]")
                    .replace("max = [1.0, 0.3, 0.15]", "max = [0.6, 0.6, 0.1]")
                    .replace("scale = [0.05, 0.3, 0.3]", "scale = [0.1, 0.1, 0.1]")
                    .replace("[0.2, 0.15, 0.2]", "[0.3, 0.3, 0.25]"))
    sim = assemble.start(load_scene(path)).solver
    h = sim.params.support_radius

    def number_density(x, mirrored):
        tree = cKDTree(x)
        pairs = tree.query_ball_point(x, h)
        rho = np.array([core.kernel(np.linalg.norm(x[p] - xi, axis=1), h)[0].sum()
                        for xi, p in zip(x, pairs)])
        if mirrored:  # the images across z = 0 of those within h of it
            image = x * [1.0, 1.0, -1.0]
            near = cKDTree(image).query_ball_point(x, h)
            rho += np.array([core.kernel(np.linalg.norm(image[p] - xi, axis=1), h)[0].sum()
                             for xi, p in zip(x, near)])
        return rho

    rest, mass = sim.boundary_pos.T.astype(np.float64).copy(), sim.boundary_mass.copy()
    pose, prev = np.zeros((1, 3, 4)), np.zeros((1, 3, 4))
    pose[0, :, :3] = prev[0, :, :3] = np.eye(3)
    pose[0, :, 3] = [0.0, 0.0, -0.195]  # its lowest particles 0.0175 m over the floor
    sim.move_bodies(pose, prev)
    moved = sim.boundary_pos.T.astype(np.float64)
    source = cKDTree(rest).query(moved - pose[0, :, 3])[1]
    expected = (mass * number_density(rest, False))[source] / number_density(moved, True)
    low = moved[:, 2] < 0.02
    assert low.sum() > 20
    assert np.allclose(sim.boundary_mass, expected, rtol=1e-4)
    assert np.all(sim.boundary_mass[low] < mass[source][low])  # the floor stands in for some


def wheel(seconds: float) -> str:
    """A paddle wheel of two crossed blades turning at 2 rad/s about y,
    half in the water: one key every 0.5 s (1 rad, under the half turn
    that spherical-linear interpolation would take the short way)."""
    keys = int(round(seconds / 0.5)) + 1
    text = PADDLE[:PADDLE.index("[[obstacle]]")].replace("frames = 10",
                                                          f"frames = {round(25 * seconds)}")
    text = text.replace("max = [1.0, 0.3, 0.5]", "max = [0.6, 0.3, 0.5]").replace(
        "max = [1.0, 0.3, 0.15]", "max = [0.6, 0.3, 0.2]")
    for phase in (0.0, 90.0):
        text += '[[obstacle]]\nshape = "box"\nscale = [0.3, 0.3, 0.04]\n'
        for k in range(keys):
            text += (f"[[obstacle.keyframe]]\ntime = {0.5 * k}\ntranslation = [0.3, 0.15, 0.22]\n"
                     f"rotation = [0.0, {phase + math.degrees(k)!r}, 0.0]\n")
    return text


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_a_paddle_wheel_keeps_the_water_out_of_its_blades(tmp_path, method):
    """Measured: 0 leaks in 125 frames, the largest speed 1.2-1.4 m/s (the
    blades' tips move at 0.3 m/s; they cut the surface, and splash)."""
    path = tmp_path / "scene.toml"
    path.write_text(wheel(5.0))
    scene = load_scene(path, {"simulation": {"method": method, "threads": 1}})
    assert [len(o.keyframe) for o in scene.obstacles] == [11, 11]
    out = tmp_path / "out"
    bake(scene, out)
    stats = [json.loads(line)["stats"] for line in (out / "frames.jsonl").read_text().splitlines()
             if "stats" in json.loads(line)]
    assert len(stats) == 125
    assert sum(s["leaks"] for s in stats) == 0
    assert max(s["max_speed"] for s in stats) < 3.0
