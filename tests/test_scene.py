"""Scene files: defaults, particle lattices, and a clear error for each bad scene.

Every bad scene is run through ``weir bake`` (``cli.main``) to check that it
exits with status 2, prints one line naming the file and the key, and writes
nothing.
"""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import ROOT, SMALL_SCENE_PARTICLES
from weir import cli
from weir import assemble
from weir.core import lattice_mass
from weir.scene import (Fluid, FluidMesh, Obstacle, Output, Scene, SceneError, Simulation,
                        load_scene, parse_scene)

DAM_BREAK = ROOT / "presets" / "scenes" / "dam_break.toml"


def bake_error(path: Path, tmp_path: Path, capsys) -> str:
    """Run ``weir bake path``; assert it fails cleanly and writes nothing; return stderr."""
    out = tmp_path / "out"
    status = cli.main(["bake", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2, err
    assert not out.exists()
    assert err.startswith("weir: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err


def _set(table: str, key: str, value):
    def change(d):
        d.setdefault(table, {})[key] = value
    return change


def _rename(table: str, old: str, new: str):
    def change(d):
        t = d[table][0] if isinstance(d[table], list) else d[table]
        t[new] = t.pop(old)
    return change


def _box(key: str, value, index: int = 0):
    def change(d):
        d["fluid_box"][index][key] = value
    return change


def _add_box(lo, hi):
    def change(d):
        d["fluid_box"].append({"min": lo, "max": hi})
    return change


def _move_table(old: str, new: str):
    def change(d):
        d[new] = d.pop(old)
    return change


def _delete(table: str):
    def change(d):
        del d[table]
    return change


def _obstacle(**keys):
    def change(d):
        d["obstacle"] = [keys]
    return change


BAD_SCENES = {
    "typo key": (_rename("simulation", "particle_radius", "particle_radious"),
                 ["[simulation] unknown key 'particle_radious'",
                  "did you mean 'particle_radius'?"]),
    "typo key in box": (_rename("fluid_box", "max", "maximum"),
                        ["[[fluid_box]] #1 unknown key 'maximum'", "did you mean 'max'?"]),
    "unknown key without match": (_set("fluid", "colour", "blue"),
                                  ["[fluid] unknown key 'colour'", "valid: 'rest_density'"]),
    "typo table": (_move_table("simulation", "simulaton"),
                   ["unknown table [simulaton]", "did you mean [simulation]?"]),
    "typo array table": (_move_table("fluid_box", "fluid_boxes"),
                         ["unknown table [fluid_boxes]", "did you mean [[fluid_box]]?"]),
    "top-level key": (lambda d: d.update(frames=3),
                      ["unknown top-level key 'frames'", "did you mean [simulation] frames?"]),
    "single box table": (lambda d: d.update(fluid_box=d["fluid_box"][0]),
                         ["[fluid_box] must be an array of tables", "[[fluid_box]]"]),
    "array simulation": (lambda d: d.update(simulation=[d["simulation"]]),
                         ["[simulation] is a single table"]),
    "string for number": (_set("simulation", "particle_radius", "0.025"),
                          ["[simulation] particle_radius: expected a number",
                           'the string "0.025"']),
    "bool for number": (_set("simulation", "time_step", True),
                        ["[simulation] time_step: expected a number", "the boolean true"]),
    "float for integer": (_set("simulation", "frames", 2.5),
                          ["[simulation] frames: expected an integer, got 2.5"]),
    "number for bool": (_set("output", "vdb", 1),
                        ["[output] vdb: expected true or false"]),
    "replaced clamp key": (_set("simulation", "clamp_pressure", True),
                           ['[simulation] clamp_pressure is no longer a key: use '
                            'free_surface = "clamp"']),
    "short vector": (_set("simulation", "gravity", [0.0, -9.81]),
                     ["[simulation] gravity: expected a list of 3 numbers"]),
    "nan": (_set("simulation", "particle_radius", math.nan),
            ["particle_radius: expected a finite number"]),
    # issue 15, bug 3: finite in TOML but beyond float32 or sense, these crashed the core
    "time step 1e-20": (_set("simulation", "time_step", 1e-20),
                        ["[simulation] time_step = 1e-20: must be between 1e-6 and 1 s"]),
    "rest density 1e39": (_set("fluid", "rest_density", 1e39),
                          ["[fluid] rest_density = 1e+39: must be between 1 and 100000 kg/m^3"]),
    "rest density 1e-39": (_set("fluid", "rest_density", 1e-39),
                           ["rest_density = 1e-39: must be between 1 and 100000 kg/m^3"]),
    "mass 1e39": (_set("fluid", "mass", 1e39), ["[fluid] mass = 1e+39: must be 0 or between"]),
    "surface tension 1e39": (_set("simulation", "surface_tension", 1e39),
                             ["surface_tension = 1e+39: must be between 0 and 10000"]),
    "gravity 1e39": (_set("simulation", "gravity", [0.0, 0.0, 1e39]),
                     ["[simulation] gravity = [0.0, 0.0, 1e+39]: must be within 1000 m/s^2 of 0 "
                      "on every axis"]),
    "velocity 1e39": (_box("velocity", [1e39, 0.0, 0.0]),
                      ["[[fluid_box]] #1 velocity = [1e+39, 0.0, 0.0]: must be within 1000 m/s"]),
    "translation 1e300": (_obstacle(shape="sphere", translation=[1e300, 0.0, 0.0]),
                          ["translation = [1e+300, 0.0, 0.0]: must be within 100000 m of 0"]),
    "rotation 1e300": (_obstacle(shape="sphere", rotation=[1e300, 0.0, 0.0]),
                       ["[[obstacle]] #1 rotation = [1e+300, 0.0, 0.0]: must be within 36000 "
                        "degrees of 0 on every axis"]),
    "scale 1e300": (_obstacle(shape="sphere", scale=1e300),
                    ["[[obstacle]] #1 scale = 1e+300: must be between 1e-06 and 100000 on "
                     "every axis"]),
    # it blamed the mesh file: "degenerate, its faces have no area"
    "scale 1e-300": (_obstacle(shape="sphere", scale=1e-300),
                     ["[[obstacle]] #1 scale = 1e-300: must be between 1e-06 and 100000"]),
    "frames 2^63": (_set("simulation", "frames", 2**63 - 1),
                    ["frames = 9223372036854775807: must be between 1 and 1e7"]),
    "nan in a vector": (_set("simulation", "gravity", [math.nan, 0.0, -9.81]),
                        ["[simulation] gravity: expected a list of 3 finite numbers"]),
    "inf in a scale": (_obstacle(shape="sphere", scale=[1.0, math.inf, 1.0]),
                       ["scale: expected a finite number or a list of 3 finite numbers"]),
    "negative radius": (_set("simulation", "particle_radius", -0.025),
                        ["[simulation] particle_radius = -0.025: must be between 0.0001 and 10 m"]),
    "zero radius": (_set("simulation", "particle_radius", 0), ["particle_radius = 0: must be between 0.0001 and 10 m"]),
    "zero time step": (_set("simulation", "time_step", 0.0), ["time_step = 0.0: must be between 1e-6 and 1 s"]),
    "zero fps": (_set("simulation", "fps", 0), ["fps = 0: must be between 0.01 and 1000"]),
    "zero frames": (_set("simulation", "frames", 0), ["frames = 0: must be between 1 and 1e7"]),
    "zero density error": (_set("simulation", "density_error", 0.0),
                           ["density_error = 0.0: must be > 0 and < 1"]),
    "density error 1": (_set("simulation", "density_error", 1),
                        ["density_error = 1: must be > 0 and < 1"]),
    "zero min iterations": (_set("simulation", "min_iterations", 0),
                            ["min_iterations = 0: must be between 1 and 10000"]),
    "max below min": (lambda d: d["simulation"].update(min_iterations=5, max_iterations=4),
                      ["[simulation] max_iterations = 4 is less than min_iterations = 5"]),
    "negative threads": (_set("simulation", "threads", -1), ["threads = -1: must be >= 0"]),
    "bad method": (_set("simulation", "method", "akinci"),
                   ['method = "akinci": must be one of "nie", "ihmsen"']),
    "no step per frame": (lambda d: d["simulation"].update(time_step=0.1, fps=25),
                          ["time_step = 0.1 s is longer than a frame",
                           "set time_step to at most 0.04 s"]),
    "one and a half frames": (lambda d: d["simulation"].update(time_step=0.06, fps=25),
                              ["time_step = 0.06 s is longer than a frame (1/fps = 0.04 s"]),
    "zero rest density": (_set("fluid", "rest_density", 0),
                          ["[fluid] rest_density = 0: must be between 1 and 100000 kg/m^3"]),
    "negative viscosity": (_set("fluid", "kinematic_viscosity", -0.1),
                           ["[fluid] kinematic_viscosity = -0.1: must be between 0 and 1"]),
    "viscosity above 1": (_set("fluid", "kinematic_viscosity", 1.5),
                          ["kinematic_viscosity = 1.5: must be between 0 and 1"]),
    "the old viscosity": (_set("fluid", "viscosity", 0.01),
                          ["[fluid] viscosity is no longer a key: use kinematic_viscosity in "
                           "m^2/s (water 1e-6", "is now xsph"]),
    "xsph above 1000": (_set("fluid", "xsph", 1500.0),
                        ["[fluid] xsph = 1500.0: must be between 0 and 1000 1/s"]),
    "xsph beyond a step": (_set("fluid", "xsph", 900.0),
                           ["[fluid] xsph = 900 1/s would smooth more than a particle's whole "
                            "velocity in a step of 0.002 s (time_step, the first step); set xsph "
                            "to at most 500 1/s or time_step to at most 0.00111 s"]),
    "negative mass": (_set("fluid", "mass", -1.0), ["[fluid] mass = -1.0: must be 0 or between 1e-12 and 1e6 kg"]),
    "flat container": (lambda d: d["container"].update(max=[0.6, 0.3, 0.0]),
                       ["[container] min = [0.0, 0.0, 0.0] must be below max", "(not on z)"]),
    "missing container": (_delete("container"), ["missing table [container]"]),
    "no fluid": (_delete("fluid_box"), ["the scene has no fluid", "[[fluid_box]]"]),
    "missing box key": (lambda d: d["fluid_box"][0].pop("max"),
                        ["[[fluid_box]] #1 is missing the key 'max'"]),
    "inverted box": (_box("max", [0.3, 0.0, 0.4]), ["[[fluid_box]] #1 min", "(not on y)"]),
    "box outside": (_add_box([0.4, 0.0, 0.0], [0.7, 0.3, 0.2]),
                    ["[[fluid_box]] #2", "is not inside the container", "along x"]),
    "thin box": (_add_box([0.4, 0.0, 0.0], [0.44, 0.3, 0.2]),
                 ["[[fluid_box]] #2 is 0.04 m thick along x", "spacing", "no particles"]),
    "overlapping boxes": (_add_box([0.2, 0.0, 0.0], [0.5, 0.3, 0.2]),
                          ["[[fluid_box]] #1 and [[fluid_box]] #2 overlap"]),
    "bad sampling": (lambda d: d.update(obstacle=[{"mesh": "bunny.obj", "sampling": "grid"}]),
                     ['[[obstacle]] #1 sampling = "grid": must be one of']),
    "missing mesh": (lambda d: d.update(obstacle=[{"mesh": "bunny.obj"}]),
                     ['[[obstacle]] #1 mesh "bunny.obj": file not found']),
    "mesh is a folder": (lambda d: d.update(obstacle=[{"mesh": "."}]),
                         ['[[obstacle]] #1 mesh ".": ', "is a folder, not a mesh file"]),
    "fluid mesh is a folder": (lambda d: d.update(fluid_mesh=[{"mesh": "."}]),
                               ['[[fluid_mesh]] #1 mesh ".": ', "is a folder, not a mesh file"]),
    "voxel too coarse": (_set("output", "voxel_size", 1.0),
                         ["[output] voxel_size: voxel size 1 m is too coarse for particle radius "
                          "0.025 m: use 0.00313 to 0.0333 m (r / 8 to 4/3 r)"]),
    "bad output": (_set("output", "particles", "yes"),
                   ["[output] particles: expected true or false"]),
    "mesh and shape": (_obstacle(mesh="bunny.obj", shape="sphere"),
                       ['[[obstacle]] #1 has both mesh = "bunny.obj" and shape = "sphere"',
                        "give one of them"]),
    "neither mesh nor shape": (_obstacle(scale=2.0),
                               ["[[obstacle]] #1 needs a mesh file", 'shape = one of "sphere"']),
    "unknown shape": (_obstacle(shape="tours"),
                      ['[[obstacle]] #1 shape = "tours": unknown shape (did you mean "torus"?)',
                       '"letters", "creature", "island"']),
    "shape far from any": (_obstacle(shape="teapot"),
                           ['shape = "teapot": unknown shape; the built-in shapes are "sphere"']),
    "blank text": (_obstacle(shape="letters", text=" "),
                   ['[[obstacle]] #1 text = " ": must contain at least one visible character']),
    "negative spacing": (_obstacle(shape="plate", spacing=-0.01),
                         ["[[obstacle]] #1 spacing = -0.01: must be >= 0"]),
    "float seed": (_obstacle(shape="plate", seed=1.5),
                   ["[[obstacle]] #1 seed: expected an integer, got 1.5"]),
    "negative seed": (_obstacle(shape="plate", seed=-1), ["seed = -1: must be >= 0"]),
    "shape typo key": (_obstacle(shape="plate", shapes="box"),
                       ["[[obstacle]] #1 unknown key 'shapes'", "did you mean 'shape'?"]),
    "negative surface tension": (_set("simulation", "surface_tension", -0.1),
                                 ["[simulation] surface_tension = -0.1: must be between 0 and 10000"]),
    "friction above 1": (_set("simulation", "friction", 1.5),
                         ["[simulation] friction = 1.5: must be between 0 and 1"]),
    "replaced corrected kernel key": (_set("simulation", "corrected_kernel", True),
                                      ['[simulation] corrected_kernel is no longer a key: use '
                                       'free_surface = "corrected_kernel"']),
    "unknown free surface": (_set("simulation", "free_surface", "clamped"),
                             ['[simulation] free_surface = "clamped": must be one of '
                              '"corrected_kernel", "clamp", "none"']),
    "p99 above 1": (_set("simulation", "density_error_p99", 1.5),
                    ["[simulation] density_error_p99 = 1.5: must be > 0 and < 1"]),
}


@pytest.mark.parametrize("change, expected", BAD_SCENES.values(), ids=BAD_SCENES.keys())
def test_bad_scene_gives_clear_error_and_writes_nothing(change, expected, scene_dict, write_scene,
                                                         tmp_path, capsys):
    change(scene_dict)
    path = write_scene(scene_dict, "dam.toml")
    err = bake_error(path, tmp_path, capsys)
    assert f"weir: error: {path}: " in err
    for text in expected:
        assert text in err


def test_bad_scene_raises_scene_error(scene_dict, write_scene):
    scene_dict["simulation"]["particle_radious"] = 0.01
    with pytest.raises(SceneError, match="did you mean 'particle_radius'"):
        load_scene(write_scene(scene_dict))


def test_missing_file(tmp_path, capsys):
    err = bake_error(tmp_path / "nothere.toml", tmp_path, capsys)
    assert "nothere.toml: scene file not found" in err


def test_folder_instead_of_file(tmp_path, capsys):
    (tmp_path / "scenes.toml").mkdir()
    assert "scenes.toml: is a folder, not a scene file" in bake_error(
        tmp_path / "scenes.toml", tmp_path, capsys)


def test_toml_syntax_error_names_the_line(write_scene, tmp_path, capsys):
    path = write_scene("[simulation]\nframes = 3\nparticle_radius = \n", "broken.toml")
    err = bake_error(path, tmp_path, capsys)
    assert "broken.toml: not a valid TOML file" in err
    assert "line 3" in err


def test_binary_file_is_not_toml(write_scene, tmp_path, capsys):
    path = write_scene(b"ply\nformat binary_little_endian 1.0\n\x00\xff\xfe\x80", "frame.ply")
    assert "frame.ply: not a TOML file" in bake_error(path, tmp_path, capsys)


def test_a_scene_saved_with_a_byte_order_mark_loads(scene_dict, write_scene):
    """Issue 15, finding 16: Notepad's UTF-8 with BOM was refused as invalid
    TOML at line 1."""
    plain = load_scene(write_scene(scene_dict))
    text = write_scene(scene_dict).read_text(encoding="utf-8")
    with_bom = load_scene(write_scene(b"\xef\xbb\xbf" + text.encode("utf-8"), "bom.toml"))
    assert with_bom.to_dict() == plain.to_dict()


def test_defaults(write_scene):
    path = write_scene({"container": {"min": [0, 0, 0], "max": [1, 0.5, 0.6]},
                        "fluid_box": [{"min": [0, 0, 0], "max": [0.3, 0.5, 0.5]}]})
    scene = load_scene(path)
    assert scene.simulation == Simulation()
    assert scene.fluid == Fluid()
    assert (scene.simulation.particle_radius, scene.simulation.time_step) == (0.0125, 0.001)
    assert (scene.simulation.fps, scene.simulation.frames) == (25, 50)
    assert scene.simulation.gravity == (0.0, 0.0, -9.81)
    assert scene.simulation.method == "nie"
    assert scene.output.particles is True
    assert scene.obstacles == ()
    assert scene.steps_per_frame == 40
    assert scene.frame_time == pytest.approx(0.04)
    assert scene.fluid_boxes[0].velocity == (0.0, 0.0, 0.0)
    assert scene.particle_count == 12 * 20 * 20
    assert scene.path == path and scene.source == path.read_text()


def test_integers_are_accepted_for_numbers(scene_dict, write_scene):
    scene_dict["fluid"] = {"rest_density": 998}
    scene = load_scene(write_scene(scene_dict))
    assert scene.fluid.rest_density == 998.0 and isinstance(scene.fluid.rest_density, float)
    assert scene.container.min == (0.0, 0.0, 0.0)


def test_default_scene():
    scene = load_scene(DAM_BREAK)
    assert scene.box_counts() == [(24, 24, 36)]
    assert scene.particle_count == 20_736
    assert scene.container.max == (1.6, 0.6, 1.0)
    assert scene.steps_per_frame == 40
    assert scene.simulation.frames * scene.frame_time == pytest.approx(2.0)
    assert scene.fluid.kinematic_viscosity == 1e-6 and scene.fluid.xsph == 10.0


def test_lattice_of_a_fluid_box(scene_dict, write_scene):
    scene = load_scene(write_scene(scene_dict))
    positions, velocities = assemble.fluid_particles(scene)
    assert positions.shape == velocities.shape == (SMALL_SCENE_PARTICLES, 3)
    assert positions.dtype == velocities.dtype == np.float64
    r, d = 0.025, 0.05
    for axis, count in enumerate((6, 6, 8)):
        layers = np.unique(positions[:, axis].round(9))
        np.testing.assert_allclose(layers, r + d * np.arange(count), atol=1e-12)
    assert np.unique(positions.round(9), axis=0).shape[0] == SMALL_SCENE_PARTICLES
    assert not velocities.any()


def test_lattice_count_survives_rounding(scene_dict, write_scene):
    # 0.7 - 0.4 = 0.29999999999999993: still 6 layers of spacing 0.05 m.
    scene_dict["container"]["max"] = [1.0, 0.3, 0.5]
    scene_dict["fluid_box"] = [{"min": [0.4, 0.0, 0.0], "max": [0.7, 0.3, 0.3]}]
    scene = load_scene(write_scene(scene_dict))
    assert scene.box_counts() == [(6, 6, 6)]
    assert assemble.fluid_particles(scene)[0].shape == (216, 3)


def test_boxes_keep_their_velocity(scene_dict, write_scene):
    scene_dict["fluid_box"].append({"min": [0.35, 0.0, 0.0], "max": [0.6, 0.3, 0.1],
                                    "velocity": [1.0, 0.0, -0.5]})
    scene = load_scene(write_scene(scene_dict))
    positions, velocities = assemble.fluid_particles(scene)
    assert scene.box_counts() == [(6, 6, 8), (5, 6, 2)]
    assert positions.shape[0] == scene.particle_count == SMALL_SCENE_PARTICLES + 60
    moving = positions[:, 0] > 0.35
    assert moving.sum() == 60
    np.testing.assert_array_equal(velocities[moving], [[1.0, 0.0, -0.5]] * 60)
    assert not velocities[~moving].any()


def test_touching_boxes_do_not_overlap(scene_dict, write_scene):
    scene_dict["fluid_box"].append({"min": [0.3, 0.0, 0.0], "max": [0.6, 0.3, 0.1]})
    positions, _ = assemble.fluid_particles(load_scene(write_scene(scene_dict)))
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() == pytest.approx(0.05)


def test_overrides_are_validated(scene_dict, write_scene):
    path = write_scene(scene_dict)
    scene = load_scene(path, overrides={"simulation": {"frames": 7}})
    assert scene.simulation.frames == 7
    assert scene.with_overrides({"simulation": {"threads": 1}}).simulation.threads == 1
    with pytest.raises(SceneError, match=r"\[simulation\] frames = -2: must be between 1 and 1e7"):
        scene.with_overrides({"simulation": {"frames": -2}})
    with pytest.raises(SceneError, match="unknown key 'frame'"):
        load_scene(path, overrides={"simulation": {"frame": 2}})


def test_to_dict_round_trips(scene_dict, write_scene):
    scene = load_scene(write_scene(scene_dict))
    again = parse_scene(scene.to_dict(), scene.path, scene.source)
    assert again == scene
    assert scene.to_dict()["simulation"]["particle_radius"] == 0.025
    assert scene.to_dict()["fluid"]["kinematic_viscosity"] == 1e-6


def test_obstacle_is_stored(scene_dict, write_scene, tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "bunny.obj").write_text("v 0 0 0\n")
    scene_dict["obstacle"] = [{"mesh": "meshes/bunny.obj", "scale": 2, "rotation": [0, 0, 90],
                               "sampling": "vertices"}]
    obstacle, = load_scene(write_scene(scene_dict)).obstacles
    assert obstacle.mesh == str((tmp_path / "meshes" / "bunny.obj").resolve())
    assert obstacle.scale == (2.0, 2.0, 2.0)
    assert obstacle.rotation == (0.0, 0.0, 90.0)
    assert obstacle.translation == (0.0, 0.0, 0.0)
    assert obstacle.sampling == "vertices"


def test_obstacle_scale_must_be_positive(scene_dict, write_scene, tmp_path):
    (tmp_path / "bunny.obj").write_text("v 0 0 0\n")
    scene_dict["obstacle"] = [{"mesh": "bunny.obj", "scale": [1, 0, 1]}]
    with pytest.raises(SceneError,
                       match=r"\[\[obstacle\]\] #1 scale = \[1, 0, 1\]: must be between 1e-06"):
        load_scene(write_scene(scene_dict))


def test_schema_rows_are_dataclass_fields():
    # Every table field carries its kind, so a new key is one new field.
    from weir.scene import TABLES
    for table in TABLES.values():
        for f in dataclasses.fields(table.cls):
            assert callable(f.metadata["kind"]), f.name
    assert set(TABLES) == {"simulation", "fluid", "container", "fluid_box", "obstacle", "output",
                           "fluid_mesh", "rigid_body", "emitter", "sink"}
    assert {f.name for f in dataclasses.fields(Scene)} >= {t.attr for t in TABLES.values()}


def test_solver_params(scene_dict, write_scene):
    scene_dict["fluid"] = {"mass": 0.002, "kinematic_viscosity": 0.005, "xsph": 0.1}
    p = assemble.solver_params(load_scene(write_scene(scene_dict)), threads=1)
    assert p.mass == 0.002 and p.particle_mass == 0.002
    assert p.viscosity == 0.005 and p.xsph == 0.1
    assert p.threads == 1
    assert p.box_max == (0.6, 0.3, 0.5)
    # the default: the mass at which the rest lattice reads rho0, rho0 d^3 within 3e-5
    mass = assemble.solver_params(load_scene(DAM_BREAK)).particle_mass
    assert mass == pytest.approx(lattice_mass(0.0125, 1000.0), rel=1e-12)
    assert mass == pytest.approx(0.015625, rel=3e-5)


def test_too_many_particles_for_memory_fails_fast(write_scene, tmp_path, capsys):
    # 1200^3 = 1.7e9 particles (~500 GB) in a container just around them:
    # refused before allocating.
    path = write_scene({
        "simulation": {"particle_radius": 1e-4},
        "container": {"min": [0, 0, 0], "max": [0.25, 0.25, 0.25]},
        "fluid_box": [{"min": [0, 0, 0], "max": [0.24, 0.24, 0.24]}],
    }, "huge.toml")
    start = time.perf_counter()
    err = bake_error(path, tmp_path, capsys)
    assert time.perf_counter() - start < 1.0
    assert "huge.toml: 1,728,000,000 particles need about" in err
    assert "GB is available" in err and "increase [simulation] particle_radius" in err


def test_a_container_too_large_for_memory_is_named(scene_dict, write_scene, tmp_path, capsys):
    """Issue 15, finding 12: a 1000 m container around 245 particles was
    blamed on the particles ("shrink the fluid boxes"); its grid is the cause."""
    scene_dict["container"]["max"] = [1000, 1000, 1000]
    err = bake_error(write_scene(scene_dict), tmp_path, capsys)
    assert "the container's grid (cells of 4 particle radii over [container] min to max) " \
           "needs about" in err
    assert "shrink [container] to the space the fluid can reach" in err


def test_more_particles_than_ids(write_scene, tmp_path, capsys):
    path = write_scene({
        "simulation": {"particle_radius": 1e-4},
        "container": {"min": [0, 0, 0], "max": [1, 1, 1]},
        "fluid_box": [{"min": [0, 0, 0], "max": [1, 1, 1]}],
    })
    assert "more than the 2,147,483,647 Weir supports" in bake_error(path, tmp_path, capsys)


def test_docs_example_scene_shows_the_defaults(tmp_path):
    doc = (ROOT / "docs" / "scene.md").read_text()
    section = doc[doc.index("# Scene files"):doc.index("## Ranges")]
    text = section.split("```toml\n")[1].split("```")[0]
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "bunny.obj").write_text("v 0 0 0\n")
    # A closed fluid mesh beside the example's fluid box, inside its container.
    trimesh.creation.box(bounds=[[0.5, 0.1, 0.1], [0.7, 0.3, 0.3]]).export(
        tmp_path / "meshes" / "blob.obj")
    (tmp_path / "readme.toml").write_text(text)
    scene = load_scene(tmp_path / "readme.toml")
    assert scene.simulation == Simulation() and scene.fluid == Fluid()
    assert scene.obstacles[0] == Obstacle(mesh=scene.obstacles[0].mesh)
    assert scene.fluid_meshes[0] == FluidMesh(mesh=scene.fluid_meshes[0].mesh)
    assert len(scene.mesh_fills()[0]) == 8 ** 3
    assert scene.output == Output()
    assert scene.steps_per_frame == 40


# Obstacles from built-in shapes, the boundary-method keys, resolutions, presets.

PAPER_SCENES = {  # name: (fluid, boundary particles, dt) of the paper's Table 1
    "cbd": (450_000, 8_000, 0.0012),
    "shock": (750_000, 44_000, 0.0005),
    "island": (1_000_000, 155_000, 0.0008),
}

PLAIN_SCENE = """
[simulation]
particle_radius = 0.025
time_step = 0.002
fps = 50
frames = 3

[container]
min = [0.0, 0.0, 0.0]
max = [0.6, 0.3, 0.5]

[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [0.3, 0.3, 0.4]
"""

RESOLUTION_SCENE = PLAIN_SCENE + """
[resolution.coarse]
particle_radius = 0.05
frames = 1

[resolution.fine]
particle_radius = 0.0125
time_step = 0.001
gravity = [0.0, 0.0, -1.62]
"""


def test_shape_obstacle_is_stored(scene_dict, write_scene):
    scene_dict["obstacle"] = [{"shape": "letters", "text": "CBD", "spacing": 0.01, "seed": 3,
                               "translation": [0.3, 0.15, 0.0]},
                              {"shape": "creature", "sampling": "random"}]
    scene = load_scene(write_scene(scene_dict))
    letters, creature = scene.obstacles
    assert (letters.mesh, letters.shape, letters.text) == (None, "letters", "CBD")
    assert (letters.spacing, letters.seed) == (0.01, 3)
    assert scene.boundary_spacing(letters) == 0.01
    assert (creature.text, creature.spacing, creature.seed) == ("SPH", 0.0, 0)
    assert scene.boundary_spacing(creature) == pytest.approx(0.0375)
    assert scene.boundary_spacing() == scene.boundary_spacing(None) == pytest.approx(0.0375)
    assert [f.name for f in dataclasses.fields(Obstacle)] == [
        "scale", "rotation", "translation", "mesh", "shape", "text", "sampling", "spacing", "seed",
        "keyframe", "mesh_sequence"]


def test_shape_obstacles_round_trip(scene_dict, write_scene):
    scene_dict["obstacle"] = [{"shape": "island", "scale": [2, 2, 1]}]
    scene = load_scene(write_scene(scene_dict))
    data = scene.to_dict()
    assert "mesh" not in data["obstacle"][0] and data["obstacle"][0]["shape"] == "island"
    assert parse_scene(data, scene.path, scene.source) == scene
    moved = scene.with_overrides({"simulation": {"frames": 2}})
    assert moved.obstacles == scene.obstacles and moved.simulation.frames == 2


def test_every_shape_name_is_accepted(scene_dict, write_scene):
    from weir.shapes import SHAPES
    scene_dict["obstacle"] = [{"shape": name} for name in SHAPES]
    assert [o.shape for o in load_scene(write_scene(scene_dict)).obstacles] == list(SHAPES)


def test_boundary_method_defaults():
    sim = Simulation()
    assert (sim.method, sim.free_surface, sim.surface_tension, sim.friction) == (
        "nie", "corrected_kernel", 0.0, 0.0)
    assert (sim.density_error, sim.density_error_p99) == (0.01, 0.01)


def test_solver_params_pass_the_boundary_keys(scene_dict, write_scene):
    scene_dict["simulation"].update(method="ihmsen", free_surface="clamp",
                                    surface_tension=0.5, friction=0.25)
    p = assemble.solver_params(load_scene(write_scene(scene_dict)))
    assert (p.method, p.free_surface, p.surface_tension, p.friction) == (
        "ihmsen", "clamp", 0.5, 0.25)
    c = p.to_c()
    assert (c.surface_tension, c.friction) == (0.5, 0.25)


def test_resolution_is_applied_before_overrides(write_scene):
    path = write_scene(RESOLUTION_SCENE)
    plain = load_scene(path)
    assert plain.simulation.particle_radius == 0.025 and plain.resolution is None
    assert set(plain.resolutions) == {"coarse", "fine"}
    coarse = load_scene(path, resolution="coarse")
    assert coarse.simulation.particle_radius == 0.05 and coarse.simulation.frames == 1
    assert coarse.simulation.time_step == 0.002  # not in the table: the file's value
    assert coarse.particle_count == 3 * 3 * 4 and coarse.resolution == "coarse"
    fine = load_scene(path, overrides={"simulation": {"time_step": 0.0005}}, resolution="fine")
    assert fine.simulation.particle_radius == 0.0125
    assert fine.simulation.gravity == (0.0, 0.0, -1.62)
    assert fine.simulation.time_step == 0.0005  # the override wins
    assert fine.with_overrides({"simulation": {"threads": 1}}).resolution == "fine"
    assert parse_scene(fine.to_dict(), fine.path).resolutions == fine.resolutions


def test_unknown_resolution_lists_those_available(write_scene):
    path = write_scene(RESOLUTION_SCENE)
    with pytest.raises(SceneError, match=r"no resolution 'coarser'.*did you mean 'coarse'\? "
                       r"available: 'coarse', 'fine'"):
        load_scene(path, resolution="coarser")
    with pytest.raises(SceneError, match=r"no resolution 'paper'.*available: 'coarse', 'fine'"):
        load_scene(path, resolution="paper")
    with pytest.raises(SceneError, match=r"no resolution 'paper': the scene has no "
                       r"\[resolution.NAME\] tables"):
        load_scene(DAM_BREAK, resolution="paper")


BAD_RESOLUTIONS = {
    "typo key": ("[resolution.paper]\nparticle_radious = 0.0125\n",
                 ["[resolution.paper] unknown key 'particle_radious'",
                  "did you mean 'particle_radius'?"]),
    "key of another table": ("[resolution.paper]\nxsph = 0.1\n",
                             ["[resolution.paper] unknown key 'xsph'",
                              "'xsph' belongs in [fluid]"]),
    "bad value": ("[resolution.paper]\ntime_step = -0.001\n",
                  ["[resolution.paper] time_step = -0.001: must be between 1e-6 and 1 s"]),
    "bad type": ("[resolution.paper]\nframes = 2.5\n",
                 ["[resolution.paper] frames: expected an integer, got 2.5"]),
    "not a table": ("[resolution]\npaper = 0.0125\n",
                    ["[resolution] must hold named tables", "[resolution.NAME]"]),
    "array": ("[[resolution]]\nparticle_radius = 0.0125\n",
              ["[resolution] must hold named tables"]),
    "typo table": ("[resolutions.paper]\nparticle_radius = 0.0125\n",
                   ["unknown table [resolutions]", "did you mean [resolution.NAME]?"]),
}


@pytest.mark.parametrize("table, expected", BAD_RESOLUTIONS.values(), ids=BAD_RESOLUTIONS.keys())
def test_bad_resolution_table(table, expected, write_scene, tmp_path, capsys):
    # Every resolution table is checked, whether it is applied or not.
    path = write_scene(PLAIN_SCENE + table, "res.toml")
    err = bake_error(path, tmp_path, capsys)
    assert f"weir: error: {path}: " in err
    for text in expected:
        assert text in err


def test_resolution_that_breaks_a_cross_check(write_scene):
    path = write_scene(RESOLUTION_SCENE + "[resolution.slow]\ntime_step = 0.05\n")
    assert load_scene(path).simulation.time_step == 0.002
    with pytest.raises(SceneError, match="time_step = 0.05 s is longer than a frame"):
        load_scene(path, resolution="slow")


def _placed(obstacle: Obstacle):
    """The obstacle's shape, scaled, rotated (XYZ Euler) and translated."""
    import trimesh
    from weir.shapes import make_shape
    mesh = make_shape(obstacle.shape, obstacle.text)
    mesh.apply_scale(obstacle.scale)
    mesh.apply_transform(trimesh.transformations.euler_matrix(
        *np.radians(obstacle.rotation), "sxyz"))
    mesh.apply_translation(obstacle.translation)
    return mesh


@pytest.mark.parametrize("name", PAPER_SCENES)
def test_paper_scene_preview_resolution(name):
    scene = load_scene(ROOT / "presets" / "scenes" / f"{name}.toml")
    assert scene.resolution is None and "paper" in scene.resolutions
    assert 15_000 <= scene.particle_count <= 40_000
    assert scene.simulation.method == "nie"
    # A preview bake: at most ~3000 steps, each particle moving well under a
    # spacing per step at 10 m/s.
    assert scene.simulation.frames * scene.steps_per_frame <= 3000
    assert 10.0 * scene.simulation.time_step < 0.3 * scene.spacing
    text = scene.source
    assert f"{scene.particle_count:,} fluid" in text  # the count stated in the comments


@pytest.mark.parametrize("name", PAPER_SCENES)
def test_paper_scene_paper_resolution(name):
    fluid, boundary, dt = PAPER_SCENES[name]
    scene = load_scene(ROOT / "presets" / "scenes" / f"{name}.toml", resolution="paper")
    assert scene.resolution == "paper"
    assert scene.simulation.particle_radius == 0.0125
    assert scene.simulation.time_step == dt
    assert scene.particle_count == pytest.approx(fluid, rel=0.1)
    assert f"{scene.particle_count:,} fluid" in scene.source
    obstacle, = scene.obstacles
    assert obstacle.spacing == 0.0 and scene.boundary_spacing(obstacle) == pytest.approx(0.75 * 0.025)
    # The geometry is the paper's: sampled evenly (hexagonal packing) at the
    # fluid spacing 2r its surface holds the paper's boundary count (Weir's
    # default spacing 1.5r places (4/3)^2 = 1.78 times as many).
    estimate = 2.0 / math.sqrt(3.0) * _placed(obstacle).area / scene.spacing ** 2
    assert estimate == pytest.approx(boundary, rel=0.1)


@pytest.mark.parametrize("name", PAPER_SCENES)
def test_paper_scene_obstacle_fits_and_is_clear_of_the_fluid(name):
    scene = load_scene(ROOT / "presets" / "scenes" / f"{name}.toml")
    mesh = _placed(scene.obstacles[0])
    lo, hi = mesh.bounds
    assert (lo >= np.asarray(scene.container.min) - 1e-9).all()
    assert (hi <= np.asarray(scene.container.max)).all()
    positions, _ = assemble.fluid_particles(scene)
    near = np.all((positions > lo - scene.spacing) & (positions < hi + scene.spacing), axis=1)
    if near.any():
        assert not mesh.contains(positions[near]).any()
        gap = mesh.nearest.on_surface(positions[near])[1].min()
        assert gap > 2 * scene.spacing


def test_docs_list_the_shapes_and_resolutions():
    from weir.shapes import SHAPES
    doc = (ROOT / "docs" / "scene.md").read_text()
    section = doc[doc.index("# Scene files"):doc.index("## Paper scenes")]
    for name in SHAPES:
        assert f'"{name}"' in section, name
    assert "[resolution." in section and "## Paper scenes" in doc


@pytest.mark.parametrize("time_step, fps, steps", [
    (0.001, 25, 40), (0.0005, 25, 80), (0.04, 25, 1),  # time_step divides the frame
    (0.0012, 25, 34), (0.002, 23.976, 21), (0.001, 29.97, 34)])
def test_frames_land_on_their_times(scene_dict, write_scene, time_step, fps, steps):
    """Issue 15 finding 10: a frame is the fewest steps of at most time_step
    that fill 1 / fps, so frame k is at k / fps (0.0012 s at 25 fps was 33
    steps, 0.0396 s a frame; 0.002 s at 23.976 fps drifted 0.7 % a frame)."""
    scene_dict["simulation"].update(time_step=time_step, fps=fps)
    scene = load_scene(write_scene(scene_dict))
    assert scene.steps_per_frame == steps
    assert scene.frame_time == pytest.approx(1.0 / fps, rel=1e-12)
    assert scene.step_time <= time_step
    if abs(steps * time_step * fps - 1.0) < 1e-9:
        assert scene.step_time == time_step  # the step the user wrote, bit for bit
    from weir import assemble
    assert assemble.solver_params(scene, threads=1).time_step == scene.step_time
