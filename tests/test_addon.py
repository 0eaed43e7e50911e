"""The Blender add-on, in real Blender (bpy 5.0.1 as a module).

The add-on is installed from its zip into a temporary BLENDER_USER_RESOURCES,
the way a user installs an extension. Blender as a module runs no event loop,
so timers and modal handlers never fire; the tests drive the bake through the
operator and then call ``bake_control.poll``, the function the modal
operator calls on each timer event.
"""
from __future__ import annotations

import importlib
import importlib.util
import json
import os
import subprocess
import sys
import time
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData

from conftest import ROOT, read_manifest

MODULE = "bl_ext.user_default.weir_liquid"
#: Seconds a tiny bake may take before the test gives up.
BAKE_TIMEOUT = 180


@pytest.fixture(scope="module")
def blender(tmp_path_factory: pytest.TempPathFactory):
    """bpy with the add-on installed from its zip and enabled; yields the add-on module."""
    resources = tmp_path_factory.mktemp("blender-user")
    os.environ["BLENDER_USER_RESOURCES"] = str(resources)
    if "bpy" in sys.modules:
        pytest.fail("bpy was imported before BLENDER_USER_RESOURCES could be set")
    import bpy

    sys.path.insert(0, str(ROOT / "addon"))
    try:
        import build_extension
    finally:
        sys.path.remove(str(ROOT / "addon"))
    archive = build_extension.build(tmp_path_factory.mktemp("dist"))
    result = bpy.ops.extensions.package_install_files(
        filepath=str(archive), repo="user_default", enable_on_install=True)
    assert result == {"FINISHED"}
    assert (resources / "extensions" / "user_default" / "weir_liquid"
            / "blender_manifest.toml").is_file()
    yield importlib.import_module(MODULE)
    import addon_utils

    addon_utils.disable(MODULE, default_set=True)


@pytest.fixture
def bpy_scene(blender, tmp_path):
    """An empty scene at 25 fps, the add-on enabled; yields bpy."""
    import bpy

    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for collection in (bpy.data.meshes, bpy.data.volumes, bpy.data.cameras, bpy.data.lights):
        for block in list(collection):
            collection.remove(block)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    scene.frame_set(1)
    yield bpy
    blender.bake_control.kill_all()  # a failed test leaves no bake running


def _box(bpy, name: str, lo, hi):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=[(a + b) / 2 for a, b in zip(lo, hi)])
    obj = bpy.context.active_object
    obj.name = name
    obj.scale = [b - a for a, b in zip(lo, hi)]
    return obj


def _liquid_scene(bpy, cache: Path, frames: int = 3):
    """A 0.6 x 0.3 x 0.5 m domain, a 0.2 x 0.2 x 0.3 m fluid cube and a torus obstacle."""
    domain = _box(bpy, "Tank", (0.0, 0.0, 0.0), (0.6, 0.3, 0.5))
    fluid = _box(bpy, "Water", (0.0, 0.05, 0.0), (0.2, 0.25, 0.3))
    bpy.ops.mesh.primitive_torus_add(major_radius=0.1, minor_radius=0.04,
                                     location=(0.42, 0.15, 0.1), rotation=(0.3, 0.0, 0.0))
    torus = bpy.context.active_object
    torus.name = "Ring"
    domain.weir.role, fluid.weir.role, torus.weir.role = "DOMAIN", "FLUID", "OBSTACLE"
    fluid.weir.initial_velocity = (0.5, 0.0, 0.0)
    s = domain.weir
    s.particle_radius, s.time_step = 0.025, 0.002
    s.frame_start, s.frame_end = 1, frames
    s.cache_dir = str(cache)
    s.threads = 1
    bpy.context.view_layer.objects.active = domain
    return domain, fluid, torus


def _bake(bpy, blender, domain, **options):
    """Start the bake through the operator, then poll as the modal operator does."""
    assert bpy.ops.weir.bake(**options) == {"FINISHED"}
    assert domain.name in blender.bake_control.JOBS
    states, end = [], time.monotonic() + BAKE_TIMEOUT
    while time.monotonic() < end:
        state = blender.bake_control.poll(bpy.context, domain)
        states.append(state)
        if state.finished:
            return states
        time.sleep(0.1)
    pytest.fail(f"the bake did not finish in {BAKE_TIMEOUT} s: {domain.weir.bake_message}")


def _vertices(mesh) -> np.ndarray:
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def _attribute(mesh, name: str, width: int) -> np.ndarray:
    data = mesh.attributes[name].data
    values = np.empty(len(data) * width, dtype=np.float32)
    data.foreach_get("vector" if width == 3 else "value", values)
    return values.reshape(-1, width) if width == 3 else values


