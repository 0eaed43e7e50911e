"""Emitters, sinks and open container faces (``weir.flow``, issue 18): the
volume an emitter adds, the density and speed of what it emits, a tank
filled from a tap, a channel in balance between an emitter and a sink, ids
for life, resume, the scene's checks, and the solver's arrays growing and
shrinking."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import toml_dumps
from weir.bake import bake
from weir.core import Solver, SolverParams
from weir.flow import Emitter, emitter_lattice
from weir.ply import read_ply
from weir.scene import SceneError, load_scene, parse_scene

R, D = 0.004, 0.008


def write(folder: Path, table: dict) -> Path:
    path = folder / "scene.toml"
    path.write_text(toml_dumps(table))
    return path


def resumed_like_whole(path: Path, folder: Path, frames: int, threads: int) -> Path:
    """Bake ``path`` whole (2 threads) into ``folder/whole``, and 3 frames
    on ``threads`` into ``folder/bake`` resumed to the end on 2; asserts the
    same bytes in every frame and returns the whole bake's folder."""
    whole, out = folder / "whole", folder / "bake"
    bake(load_scene(path), whole, threads=2, progress=False)
    bake(load_scene(path), out, frames=3, threads=threads, progress=False)
    assert bake(load_scene(path), out, threads=2, progress=False,
                resume=True).status == "complete"
    names = sorted(p.name for p in whole.glob("frame_*.ply"))
    assert len(names) == frames
    assert [n for n in names if (out / n).read_bytes() != (whole / n).read_bytes()] == []
    return whole


def frames(out: Path) -> list[dict[str, np.ndarray]]:
    return [read_ply(p) for p in sorted(out.glob("frame_*.ply"))]


# -- the solver's arrays ---------------------------------------------------

def test_added_particles_join_and_removed_ones_leave_without_disturbing_the_rest():
    p = SolverParams(particle_radius=0.01, time_step=0.001, box_min=(0, 0, 0),
                     box_max=(0.5, 0.5, 0.5), threads=2, gravity=(0, 0, 0))
    g = np.arange(8) * 0.02 + 0.01
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    s = Solver(p, x)
    s.step()
    before = {int(i): s.pos[:, k].copy() for k, i in enumerate(s.ids)}
    more = np.stack(np.meshgrid(0.31 + np.arange(5) * 0.02, g, 0.01 + np.arange(10) * 0.02,
                                indexing="ij"), -1).reshape(-1, 10, 3)
    for batch in more:  # capacity grows by half: resizes within the buffers
        s.add(batch, np.ones((10, 3)), np.arange(10) + 1000 + s.n)
    assert s.n == 512 + 400 and s.pos.shape == (3, 912) and s.ids.shape == (912,)
    for k, i in enumerate(s.ids[:512]):
        assert np.array_equal(s.pos[:, k], before[int(i)])
    assert np.all(s.vel[:, 512:] == 1.0) and np.all(s.density[512:] == 1000.0)
    s.step()
    keep = s.ids % 3 != 0
    ids, pos, vel = s.ids[keep].copy(), s.pos[:, keep].copy(), s.vel[:, keep].copy()
    assert s.keep(keep) == int((~keep).sum())
    assert np.array_equal(s.ids, ids) and np.array_equal(s.pos, pos)
    assert np.array_equal(s.vel, vel)
    assert s.step().max_speed < math.sqrt(3.0) + 0.01  # the added (1, 1, 1), no kick


def test_a_solver_can_start_empty():
    p = SolverParams(particle_radius=0.01, time_step=0.001, box_min=(0, 0, 0),
                     box_max=(0.2, 0.2, 0.2), threads=1)
    s = Solver(p, np.zeros((0, 3)))
    assert s.step().max_speed == 0.0
    s.add([[0.1, 0.1, 0.1]], [[0.0, 0.0, 1.0]], [0])
    assert s.step().max_speed == pytest.approx(1.0 - 9.81e-3, abs=1e-3)


# -- the lattice -------------------------------------------------------------

@pytest.mark.parametrize("radius", [0.03, 0.05, 0.1])
def test_a_disc_lattice_stands_for_the_discs_area(radius):
    table = parse_scene({"container": {"min": [0, 0, 0], "max": [1, 1, 1]},
                         "emitter": [{"center": [0.5, 0.5, 0.5], "radius": radius,
                                      "speed": 1.0}],
                         "simulation": {"particle_radius": R}}).emitters[0]
    points = emitter_lattice(table, D)
    assert abs(len(points) * D * D / (math.pi * radius * radius) - 1.0) < 0.03
    assert np.all(np.hypot(points[:, 0], points[:, 1]) < radius + 1e-12)


def test_a_rectangle_emits_its_size():
    scene = parse_scene({"container": {"min": [0, 0, 0], "max": [1, 1, 1]},
                         "emitter": [{"shape": "rectangle", "center": [0.5, 0.5, 0.5],
                                      "size": [0.08, 0.04], "normal": [1, 0, 0],
                                      "speed": 1.0}],
                         "simulation": {"particle_radius": R}})
    e = Emitter(scene.emitters[0], D, 1.0)
    assert len(e.points) == 10 * 5
    assert np.ptp(e.points[:, 0]) == 0.0  # in the plane x = const
    assert np.ptp(e.points[:, 1]) == pytest.approx(0.072)  # a: horizontal
    assert np.ptp(e.points[:, 2]) == pytest.approx(0.032)
    assert e.rate == pytest.approx(50 / D)
    assert e.layers_by(0.0) == 1 and e.layers_by(D - 1e-9) == 1 and e.layers_by(D) == 2


# -- physics -------------------------------------------------------------

JET = {
    "simulation": {"particle_radius": R, "time_step": 0.001, "fps": 25, "frames": 25,
                   "gravity": [0.0, 0.0, 0.0]},
    "container": {"min": [0.0, 0.0, 0.0], "max": [1.8, 0.16, 0.16]},
    "emitter": [{"center": [0.05, 0.08, 0.08], "normal": [1.0, 0.0, 0.0], "radius": 0.03,
                 "speed": 1.5}],
}