def test_install_enable_disable(blender):
    import addon_utils
    import bpy

    assert MODULE in bpy.context.preferences.addons
    assert bpy.types.WEIR_PT_liquid.bl_context == "physics"
    assert bpy.types.WEIR_PT_liquid.bl_label == "Weir Liquid"
    for op in ("bake", "cancel", "preset_apply", "preset_save", "show_frame"):
        assert hasattr(bpy.ops.weir, op), op
    settings = bpy.types.Object.bl_rna.properties["weir"].fixed_type
    assert {i.identifier for i in settings.properties["role"].enum_items} \
        == {"NONE", "DOMAIN", "FLUID", "OBSTACLE", "RIGID_BODY", "INFLOW", "OUTFLOW"}
    assert {"particle_radius", "time_step", "adaptive_steps", "frame_start", "frame_end",
            "method", "kinematic_viscosity",
            "surface_tension", "cache_dir", "write_particles", "write_vdb",
            "write_mesh"} <= set(settings.properties.keys())
    assert blender.playback.on_frame_change in bpy.app.handlers.frame_change_post

    addon_utils.disable(MODULE, default_set=True)
    assert MODULE not in bpy.context.preferences.addons
    assert not hasattr(bpy.types, "WEIR_PT_liquid")
    assert not hasattr(bpy.types.Object, "weir")
    assert blender.playback.on_frame_change not in bpy.app.handlers.frame_change_post

    addon_utils.enable(MODULE, default_set=True)
    assert hasattr(bpy.types, "WEIR_PT_liquid") and hasattr(bpy.types.Object, "weir")


def test_python_environment_is_detected_inside_it(blender):
    # bpy runs in Weir's own venv here, so the add-on finds weir without a preference.
    assert blender.preferences.weir_python("") == sys.executable
    with pytest.raises(blender.preferences.WeirSetupError, match="not an executable file"):
        blender.preferences.weir_python("/nonexistent/python")