@pytest.fixture(scope="module")
def jet(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("jet")
    out = folder / "bake"
    assert bake(load_scene(write(folder, JET)), out, threads=2,
                progress=False).status == "complete"
    return out


@pytest.mark.slow
def test_a_disc_emits_its_volume_at_rest_density_and_its_speed(jet):
    last = frames(jet)[-1]
    m = last["x"].size
    # 1 s at 1.5 m/s through a disc of 0.03 m: pi R^2 v t of liquid
    volume = m * D ** 3
    assert abs(volume / (math.pi * 0.03 ** 2 * 1.5 * 1.0) - 1.0) < 0.03
    speed = np.sqrt(last["vx"] ** 2 + last["vy"] ** 2 + last["vz"] ** 2)
    assert speed.max() < 1.2 * 1.5
    # the liquid emitted one frame before: inside the column, its full
    # support in liquid, it reads rho0
    along = last["x"] - 0.05
    axis = np.hypot(last["y"] - 0.08, last["z"] - 0.08)
    core = (np.abs(along - 1.5 * 0.04) < D) & (axis < 0.03 - 2 * D)
    assert core.sum() >= 10
    assert abs(float(np.mean(last["density"][core])) / 1000.0 - 1.0) < 0.01
    # and 12 layers' length of the column holds the disc's cross-section at
    # rho0; the layers lie at (187.5 - k) d from the disc at 1 s, so the
    # slab's ends are whole multiples of d, half-way between two layers
    slab = (along >= 62 * D) & (along < 74 * D)
    assert abs(slab.sum() * D ** 3 / (math.pi * 0.03 ** 2 * 12 * D) - 1.0) < 0.03


TAP = {
    "simulation": {"particle_radius": R, "time_step": 0.001, "fps": 25, "frames": 40},
    "container": {"min": [0.0, 0.0, 0.0], "max": [0.2, 0.2, 0.3]},
    "emitter": [{"center": [0.1, 0.1, 0.27], "radius": 0.03, "speed": 1.5, "stop": 1.0}],
}


@pytest.mark.slow
def test_a_tap_fills_a_tank_to_the_height_of_its_volume(tmp_path):
    out = tmp_path / "bake"
    result = bake(load_scene(write(tmp_path, TAP)), out, threads=2, progress=False)
    assert result.status == "complete"
    last = frames(out)[-1]
    # the free surface lies r above the top particles' centres; the median
    # over the tank's columns of the highest one
    cols = (np.floor(last["x"] / D).astype(int) * 1000 + np.floor(last["y"] / D).astype(int))
    order = np.lexsort((last["z"], cols))
    top = last["z"][order][np.r_[np.flatnonzero(np.diff(cols[order])), len(cols) - 1]]
    height = float(np.median(top)) + R
    volume = math.pi * 0.03 ** 2 * 1.5 * 1.0
    assert abs(height / (volume / (0.2 * 0.2)) - 1.0) < 0.03
    assert result.particles == sum(s.emitted for s in result.stats) == last["x"].size


CHANNEL = {
    "simulation": {"particle_radius": R, "time_step": 0.002, "fps": 10, "frames": 200},
    "container": {"min": [0.0, 0.0, 0.0], "max": [0.5, 0.06, 0.12]},
    "emitter": [{"shape": "rectangle", "center": [0.02, 0.03, 0.06], "normal": [1, 0, 0],
                 "size": [0.04, 0.03], "speed": 0.5}],
    "sink": [{"min": [0.42, 0.0, 0.0], "max": [0.5, 0.06, 0.12]}],
    "output": {"state_every": 50},
}


@pytest.fixture(scope="module")
def channel(tmp_path_factory):
    folder = tmp_path_factory.mktemp("channel")
    out = folder / "bake"
    result = bake(load_scene(write(folder, CHANNEL)), out, threads=2, progress=False)
    assert result.status == "complete"
    return out, result


@pytest.mark.slow
def test_a_channel_between_an_emitter_and_a_sink_stays_in_balance(channel):
    _, result = channel
    stats = result.stats
    rate = 5 * 4 * 0.5 / D  # the emitter's lattice, layers per second
    late = stats[100:]  # 10 s to 20 s
    emitted = sum(s.emitted for s in late)
    removed = sum(s.removed for s in late)
    seconds = len(late) * 0.1
    assert abs(emitted / seconds / rate - 1.0) < 0.01
    assert abs((emitted - removed) / seconds) < 0.05 * rate
    counts = [s.particles for s in stats]
    assert max(counts[100:]) < 1.1 * max(counts[:100])
    assert all(s.removed > 0 for s in stats[60:])


@pytest.mark.slow
def test_ids_are_unique_and_never_reused(channel):
    out, _ = channel
    seen: set[int] = set()
    gone: set[int] = set()
    previous: set[int] = set()
    for f in frames(out):
        ids = f["id"].astype(np.int64)
        assert len(np.unique(ids)) == len(ids)
        now = set(ids.tolist())
        assert not (now & gone)
        new = now - previous
        assert not new or min(new) > max(seen, default=-1)
        gone |= previous - now
        seen |= now
        previous = now
    assert len(gone) > 1000


@pytest.mark.slow
def test_an_emitter_and_a_sink_resume_identically_on_another_thread_count(tmp_path):
    table = {**CHANNEL, "simulation": {**CHANNEL["simulation"], "frames": 6},
             "output": {"state_every": 1}}
    table["sink"] = [{"min": [0.1, 0.0, 0.0], "max": [0.5, 0.06, 0.12]}]
    whole = resumed_like_whole(write(tmp_path, table), tmp_path, 6, threads=1)
    removed = [r["stats"]["removed"] for r in
               map(__import__("json").loads, (whole / "frames.jsonl").read_text().splitlines())]
    assert sum(removed) > 0


@pytest.mark.slow
def test_a_bake_with_an_emitter_and_a_sink_killed_resumes_identically(tmp_path):
    # SIGKILL after frame 3, resumed on another thread count: the same bytes
    # as an uninterrupted bake, and the ids emitted go on from the snapshot's.
    from conftest import killed_and_resumed

    table = {**CHANNEL, "simulation": {**CHANNEL["simulation"], "frames": 10},
             "output": {"state_every": 1}}
    table["sink"] = [{"min": [0.1, 0.0, 0.0], "max": [0.5, 0.06, 0.12]}]
    whole = killed_and_resumed(write(tmp_path, table), tmp_path, 10, 3)
    assert sum(r["stats"]["removed"] for r in map(
        __import__("json").loads, (whole / "frames.jsonl").read_text().splitlines())) > 0


def test_an_open_face_lets_the_liquid_leave(tmp_path):
    table = {"simulation": {"particle_radius": 0.01, "time_step": 0.002, "fps": 25,
                            "frames": 10},
             "container": {"min": [0, 0, 0], "max": [0.4, 0.2, 0.2], "open": ["+x"]},
             "fluid_box": [{"min": [0.2, 0, 0], "max": [0.4, 0.2, 0.1],
                            "velocity": [1.0, 0.0, 0.0]}]}
    result = bake(load_scene(write(tmp_path, table)), tmp_path / "bake", threads=2,
                  progress=False)
    last = frames(tmp_path / "bake")[-1]
    assert last["x"].max() <= 0.4
    assert sum(s.removed for s in result.stats) > 0.8 * 10 * 10 * 5
    assert result.particles == last["x"].size


# -- the scene ---------------------------------------------------------------

BASE = {"container": {"min": [0, 0, 0], "max": [1, 1, 1]},
        "simulation": {"particle_radius": R}}


@pytest.mark.parametrize("emitter, message", [
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0}, "is a disc: give its radius"),
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0, "radius": 0.002}, "holds no particle"),
    ({"center": [0.99, 0.5, 0.5], "speed": 1.0, "radius": 0.05}, "reaches outside the container"),
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0, "shape": "rectangle"}, "give its size"),
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0, "radius": 0.05, "normal": [0, 0, 0]},
     "normal = [0.0, 0.0, 0.0]"),
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0, "radius": 0.05, "start": 1.0, "stop": 0.5},
     "is not after start"),
    ({"speed": 1.0, "radius": 0.05}, "missing the key 'center'"),
    ({"center": [0.5, 0.5, 0.5], "radius": 0.05}, "missing the key 'speed'"),
    ({"speed": 1.0, "radius": 0.05, "keyframe": [{"time": 0.0, "center": [0.5, 0.5, 0.5]}]},
     "one [[emitter.keyframe]]"),
    ({"speed": 1.0, "radius": 0.05, "keyframe": [{"time": 0.0, "center": [0.5, 0.5, 0.5]},
                                                 {"time": 1.0, "center": [1.5, 0.5, 0.5]}]},
     "reaches outside the container"),
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0, "radius": 1000.0}, "larger than the container"),
    ({"center": [0.5, 0.5, 0.5], "speed": 20.0, "radius": 0.05},
     "speed = 20 m/s is more than the 8 m/s that steps of 0.001 s allow"),
    ({"center": [0.5, 0.5, 0.02], "speed": 1.0, "radius": 0.05},
     "faces a container wall along z too closely"),
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0, "radius": 0.05, "start": 5.0},
     "is not before the bake's end (50 frames, 2 s)"),
    ({"center": [0.5, 0.5, 0.5], "speed": 1.0, "shape": "rectangle", "size": [0.004, 0.1]},
     "both at least the spacing 0.008 m"),
    ({"center": [0.5, 0.5, 0.5], "speed": -1.0, "radius": 0.05},
     "speed = -1.0: must be between 0.001 and 1000 m/s"),
])
def test_a_bad_emitter_is_named_with_the_fix(emitter, message):
    with pytest.raises(SceneError, match=r"\[\[emitter\]\] #1") as e:
        parse_scene({**BASE, "emitter": [emitter]})
    assert message in str(e.value)


def test_a_bad_sink_or_open_face_is_named():
    with pytest.raises(SceneError, match=r"\[\[sink\]\] #1 min .* must be below max"):
        parse_scene({**BASE, "emitter": [{"center": [0.5, 0.5, 0.5], "speed": 1.0,
                                          "radius": 0.05}],
                     "sink": [{"min": [0.5, 0, 0], "max": [0.4, 1, 1]}]})
    with pytest.raises(SceneError, match=r'\[container\] open = \["x"\]: "x" is not one of'):
        parse_scene({**BASE, "container": {**BASE["container"], "open": ["x"]},
                     "fluid_box": [{"min": [0, 0, 0], "max": [0.1, 0.1, 0.1]}]})


def test_a_scene_of_only_an_emitter_bakes_and_round_trips(tmp_path):
    table = {**BASE, "simulation": {"particle_radius": 0.01, "time_step": 0.002,
                                    "frames": 2},
             "emitter": [{"speed": 1.0, "radius": 0.05, "keyframe": [
                 {"time": 0.0, "center": [0.5, 0.5, 0.8]},
                 {"time": 1.0, "center": [0.3, 0.5, 0.8]}]}]}
    scene = parse_scene(table)
    again = parse_scene(scene.to_dict())
    assert again == scene
    result = bake(scene, tmp_path / "bake", threads=1, progress=False)
    assert result.particles == sum(s.emitted for s in result.stats) > 0
    first = frames(tmp_path / "bake")[0]
    assert first["x"].size == result.stats[0].particles