@pytest.mark.slow
def test_bake_through_the_operator_and_play_back(bpy_scene, blender, tmp_path):
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain, fluid, torus = _liquid_scene(bpy, cache)
    domain.weir.write_vdb = domain.weir.write_mesh = True
    states = _bake(bpy, blender, domain)
    assert states[-1].status == "complete", domain.weir.bake_message
    assert domain.weir.bake_status == "complete" and domain.weir.bake_progress == 1.0
    assert max(s.frame for s in states) == 3

    # The scene the add-on wrote: the domain's bounds, world-space meshes in metres.
    scene = tomllib.loads((cache / "input" / "scene.toml").read_text())
    np.testing.assert_allclose(scene["container"]["min"], [0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(scene["container"]["max"], [0.6, 0.3, 0.5], atol=1e-6)
    assert scene["fluid_mesh"][0]["velocity"] == [0.5, 0.0, 0.0]
    # Blender's float32 properties are written as the decimals they were set to.
    assert scene["simulation"]["time_step"] == 0.002
    assert scene["simulation"]["adaptive"] is True  # Adaptive Steps, on by default
    assert scene["simulation"]["particle_radius"] == 0.025
    assert scene["simulation"]["frames"] == 3 and scene["simulation"]["fps"] == 25.0
    ring = np.loadtxt(cache / "input" / "obstacle_Ring.obj", usecols=(1, 2, 3),
                      comments="f", converters=None)
    world = np.array([list(torus.matrix_world @ v.co) for v in torus.data.vertices])
    np.testing.assert_allclose(ring.min(axis=0), world.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(ring.max(axis=0), world.max(axis=0), atol=1e-6)

    manifest = read_manifest(cache)
    assert manifest["status"] == "complete" and manifest["frames"] == [1, 2, 3]
    # 4 x 4 x 6 lattice points inside the 0.2 x 0.2 x 0.3 m cube at 2r = 0.05 m.
    assert manifest["particles"] == 96
    assert manifest["boundary_particles"] > 50

    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
        particles = bpy.data.objects["Tank.particles"]
        ply = PlyData.read(str(cache / f"frame_{frame:04d}.ply"))["vertex"]
        mesh = particles.data
        assert len(mesh.vertices) == len(ply) == 96
        positions = np.column_stack([ply["x"], ply["y"], ply["z"]])
        np.testing.assert_array_equal(_vertices(mesh), positions)
        np.testing.assert_array_equal(_attribute(mesh, "velocity", 3),
                                      np.column_stack([ply["vx"], ply["vy"], ply["vz"]]))
        np.testing.assert_array_equal(_attribute(mesh, "density", 1), ply["density"])
        assert 500 < float(np.mean(ply["density"])) < 1500

        surface = bpy.data.objects["Tank.surface"]
        surface_ply = PlyData.read(str(cache / "mesh" / f"frame_{frame:04d}.ply"))
        assert len(surface.data.vertices) == len(surface_ply["vertex"]) > 0
        assert len(surface.data.polygons) == len(surface_ply["face"]) > 0

        volume = bpy.data.objects["Tank.volume"].data
        assert Path(bpy.path.abspath(volume.filepath)) == cache / "vdb" / f"frame_{frame:04d}.vdb"
        assert volume.grids.load()
        assert {"surface", "density", "vel"} <= {g.name for g in volume.grids}
    # Frame 1 moved the cube along +x at its initial 0.5 m/s (less friction and spreading).
    bpy.context.scene.frame_set(1)
    assert float(np.mean(_attribute(particles.data, "velocity", 3)[:, 0])) > 0.2
    # Before the bake's first frame nothing is shown.
    bpy.context.scene.frame_set(0)
    assert particles.hide_render and bpy.data.objects["Tank.surface"].hide_render


@pytest.mark.slow
def test_an_animated_obstacle_moves_through_the_water(bpy_scene, blender, tmp_path):
    """Object animation becomes keyframes, one per frame from the frame
    before the first (t = 0), from the pose the mesh is written at."""
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain, fluid, torus = _liquid_scene(bpy, cache, frames=4)
    for frame, x, turn in ((0, 0.42, 0.0), (4, 0.30, 0.8)):
        torus.location.x, torus.rotation_euler.z = x, turn
        torus.keyframe_insert("location", frame=frame)
        torus.keyframe_insert("rotation_euler", frame=frame)
    bpy.context.scene.frame_set(3)  # the export evaluates each frame, then comes back here
    states = _bake(bpy, blender, domain)
    assert states[-1].status == "complete", domain.weir.bake_message
    assert bpy.context.scene.frame_current == 3
    scene = tomllib.loads((cache / "input" / "scene.toml").read_text())
    keys = scene["obstacle"][0]["keyframe"]
    assert [k["time"] for k in keys] == [0.0, 0.04, 0.08, 0.12, 0.16]
    assert keys[0]["translation"] == [0.0, 0.0, 0.0] and keys[0]["rotation"] == [0.0, 0.0, 0.0]
    # the ring's pose at frame 4 from its pose at frame 0, where its mesh is written
    ring = np.loadtxt(cache / "input" / "obstacle_Ring.obj", usecols=(1, 2, 3), comments="f")
    bpy.context.scene.frame_set(0)
    start = np.array(torus.matrix_world)
    world = np.array([list(torus.matrix_world @ v.co) for v in torus.data.vertices])
    np.testing.assert_allclose(ring, world, atol=1e-6)
    bpy.context.scene.frame_set(4)
    move = np.array(torus.matrix_world) @ np.linalg.inv(start)
    np.testing.assert_allclose(keys[-1]["translation"], move[:3, 3], atol=1e-6)
    assert keys[-1]["rotation"][2] == pytest.approx(np.degrees(0.8), abs=1e-4)
    manifest = read_manifest(cache)
    assert manifest["status"] == "complete"
    rows = [json.loads(line) for line in (cache / "frames.jsonl").read_text().splitlines()]
    assert [r["stats"]["leaks"] for r in rows if "stats" in r] == [0, 0, 0, 0]


@pytest.mark.slow
def test_a_deforming_obstacle_becomes_a_mesh_sequence(bpy_scene, blender, tmp_path):
    """A shape key that widens a wall by a fifth: a mesh file per frame from
    the frame before the first (t = 0), each the evaluated mesh then; an
    earlier export's longer sequence does not linger."""
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain, fluid, torus = _liquid_scene(bpy, cache, frames=4)
    bpy.data.objects.remove(torus)
    wall = _box(bpy, "Wall", (0.3, 0.05, 0.0), (0.4, 0.25, 0.3))
    wall.weir.role = "OBSTACLE"
    wall.shape_key_add(name="Basis")
    grow = wall.shape_key_add(name="Grow")
    for point in grow.data:
        if point.co.x > 0:
            point.co.x += 0.2  # of the unit cube scaled to 0.1 m: 2 cm wider
    for frame, value in ((0, 0.0), (4, 1.0)):
        grow.value = value
        grow.keyframe_insert("value", frame=frame)
    stale = cache / "input" / "obstacle_Wall_0009.obj"
    stale.parent.mkdir(parents=True)
    stale.write_text("v 0 0 0\n")
    states = _bake(bpy, blender, domain)
    assert states[-1].status == "complete", domain.weir.bake_message
    scene = tomllib.loads((cache / "input" / "scene.toml").read_text())
    assert scene["obstacle"] == [{"mesh_sequence": "obstacle_Wall_####.obj"}]
    files = sorted((cache / "input").glob("obstacle_Wall_*.obj"))
    assert [f.name for f in files] == [f"obstacle_Wall_{k:04d}.obj" for k in range(5)]
    for k in (0, 4):
        written = np.loadtxt(files[k], usecols=(1, 2, 3), comments="f")
        bpy.context.scene.frame_set(k)
        evaluated = wall.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
        world = np.array([list(wall.matrix_world @ v.co) for v in evaluated.vertices])
        np.testing.assert_allclose(written, world, atol=1e-6)
        assert written[:, 0].max() == pytest.approx(0.4 + 0.02 * k / 4, abs=1e-6)
    rows = [json.loads(line) for line in (cache / "frames.jsonl").read_text().splitlines()]
    assert [r["stats"]["leaks"] for r in rows if "stats" in r] == [0, 0, 0, 0]


@pytest.mark.slow
def test_a_rigid_body_floats_and_playback_follows_it(bpy_scene, blender, tmp_path):
    """A Rigid Body cube dropped onto the water: the scene gets a
    [[rigid_body]] from the object, and at each baked frame the object sits
    where bodies/ has it (its centre of mass, its turn)."""
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain, fluid, torus = _liquid_scene(bpy, cache, frames=3)
    bpy.data.objects.remove(torus)
    crate = _box(bpy, "Crate", (0.35, 0.05, 0.25), (0.55, 0.25, 0.35))
    crate.weir.role = "RIGID_BODY"
    crate.weir.density, crate.weir.friction = 400.0, 0.3
    bpy.context.view_layer.objects.active = domain
    states = _bake(bpy, blender, domain)
    assert states[-1].status == "complete", domain.weir.bake_message
    scene = tomllib.loads((cache / "input" / "scene.toml").read_text())
    body = scene["rigid_body"][0]
    assert (body["name"], body["density"], body["friction"]) == ("Crate", 400.0, 0.3)
    manifest = read_manifest(cache)
    assert manifest["rigid_bodies"][0]["mass"] == pytest.approx(400.0 * 0.2 * 0.2 * 0.1,
                                                                rel=1e-6)
    np.testing.assert_allclose(manifest["rigid_bodies"][0]["centre_of_mass"],
                               [0.45, 0.15, 0.3], atol=1e-6)
    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
        record = json.loads((cache / "bodies" / f"frame_{frame:04d}.json").read_text())
        cached = record["bodies"][0]
        np.testing.assert_allclose(list(crate.matrix_world.translation), cached["position"],
                                   atol=1e-5)
        w, x, y, z = cached["quaternion"]
        np.testing.assert_allclose(list(crate.matrix_world.to_quaternion()), [w, x, y, z],
                                   atol=1e-5)
    assert crate.matrix_world.translation.z < 0.3  # it fell
    bpy.context.scene.frame_set(0)  # before the bake: where it was put
    np.testing.assert_allclose(list(crate.matrix_world.translation), [0.45, 0.15, 0.3],
                               atol=1e-6)


@pytest.mark.slow
def test_an_inflow_fills_and_an_outflow_drains(bpy_scene, blender, tmp_path):
    """A circle facing down becomes a disc [[emitter]] of its area, on for
    the frames its Emitting switch is on; a closed cube Outflow becomes a
    [[sink]]; playback rebuilds the particles as the count changes, with
    their ids."""
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain = _box(bpy, "Tank", (0.0, 0.0, 0.0), (0.6, 0.3, 0.5))
    bpy.ops.mesh.primitive_circle_add(vertices=32, radius=0.06, fill_type="NGON",
                                      location=(0.15, 0.15, 0.25), rotation=(np.pi, 0.0, 0.0))
    tap = bpy.context.active_object
    tap.name, tap.weir.role, tap.weir.inflow_speed = "Tap", "INFLOW", 1.0
    for frame, on in ((0, True), (3, False)):
        tap.weir.inflow_on = on
        tap.keyframe_insert("weir.inflow_on", frame=frame)
    drain = _box(bpy, "Drain", (0.05, 0.05, 0.0), (0.25, 0.25, 0.08))
    drain.weir.role = "OUTFLOW"
    assert tap.hide_render and drain.hide_render
    s = domain.weir
    domain.weir.role = "DOMAIN"
    s.particle_radius, s.time_step, s.frame_start, s.frame_end = 0.01, 0.002, 1, 8
    s.cache_dir, s.threads = str(cache), 1
    bpy.context.view_layer.objects.active = domain
    states = _bake(bpy, blender, domain)
    assert states[-1].status == "complete", domain.weir.bake_message
    scene = tomllib.loads((cache / "input" / "scene.toml").read_text())
    [emitter] = scene["emitter"]
    area = 0.5 * 32 * 0.06 ** 2 * np.sin(2 * np.pi / 32)
    assert emitter["shape"] == "disc" and emitter["radius"] == pytest.approx(
        np.sqrt(area / np.pi), rel=1e-6)
    np.testing.assert_allclose(emitter["normal"], [0.0, 0.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(emitter["center"], [0.15, 0.15, 0.25], atol=1e-6)
    assert emitter["speed"] == 1.0 and emitter["stop"] == pytest.approx(3 / 25)
    assert "start" not in emitter
    assert scene["sink"] == [{"mesh": "outflow_Drain.obj"}]
    assert "fluid_mesh" not in scene
    rows = [json.loads(line)["stats"] for line in
            (cache / "frames.jsonl").read_text().splitlines()]
    assert all(r["emitted"] > 0 for r in rows[:3]) and all(r["emitted"] == 0 for r in rows[3:])
    assert sum(r["removed"] for r in rows) > 0
    counts = []
    for frame in (2, 8):
        bpy.context.scene.frame_set(frame)
        mesh = bpy.data.objects["Tank.particles"].data
        ply = PlyData.read(str(cache / f"frame_{frame:04d}.ply"))["vertex"]
        assert len(mesh.vertices) == len(ply["x"]) == rows[frame - 1]["particles"]
        ids = np.empty(len(mesh.vertices), dtype=np.int32)
        mesh.attributes["id"].data.foreach_get("value", ids)
        np.testing.assert_array_equal(ids, ply["id"])
        counts.append(len(ids))
    assert counts[0] != counts[1]


@pytest.mark.slow
def test_scene_units_become_metres_and_back(bpy_scene, blender, tmp_path):
    # In centimetres (unit scale 0.01) the same tank is 60 x 30 x 50 Blender units.
    bpy = bpy_scene
    bpy.context.scene.unit_settings.scale_length = 0.01
    try:
        cache = tmp_path / "cache"
        domain, fluid, torus = _liquid_scene(bpy, cache, frames=1)
        for obj in (domain, fluid, torus):
            obj.location *= 100.0
            obj.scale *= 100.0
        domain.weir.particle_radius = 2.5
        fluid.weir.initial_velocity = (50.0, 0.0, 0.0)
        assert _bake(bpy, blender, domain)[-1].status == "complete", domain.weir.bake_message
        scene = tomllib.loads((cache / "input" / "scene.toml").read_text())
        np.testing.assert_allclose(scene["container"]["max"], [0.6, 0.3, 0.5], atol=1e-6)
        assert scene["simulation"]["particle_radius"] == 0.025
        assert scene["fluid_mesh"][0]["velocity"] == [0.5, 0.0, 0.0]
        assert read_manifest(cache)["particles"] == 96
        bpy.context.scene.frame_set(1)
        ply = PlyData.read(str(cache / "frame_0001.ply"))["vertex"]
        mesh = bpy.data.objects["Tank.particles"].data
        np.testing.assert_allclose(_vertices(mesh)[:, 0], 100.0 * ply["x"], rtol=1e-6)
        np.testing.assert_allclose(_attribute(mesh, "velocity", 3)[:, 0], 100.0 * ply["vx"],
                                   rtol=1e-6)
    finally:
        bpy.context.scene.unit_settings.scale_length = 1.0


@pytest.mark.slow
def test_cancel_then_resume(bpy_scene, blender, tmp_path):
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain, _, _ = _liquid_scene(bpy, cache, frames=200)
    assert bpy.ops.weir.bake() == {"FINISHED"}
    end = time.monotonic() + BAKE_TIMEOUT
    while (state := blender.bake_control.poll(bpy.context, domain)).frame < 2:
        assert time.monotonic() < end
        time.sleep(0.05)
    # The panel's progress: frame, fraction and ETA as weir bake prints them.
    assert state.status == "running" and state.frames == 200 and state.eta
    assert domain.weir.bake_progress == pytest.approx(state.frame / 200)
    assert domain.weir.bake_message == f"frame {state.frame}/200, ETA {state.eta}"
    assert bpy.ops.weir.cancel() == {"FINISHED"}
    state = blender.bake_control.JOBS[domain.name].wait(timeout=60)
    assert state.status == "cancelled"
    blender.bake_control.poll(bpy.context, domain)
    assert domain.weir.bake_status == "cancelled"
    stopped = read_manifest(cache)
    done = max(stopped["frames"])
    assert stopped["status"] == "interrupted" and 2 <= done < 200

    domain.weir.frame_end = done + 2
    states = _bake(bpy, blender, domain, resume=True)
    assert states[-1].status == "complete", domain.weir.bake_message
    resumed = read_manifest(cache)
    assert resumed["status"] == "complete" and resumed["frames"] == list(range(1, done + 3))
    assert resumed["resumed"]


@pytest.mark.slow
def test_bad_setting_is_reported_and_breaks_nothing(bpy_scene, blender, tmp_path):
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain, fluid, _ = _liquid_scene(bpy, cache, frames=2)
    assert _bake(bpy, blender, domain)[-1].status == "complete"
    good = {p.name: p.read_bytes() for p in cache.glob("frame_*.ply")}

    # A time step longer than a frame (1/25 s): weir refuses the scene.
    domain.weir.time_step = 0.1
    state = _bake(bpy, blender, domain)[-1]
    assert state.status == "failed"
    assert domain.weir.bake_status == "failed"
    assert "time_step" in domain.weir.bake_message
    assert "longer than a frame" in domain.weir.bake_message
    # The operator that waits reports the same error in Blender.
    with pytest.raises(RuntimeError, match="longer than a frame"):
        bpy.ops.weir.bake(wait=True)
    assert not blender.bake_control.JOBS
    # The earlier cache is intact and still plays back.
    assert {p.name: p.read_bytes() for p in cache.glob("frame_*.ply")} == good
    assert read_manifest(cache)["status"] == "complete"
    bpy.context.scene.frame_set(2)
    assert len(bpy.data.objects["Tank.particles"].data.vertices) == 96

    # Errors found before anything starts: a relative cache in an unsaved file,
    # no fluid, then no domain.
    domain.weir.cache_dir = "//weir_cache"
    with pytest.raises(RuntimeError, match="not saved yet"):
        bpy.ops.weir.bake()
    domain.weir.cache_dir = str(cache)
    fluid.weir.role = "NONE"
    domain.weir.time_step = 0.002
    with pytest.raises(RuntimeError, match="no Fluid or Inflow object"):
        bpy.ops.weir.bake()
    domain.weir.role = "NONE"
    with pytest.raises(RuntimeError, match="no Domain object"):
        bpy.ops.weir.bake()
    assert not blender.bake_control.JOBS


def test_presets_set_the_properties_they_name(bpy_scene, blender, tmp_path):
    bpy = bpy_scene
    domain, _, _ = _liquid_scene(bpy, tmp_path / "cache")
    found = {(kind, name): path for kind, name, path
             in blender.presets.list_presets(blender.operators.preset_folders())}
    assert {("scenes", "dam_break"), ("scenes", "cbd"), ("materials", "honey"),
            ("materials", "water")} <= set(found)

    before_radius = domain.weir.particle_radius
    assert bpy.ops.weir.preset_apply(filepath=str(found["materials", "honey"])) == {"FINISHED"}
    assert domain.weir.kinematic_viscosity == pytest.approx(5e-3)
    assert domain.weir.rest_density == pytest.approx(1420.0)
    assert domain.weir.particle_radius == before_radius  # a material names no radius
    assert domain.weir.material_preset == "honey"

    assert bpy.ops.weir.preset_apply(filepath=str(found["scenes", "dam_break"])) == {"FINISHED"}
    assert domain.weir.particle_radius == pytest.approx(0.0125)
    assert domain.weir.time_step == pytest.approx(0.001)
    assert domain.weir.kinematic_viscosity == pytest.approx(1e-6)

    domain.weir.kinematic_viscosity, domain.weir.method = 2e-3, "ihmsen"
    assert bpy.ops.weir.preset_save(name="thick baseline", kind="scenes") == {"FINISHED"}
    saved = blender.operators.user_presets() / "scenes" / "thick baseline.toml"
    assert tomllib.loads(saved.read_text())["fluid"]["kinematic_viscosity"] \
        == pytest.approx(2e-3)
    names = {name for _, name, _ in
             blender.presets.list_presets(blender.operators.preset_folders())}
    assert "thick baseline" in names
    domain.weir.kinematic_viscosity, domain.weir.method = 1e-6, "nie"
    assert bpy.ops.weir.preset_apply(filepath=str(saved)) == {"FINISHED"}
    assert domain.weir.kinematic_viscosity == pytest.approx(2e-3)
    assert domain.weir.method == "ihmsen"

    # Presets are in metres; a scene in centimetres (unit scale 0.01) shows
    # the radius in its own units, and saves it back in metres.
    bpy.context.scene.unit_settings.scale_length = 0.01
    try:
        assert bpy.ops.weir.preset_apply(filepath=str(found["scenes", "dam_break"])) == {"FINISHED"}
        assert domain.weir.particle_radius == pytest.approx(1.25)
        assert bpy.ops.weir.preset_save(name="in cm", kind="scenes") == {"FINISHED"}
        saved = tomllib.loads((blender.operators.user_presets() / "scenes" / "in cm.toml")
                              .read_text())
        assert saved["simulation"]["particle_radius"] == pytest.approx(0.0125)
    finally:
        bpy.context.scene.unit_settings.scale_length = 1.0

    with pytest.raises(RuntimeError, match="preset name"):
        bpy.ops.weir.preset_save(name="../escape", kind="scenes")


@pytest.mark.slow
def test_cycles_cpu_render_shows_the_liquid(bpy_scene, blender, tmp_path):
    bpy = bpy_scene
    cache = tmp_path / "cache"
    domain, _, torus = _liquid_scene(bpy, cache, frames=2)
    assert _bake(bpy, blender, domain)[-1].status == "complete"
    scene = bpy.context.scene
    scene.frame_set(2)
    assert not bpy.data.objects["Tank.particles"].hide_render and domain.hide_render

    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.location = (0.3, -1.1, 0.45)
    camera.rotation_euler = (np.radians(75), 0.0, 0.0)
    scene.camera = camera
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    scene.collection.objects.link(sun)
    sun.rotation_euler = (np.radians(40), 0.0, np.radians(20))
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 8
    scene.render.resolution_x, scene.render.resolution_y = 96, 72
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(tmp_path / "render.png")
    start = time.monotonic()
    bpy.ops.render.render(write_still=True)
    seconds = time.monotonic() - start

    image = bpy.data.images.load(str(tmp_path / "render.png"))
    pixels = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(-1, 4)[:, :3]
    # The background and the obstacle are grey; the liquid's material is blue.
    liquid = (rgb[:, 2] - rgb[:, 0]) > 0.1
    print(f"render {seconds:.1f} s, liquid pixels {liquid.mean():.3%}")
    assert liquid.mean() > 0.01
    background = np.all(np.abs(rgb - rgb[0]) < 0.02, axis=1)
    assert background.mean() > 0.3

    # The same frame with an empty cache folder shows no liquid and no blue pixels.
    domain.weir.cache_dir = str(tmp_path / "empty")
    scene.frame_set(2)
    assert bpy.data.objects["Tank.particles"].hide_render
    scene.render.filepath = str(tmp_path / "empty.png")
    bpy.ops.render.render(write_still=True)
    empty = bpy.data.images.load(str(tmp_path / "empty.png"))
    empty.pixels.foreach_get(pixels)
    rgb = pixels.reshape(-1, 4)[:, :3]
    blue = ((rgb[:, 2] - rgb[:, 0]) > 0.1).mean()
    print(f"without the cache: blue pixels {blue:.3%}")
    assert blue < 0.001


HEADLESS = f"""
import sys
import bpy
import addon_utils
addon_utils.enable({MODULE!r}, default_set=True)
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
import {MODULE}.headless as headless
headless.main()
"""


@pytest.mark.slow
def test_headless_bake_of_a_blend_file(bpy_scene, blender, tmp_path):
    bpy = bpy_scene
    domain, _, _ = _liquid_scene(bpy, tmp_path / "unused", frames=2)
    domain.weir.cache_dir = "//farm_cache"  # relative to the .blend, as artists set it
    blend = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    env = dict(os.environ, BLENDER_USER_RESOURCES=os.environ["BLENDER_USER_RESOURCES"])
    result = subprocess.run([sys.executable, "-c", HEADLESS, str(blend)], env=env,
                            capture_output=True, text=True, timeout=BAKE_TIMEOUT)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Tank: frame 2/2" in result.stdout
    cache = tmp_path / "farm_cache"
    assert read_manifest(cache)["status"] == "complete"
    assert sorted(p.name for p in cache.glob("frame_*.ply")) == ["frame_0001.ply",
                                                                "frame_0002.ply"]

    # A domain whose setting weir refuses exits 1 with weir's message on stderr.
    domain.weir.time_step = 0.1
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    result = subprocess.run([sys.executable, "-c", HEADLESS, str(blend)], env=env,
                            capture_output=True, text=True, timeout=BAKE_TIMEOUT)
    assert result.returncode == 1
    assert "weir: error:" in result.stderr and "longer than a frame" in result.stderr


def _addon_module(name: str):
    """A bpy-free module of the add-on, imported from its file (no Blender
    needed): a package of the add-on's folder whose ``__init__`` (which
    registers with Blender) is not run, so that relative imports resolve."""
    package = "weir_liquid_without_blender"
    if package not in sys.modules:
        module = types.ModuleType(package)
        module.__path__ = [str(ROOT / "addon" / "weir_liquid")]
        sys.modules[package] = module
    return importlib.import_module(f"{package}.{name}")


@pytest.mark.parametrize("suffix", [".ply", ".obj"])
def test_cache_reader_reads_what_weir_writes(tmp_path, suffix):
    from weir import ply, vdb

    cache = _addon_module("cache")
    rng = np.random.default_rng(3)
    positions = rng.uniform(0.0, 0.2, (300, 3))
    velocities = rng.normal(0.0, 1.0, (300, 3))
    density = rng.uniform(900.0, 1100.0, 300)
    frame = tmp_path / "frame_0001.ply"
    ply.write_ply(frame, ply.particle_vertices(positions.T, velocities.T, density,
                                               np.zeros(300), np.arange(300)))
    vertices, faces = cache.read_ply(frame)
    assert faces is None
    np.testing.assert_array_equal(vertices["x"], positions[:, 0].astype(np.float32))
    np.testing.assert_array_equal(vertices["density"], density.astype(np.float32))
    np.testing.assert_array_equal(vertices["id"], np.arange(300))

    surface = tmp_path / f"surface{suffix}"
    vdb.write_surface_mesh(surface, positions.astype(np.float32),
                           velocities.astype(np.float32), 0.025, 0.0125)
    import trimesh

    expected = trimesh.load(str(surface), force="mesh", process=False)
    if suffix == ".ply":
        vertices, faces = cache.read_ply(surface)
        points = np.column_stack([vertices["x"], vertices["y"], vertices["z"]])
        assert {"vx", "vy", "vz"} <= set(vertices)
    else:
        points, faces = cache.read_obj(surface)
    assert len(faces) == len(expected.faces) > 100
    np.testing.assert_allclose(points, expected.vertices, atol=1e-6)
    np.testing.assert_array_equal(faces, expected.faces)


def test_cache_reader_reads_the_record_weir_writes(tmp_path, scene_dict, write_scene):
    # The add-on reads a bake's manifest and frame lines with weir.manifest's
    # own code (a link), and reads them again when the bake has moved on.
    from weir.bake import bake
    from weir.scene import load_scene

    cache = _addon_module("cache")
    scene = load_scene(write_scene(scene_dict))
    out = tmp_path / "bake"
    assert cache.read_manifest(out) is None
    bake(scene, out, frames=2, threads=1, progress=False)
    first = cache.read_manifest(out)
    assert first["frames"] == [1, 2] and first == read_manifest(out)
    assert cache.frame_files(first, 2) == {"particles": "frame_0002.ply"}
    bake(scene, out, frames=3, threads=1, progress=False, resume=True)
    assert cache.read_manifest(out)["frames"] == [1, 2, 3]
    (out / "manifest.json").write_text("{nope")
    with pytest.raises(cache.CacheError, match="manifest.json"):
        cache.read_manifest(out)


def test_the_bake_job_shows_what_the_set_up_is_doing():
    job = _addon_module("job")
    script = ("import sys, time; print('weir: setting up 9 fluid particles, about 1 MB of memory',"
              " file=sys.stderr, flush=True); time.sleep(30)")
    bake = job.BakeJob([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 20
        state = bake.poll()
        while not state.message and time.monotonic() < deadline:
            time.sleep(0.05)
            state = bake.poll()
        assert state.status == "running" and state.frames == 0
        assert state.message == "setting up 9 fluid particles, about 1 MB of memory"
    finally:
        bake.kill()