def test_scenes_without_flow_hash_as_before():
    from weir.state import scene_hash

    scene = parse_scene({**BASE, "fluid_box": [{"min": [0, 0, 0], "max": [0.1, 0.1, 0.1]}]})
    assert "open" not in scene.to_dict()["container"]
    assert "emitter" not in __import__("weir.state", fromlist=["x"]).simulated_parameters(
        scene.to_dict())
    assert scene_hash(scene.to_dict()) == scene_hash(
        {k: v for k, v in scene.to_dict().items() if k not in ("emitter", "sink")})


def mesh_files(folder: Path) -> None:
    import trimesh

    trimesh.creation.box(extents=[0.064, 0.064, 0.064]).export(folder / "cube.obj")
    trimesh.creation.box(extents=[0.1, 0.2, 0.05]).export(folder / "drain.obj")
    open_box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    open_box.export(folder / "open.obj")


MESHES = {
    "simulation": {"particle_radius": R, "time_step": 0.001, "fps": 25, "frames": 6},
    "container": {"min": [0.0, 0.0, 0.0], "max": [0.2, 0.2, 0.4]},
    "emitter": [{"mesh": "cube.obj", "translation": [0.1, 0.1, 0.33],
                 "velocity": [0.0, 0.0, -1.0]}],
    "sink": [{"mesh": "drain.obj", "translation": [0.05, 0.1, 0.025]}],
}


def test_a_mesh_emitter_keeps_its_inside_full_and_a_mesh_sink_drains(tmp_path):
    mesh_files(tmp_path)
    result = bake(load_scene(write(tmp_path, MESHES)), tmp_path / "bake", threads=2,
                  progress=False)
    stats = result.stats
    # its inside (8^3 lattice points), then its cross-section's 8 x 8 per
    # spacing the liquid moves at 1 m/s: 320 a frame
    assert stats[0].emitted == 8 ** 3 + 5 * 64
    assert [s.emitted for s in stats[1:]] == [320] * 5
    assert max(s.density_error_max for s in stats[:3]) < 0.01
    assert stats[3].removed > 0 and stats[-1].removed > 100
    last = frames(tmp_path / "bake")[-1]
    in_drain = (last["x"] < 0.1) & (last["z"] < 0.05)
    assert not in_drain.any()
    assert last["x"].size == stats[-1].particles == sum(s.emitted - s.removed for s in stats)


def test_a_mesh_emitter_or_sink_must_be_closed_and_inside(tmp_path):
    mesh_files(tmp_path)
    table = {**MESHES, "emitter": [{**MESHES["emitter"][0], "mesh": "open.obj"}]}
    with pytest.raises(SceneError, match=r"\[\[emitter\]\] #1 mesh .*open.obj: not closed"):
        load_scene(write(tmp_path, table))
    table = {**MESHES, "emitter": [{**MESHES["emitter"][0], "translation": [0.1, 0.1, 0.39]}]}
    with pytest.raises(SceneError, match=r"\[\[emitter\]\] #1 mesh .* reaches outside the "
                                         r"container .* along z"):
        load_scene(write(tmp_path, table))
    table = {**MESHES, "sink": [{"mesh": "open.obj"}]}
    with pytest.raises(SceneError, match=r"\[\[sink\]\] #1 mesh .*open.obj: not closed"):
        load_scene(write(tmp_path, table))
    table = {**MESHES, "emitter": [{**MESHES["emitter"][0], "speed": 1.0}]}
    with pytest.raises(SceneError, match=r"has a mesh and speed"):
        load_scene(write(tmp_path, table))
    table = {**MESHES, "sink": [{"min": [0, 0, 0], "max": [0.1, 0.1, 0.1], "mesh": "cube.obj"}]}
    with pytest.raises(SceneError, match=r"\[\[sink\]\] #1 needs min and max"):
        load_scene(write(tmp_path, table))


def test_the_memory_estimate_counts_what_the_emitters_can_add(tmp_path, monkeypatch):
    import weir.core
    from weir import assemble

    scene = load_scene(write(tmp_path, JET))
    estimate = assemble.check(scene)
    most = 188 * 44  # 1 s at 1.5 m/s: 187.5 spacings, the disc's 44 points each
    assert estimate.particles == 0 and estimate.emitted == most
    assert estimate.memory >= most * weir.core.BYTES_PER_PARTICLE
    monkeypatch.setattr(weir.core, "available_bytes", lambda: estimate.memory - 1)
    with pytest.raises(SceneError, match=f"0 particles and the {most:,} that the emitters can "
                                         "add need about .* GB of memory but only"):
        bake(scene, tmp_path / "bake", progress=False)
    assert not (tmp_path / "bake").exists()


def test_an_emitter_inside_an_obstacle_is_refused(tmp_path):
    table = {**BASE, "simulation": {"particle_radius": 0.01, "frames": 2},
             "emitter": [{"center": [0.5, 0.5, 0.5], "speed": 1.0, "radius": 0.05}],
             "obstacle": [{"shape": "box", "scale": [0.3, 0.3, 0.3],
                           "translation": [0.5, 0.5, 0.5]}]}
    with pytest.raises(SceneError, match=r"\[\[emitter\]\] #1 lies inside an obstacle at "
                                         r"t = 0 s"):
        bake(load_scene(write(tmp_path, table)), tmp_path / "bake", progress=False)
    assert not (tmp_path / "bake").exists()
    table["obstacle"][0]["translation"] = [0.5, 0.5, 0.2]
    assert bake(load_scene(write(tmp_path, table)), tmp_path / "bake",
                progress=False).status == "complete"


def test_the_progress_line_shows_the_count_of_a_bake_with_flow(tmp_path, capsys):
    table = {**BASE, "simulation": {"particle_radius": 0.01, "time_step": 0.002, "frames": 3},
             "emitter": [{"center": [0.5, 0.5, 0.8], "speed": 1.0, "radius": 0.05,
                          "stop": 0.05}]}
    result = bake(parse_scene(table), tmp_path / "bake", progress=True)
    err = capsys.readouterr().err
    counts = [s.particles for s in result.stats]
    assert counts[0] > 0 and counts[1] == counts[2]  # it stopped emitting in frame 2
    for frame, count in enumerate(counts, 1):
        assert f"frame {frame}/3 | {count:,} particles | " in err
    assert "(the emitters add up to " in err


def test_a_mesh_emitter_bake_extended_matches_a_longer_one(tmp_path):
    # The emitter holds its particles to its own stop, not to the bake's end:
    # a bake of 3 frames resumed to 5 writes what a bake of 5 does.
    mesh_files(tmp_path)
    table = {**MESHES, "simulation": {**MESHES["simulation"], "frames": 5},
             "sink": []}
    resumed_like_whole(write(tmp_path, table), tmp_path, 5, threads=2)


def test_a_mesh_emitters_estimate_bounds_what_it_emits(tmp_path):
    import trimesh

    from weir import assemble

    trimesh.creation.box(extents=[0.055, 0.055, 0.055]).export(tmp_path / "cube.obj")
    table = {**MESHES, "sink": [], "emitter": [{"mesh": "cube.obj", "translation": [0.1, 0.1, 0.3],
                                                "velocity": [0.0, 0.0, -1.0]}],
             "simulation": {**MESHES["simulation"], "frames": 3}}  # before it lands
    scene = load_scene(write(tmp_path, table))
    most = assemble.check(scene).emitted
    result = bake(scene, tmp_path / "bake", threads=2, progress=False)
    emitted = sum(s.emitted for s in result.stats)
    assert 0 < emitted <= most < 4 * emitted
