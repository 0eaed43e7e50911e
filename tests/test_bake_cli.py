"""``weir bake``: PLY frames, the manifest, progress, errors, Ctrl-C and blow-ups.

The command line runs in subprocesses (``python -m weir`` and the ``weir``
console script when it is installed) on small scenes of a few hundred
particles; frames are read back with ``plyfile``.
"""
from __future__ import annotations

import io
import re
import signal
import time
from pathlib import Path

import numpy as np
import plyfile
import pytest

from conftest import ROOT, SMALL_SCENE_PARTICLES, weir_command
from conftest import read_manifest as manifest
from weir.core import lattice_mass
from weir import __version__, cli
from weir.bake import bake
from weir.progress import Progress
from weir.stats import PHASES
from weir.ply import PARTICLE_DTYPE, particle_vertices, read_ply, write_ply
from weir.scene import load_scene

PROPERTIES = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"), ("vy", "<f4"),
              ("vz", "<f4"), ("density", "<f4"), ("pressure", "<f4"), ("id", "<i4")]
SCRIPT = Path(weir_command(script=True)[0])


def frame_names(out: Path) -> list[str]:
    return sorted(p.name for p in out.glob("frame_*.ply"))



def check_frame(path: Path, n: int, box_max=(0.6, 0.3, 0.5)) -> plyfile.PlyData:
    """Read a frame with plyfile and check its layout, ids and positions."""
    ply = plyfile.PlyData.read(str(path))
    assert not ply.text and ply.byte_order == "<"
    assert [e.name for e in ply.elements] == ["vertex"]
    data = ply["vertex"].data
    assert [(name, data.dtype[name].str) for name in data.dtype.names] == PROPERTIES
    assert [p.name for p in ply["vertex"].properties] == [name for name, _ in PROPERTIES]
    assert len(data) == n
    np.testing.assert_array_equal(np.sort(data["id"]), np.arange(n))
    xyz = np.stack([data["x"], data["y"], data["z"]], axis=1)
    assert np.isfinite(xyz).all()
    assert (xyz >= -1e-5).all() and (xyz <= np.asarray(box_max) + 1e-5).all()
    return ply


def assert_no_temp_files(out: Path) -> None:
    assert sorted(p.name for p in out.glob(".*")) == []


def one_error_line(result) -> str:
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("weir: error: ")
    return lines[0]


@pytest.mark.parametrize("script", [False, True], ids=["python -m weir", "weir script"])
def test_bake_writes_ply_frames(script, scene_dict, write_scene, run_weir, tmp_path):
    if script and not SCRIPT.exists():
        pytest.skip(f"console script not installed at {SCRIPT}")
    path = write_scene(scene_dict)
    out = tmp_path / "bake"
    result = run_weir("bake", path, "--out", out, script=script)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert frame_names(out) == ["frame_0001.ply", "frame_0002.ply", "frame_0003.ply"]
    assert_no_temp_files(out)
    for name in frame_names(out):
        ply = check_frame(out / name, SMALL_SCENE_PARTICLES)
        ours = read_ply(out / name)
        assert list(ours) == [name for name, _ in PROPERTIES]
        for key, values in ours.items():
            np.testing.assert_array_equal(values, ply["vertex"].data[key])
    first, last = read_ply(out / "frame_0001.ply"), read_ply(out / "frame_0003.ply")
    assert np.mean(last["z"]) < np.mean(first["z"])  # the column starts to fall


def test_manifest(scene_dict, write_scene, run_weir, tmp_path):
    path = write_scene(scene_dict)
    out = tmp_path / "bake"
    assert run_weir("bake", path, "--out", out).returncode == 0
    m = manifest(out)
    assert m["weir_version"] == __version__
    assert m["status"] == "complete"
    assert m["scene"] == {"path": str(path.resolve()), "text": path.read_text()}
    assert m["parameters"]["simulation"]["particle_radius"] == 0.025
    assert m["parameters"]["simulation"]["density_error"] == 0.01  # a default
    assert m["parameters"]["fluid"] == {"rest_density": 1000.0, "kinematic_viscosity": 1e-6,
                                         "xsph": 10.0, "mass": 0.0}
    assert m["parameters"]["fluid_box"] == [{"min": [0.0, 0.0, 0.0], "max": [0.3, 0.3, 0.4],
                                             "velocity": [0.0, 0.0, 0.0]}]
    assert m["derived"]["particle_mass"] == pytest.approx(lattice_mass(0.025, 1000.0))
    assert m["derived"]["particle_mass"] == pytest.approx(1000 * 0.05**3, rel=1e-4)
    # adaptive steps, the default: the speed allowed goes with the step
    assert m["parameters"]["simulation"]["adaptive"] is True
    assert m["derived"]["max_speed_allowed"] is None and m["steps_per_frame"] is None
    fps = scene_dict["simulation"]["fps"]
    lo, hi = scene_dict["simulation"]["time_step"] / 64, 1 / fps
    assert m["adaptive"]["max_speed_allowed"] == pytest.approx([0.5 * 0.1 / hi, 0.5 * 0.1 / lo])
    assert m["particles"] == SMALL_SCENE_PARTICLES
    assert m["frames"] == [1, 2, 3] and m["frames_requested"] == 3
    assert m["files"] == frame_names(out)
    assert [s["frame"] for s in m["frame_stats"]] == [1, 2, 3]
    for s in m["frame_stats"]:
        assert s["steps"] * s["time_step_mean"] == pytest.approx(1 / fps, rel=1e-12)
        assert s["time_step_min"] >= lo and s["time_step_max"] <= hi
        assert 3 <= s["iterations_mean"] <= s["iterations_max"] <= 50
        assert 0 <= s["density_error_avg"] <= 0.05
        assert s["density_error_max"] >= s["density_error_avg"]
        assert 0 <= s["max_speed"] < 5 and s["wall_time"] > 0
        assert set(s["times"]) == set(PHASES) and all(t >= 0 for t in s["times"].values())


def test_frames_and_threads_override(scene_dict, write_scene, run_weir, tmp_path):
    scene_dict["simulation"]["frames"] = 50
    out = tmp_path / "bake"
    result = run_weir("bake", write_scene(scene_dict), "--out", out, "--frames", "2",
                      "--threads", "1")
    assert result.returncode == 0, result.stderr
    assert frame_names(out) == ["frame_0001.ply", "frame_0002.ply"]
    m = manifest(out)
    assert m["parameters"]["simulation"]["frames"] == 2
    assert m["parameters"]["simulation"]["threads"] == 1
    assert m["threads_used"] == 1


RESOLUTIONS = """
[resolution.coarse]
particle_radius = 0.05
frames = 1
"""


def test_resolution_option(scene_dict, write_scene, run_weir, tmp_path):
    path = write_scene(scene_dict)
    path.write_text(path.read_text() + RESOLUTIONS)
    out = tmp_path / "bake"
    result = run_weir("bake", path, "--out", out, "--resolution", "coarse", "--threads", "1")
    assert result.returncode == 0, result.stderr
    assert frame_names(out) == ["frame_0001.ply"]
    m = manifest(out)
    assert m["parameters"]["simulation"]["particle_radius"] == 0.05
    assert m["parameters"]["resolution"] == {"coarse": {"particle_radius": 0.05, "frames": 1}}
    check_frame(out / "frame_0001.ply", 3 * 3 * 4)
    # --frames still overrides what the resolution says.
    result = run_weir("bake", path, "--out", out, "--resolution", "coarse", "--frames", "2", "-q")
    assert result.returncode == 0, result.stderr
    assert frame_names(out) == ["frame_0001.ply", "frame_0002.ply"]
    bad = run_weir("bake", path, "--out", tmp_path / "none", "--resolution", "corse")
    assert bad.returncode == 2
    line = one_error_line(bad)
    assert "no resolution 'corse'" in line and "did you mean 'coarse'?" in line
    assert not (tmp_path / "none").exists()


def test_progress_is_one_line_per_frame_without_a_tty(scene_dict, write_scene, tmp_path, capsys):
    assert cli.main(["bake", str(write_scene(scene_dict)), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = err.splitlines()
    assert lines[0].startswith(f"weir: baking {SMALL_SCENE_PARTICLES} particles, 3 frames")
    assert [line.split(" |")[0] for line in lines[1:4]] == ["frame 1/3", "frame 2/3", "frame 3/3"]
    for part in ("steps/s", "| iter 3.", "| err ", "% avg ", "% p99 ", "| ETA 0:00:"):
        assert part in lines[1]
    assert lines[4].startswith("weir: baked 3 frames to ")
    assert len(lines) == 5


def test_quiet(scene_dict, write_scene, run_weir, tmp_path):
    result = run_weir("bake", write_scene(scene_dict), "--out", tmp_path / "o", "--quiet")
    assert result.returncode == 0 and result.stderr == "" and result.stdout == ""


def test_progress_redraws_one_line_on_a_tty():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    from weir.stats import FrameStats
    term = Terminal()
    progress = Progress(term)
    stats = FrameStats(1, 10, 3.5, 4, 0.004, 0.02, 1.0, 0.1, {}, density_error_p99=0.008)
    progress.frame(stats, 2, 10, 0.1, 0.5)
    progress.frame(stats, 2, 20, 0.2, 1.0)
    progress.close()
    text = term.getvalue()
    assert text.count("\r") == 2 and text.count("\n") == 1 and text.endswith("\n")
    assert "frame 1/2 | 100.0 steps/s | iter 3.5 | err 0.40% avg 0.80% p99 | ETA 0:00:00" in text


def test_bake_api(scene_dict, write_scene, tmp_path):
    scene = load_scene(write_scene(scene_dict))
    result = bake(scene, tmp_path / "api", frames=2, threads=1, progress=False)
    assert result.status == "complete" and result.frames == (1, 2)
    assert result.particles == SMALL_SCENE_PARTICLES
    fps = scene_dict["simulation"]["fps"]
    assert [s.steps * s.time_step_mean for s in result.stats] == pytest.approx([1 / fps] * 2)
    fixed = bake(scene.with_overrides({"simulation": {"adaptive": False}}), tmp_path / "fixed",
                 frames=2, threads=1, progress=False)
    assert [s.steps for s in fixed.stats] == [10, 10]
    assert result.out_dir == tmp_path / "api"
    assert frame_names(result.out_dir) == ["frame_0001.ply", "frame_0002.ply"]


def test_cancel_event_stops_the_bake(scene_dict, write_scene, tmp_path):
    import threading
    cancel = threading.Event()
    cancel.set()
    result = bake(load_scene(write_scene(scene_dict)), tmp_path / "c", progress=False,
                  cancel=cancel)
    assert result.status == "interrupted" and result.frames == ()
    assert manifest(tmp_path / "c")["status"] == "interrupted"
    assert frame_names(tmp_path / "c") == []


def test_rebake_replaces_old_frames(scene_dict, write_scene, run_weir, tmp_path):
    path, out = write_scene(scene_dict), tmp_path / "bake"
    assert run_weir("bake", path, "--out", out, "-q").returncode == 0
    (out / "notes.txt").write_text("mine")
    assert run_weir("bake", path, "--out", out, "-q", "--frames", "1").returncode == 0
    assert frame_names(out) == ["frame_0001.ply"]
    assert manifest(out)["frames"] == [1]
    assert (out / "notes.txt").read_text() == "mine"


def test_a_bake_into_the_scene_s_own_folder_deletes_nothing_of_the_user_s(
        scene_dict, write_scene, run_weir, tmp_path):
    """Issue 15, bug 1: a bake into proj/ deleted proj/mesh/ (the scene's own
    obstacle) and proj/state/notes.txt, though proj/ held no earlier bake."""
    import trimesh
    proj = tmp_path / "proj"
    (proj / "mesh").mkdir(parents=True)
    (proj / "state").mkdir()
    trimesh.creation.box(extents=[0.1, 0.1, 0.1]).export(proj / "mesh" / "cube.obj")
    (proj / "state" / "notes.txt").write_text("mine")
    scene_dict["obstacle"] = [{"mesh": "mesh/cube.obj", "translation": [0.45, 0.15, 0.05]}]
    scene_dict["simulation"]["frames"] = 2
    path = proj / "scene.toml"
    path.write_bytes(write_scene(scene_dict).read_bytes())
    for frames in ("2", "1"):  # a first bake, then one that replaces it
        result = run_weir("bake", path, "--out", proj, "-q", "--frames", frames)
        assert result.returncode == 0, result.stderr
        assert (proj / "mesh" / "cube.obj").is_file()
        assert (proj / "state" / "notes.txt").read_text() == "mine"
        assert path.is_file()
    assert frame_names(proj) == ["frame_0001.ply"]
    assert sorted(p.name for p in (proj / "state").iterdir()) == ["notes.txt", "state_0001.npz"]


@pytest.mark.parametrize("name,content", [
    ("frame_0001.ply", b"my own frame"), ("manifest.json", b'{"frames": [1]}'),
    ("state/state_0002.npz", b"mine"), ("mesh/frame_0001.ply", b"my mesh")])
def test_files_with_weir_s_names_that_weir_did_not_write_are_refused(
        scene_dict, write_scene, run_weir, tmp_path, name, content):
    out = tmp_path / "out"
    (out / name).parent.mkdir(parents=True, exist_ok=True)
    (out / name).write_bytes(content)
    result = run_weir("bake", write_scene(scene_dict), "--out", out, "--mesh")
    assert result.returncode == 2
    line, = result.stderr.strip().splitlines()
    assert line.startswith(f"weir: error: cannot bake into {out}: ")
    assert name in line or "not written by Weir" in line
    assert (out / name).read_bytes() == content
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()) == [name]


def test_no_particle_output(scene_dict, write_scene, tmp_path):
    """Issue 15, finding 20: a bake that writes no frames says so."""
    scene_dict["output"] = {"particles": False}
    with pytest.warns(UserWarning, match=r"\[output\] particles, vdb and mesh are all false: "
                      "the bake writes no frames"):
        result = bake(load_scene(write_scene(scene_dict)), tmp_path / "o", frames=2,
                      progress=False)
    assert result.frames == (1, 2) and frame_names(tmp_path / "o") == []
    assert manifest(tmp_path / "o")["files"] == []


CLI_ERRORS = {
    "missing scene": (["bake", "{tmp}/none.toml", "--out", "{out}"],
                      "none.toml: scene file not found"),
    "typo in scene": (["bake", "{typo}", "--out", "{out}"], "did you mean 'frames'?"),
    "negative frames": (["bake", "{scene}", "--out", "{out}", "--frames", "-1"],
                        "argument --frames: must be >= 1, got -1"),
    "zero frames": (["bake", "{scene}", "--out", "{out}", "--frames", "0"], "must be >= 1"),
    "text frames": (["bake", "{scene}", "--out", "{out}", "--frames", "ten"],
                    "argument --frames: expected an integer, got 'ten'"),
    "negative threads": (["bake", "{scene}", "--out", "{out}", "--threads", "-2"],
                         "argument --threads: must be >= 0"),
    "no --out": (["bake", "{scene}"], "the following arguments are required: --out"),
    "no command": ([], "the following arguments are required: COMMAND"),
    "unknown command": (["cook", "{scene}"], "invalid choice: 'cook'"),
    "unknown option": (["bake", "{scene}", "--out", "{out}", "--fps", "3"],
                       "unrecognized arguments"),
}


@pytest.mark.parametrize("args, expected", CLI_ERRORS.values(), ids=CLI_ERRORS.keys())
def test_cli_errors_are_one_line(args, expected, scene_dict, write_scene, run_weir, tmp_path):
    scene = write_scene(scene_dict)
    scene_dict["simulation"]["framse"] = scene_dict["simulation"].pop("frames")
    typo = write_scene(scene_dict, "typo.toml")
    out = tmp_path / "out"
    filled = [a.format(tmp=tmp_path, out=out, scene=scene, typo=typo) for a in args]
    result = run_weir(*filled)
    assert result.returncode == 2
    assert expected in one_error_line(result)
    assert not out.exists()


def test_fluid_inside_or_against_an_obstacle_is_left_out(scene_dict, write_scene, run_weir,
                                                         tmp_path):
    """A tank filled around a solid holds water around the solid: the fluid
    the scene places inside it, or closer than r to its surface, is left out."""
    # a sphere of radius 0.1 m (the built-in one has radius 0.5) in the fluid box
    scene_dict["obstacle"] = [{"shape": "sphere", "scale": [0.2, 0.2, 0.2],
                               "translation": [0.15, 0.15, 0.2]}]
    out = tmp_path / "out"
    result = run_weir("bake", write_scene(scene_dict), "--out", out)
    assert result.returncode == 0, result.stderr
    # the lattice points (spacing 0.05 m, offsets 0.025 m from the centre)
    # closer than 0.1 + r = 0.125 m: 8 at 0.043 m, 24 at 0.083 m, 24 at 0.109 m
    assert "(56 inside or against obstacles left out)" in result.stderr
    written = manifest(out)
    assert written["particles_carved"] == 56
    assert written["particles"] == SMALL_SCENE_PARTICLES - 56


def test_leaks_count_a_particle_that_went_in_and_out_within_a_frame(
        scene_dict, write_scene, tmp_path, monkeypatch):
    """A particle put into a solid for one step of frame 1 and back where it
    was the next step ends the frame outside, where it started: only a test
    of every step sees it. Frame 2 has no such particle."""
    from weir import core
    centre = np.array([0.15, 0.15, 0.2], dtype=np.float32)
    scene_dict["obstacle"] = [{"shape": "sphere", "scale": [0.2, 0.2, 0.2],
                               "translation": centre.tolist()}]
    real, calls, saved = core.Solver.step, [0], np.zeros(3, np.float32)

    def step(self):
        st = real(self)
        calls[0] += 1
        i = int(np.flatnonzero(self.ids == 0)[0])
        if calls[0] == 3:
            saved[:] = self.pos[:, i]
            self.pos[:, i] = centre
        elif calls[0] == 4:
            self.pos[:, i] = saved
        return st

    monkeypatch.setattr(core.Solver, "step", step)
    result = bake(load_scene(write_scene(scene_dict)), tmp_path / "out", frames=2, threads=1,
                  progress=False)
    assert result.status == "complete"
    assert [s.leaks for s in result.stats] == [1, 0]


def test_an_open_mesh_gets_one_warning_line(scene_dict, write_scene, run_weir, tmp_path):
    """A box without its top: one "weir: warning:" line that says what Weir
    does with it, not Python's warning with its file and line."""
    import trimesh
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5]).export(
        tmp_path / "cup.obj")
    scene_dict["obstacle"] = [{"mesh": "cup.obj", "translation": [0.45, 0.15, 0.05]}]
    scene_dict["simulation"]["frames"] = 1
    result = run_weir("bake", write_scene(scene_dict), "--out", tmp_path / "out")
    assert result.returncode == 0, result.stderr
    lines = [ln for ln in result.stderr.splitlines() if "watertight" in ln]
    assert len(lines) == 1 and lines[0].startswith("weir: warning: mesh file ")
    assert "is not watertight (open: 4 edges with one face): Weir treats it as a thin sheet, " \
           "fluid is kept off both sides of its surface" in lines[0]
    assert "UserWarning" not in result.stderr


def test_a_non_manifold_mesh_is_called_so(scene_dict, write_scene, run_weir, tmp_path):
    """Its warning said "open" for a closed box with a fin, whose one edge
    three faces share (found by a fresh-clone check of issue 15)."""
    import trimesh
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    v = box.vertices
    top = [i for i in range(len(v)) if v[i, 2] > 0 and v[i, 0] > 0]  # the box's edge at +x, +z
    fin = np.vstack([v, [[0.1, 0.0, 0.1]]])
    faces = np.vstack([box.faces, [[top[0], top[1], len(v)]], [[top[1], top[0], len(v)]]])
    trimesh.Trimesh(fin, faces, process=False).export(tmp_path / "fin.obj")
    scene_dict["obstacle"] = [{"mesh": "fin.obj", "translation": [0.45, 0.15, 0.1]}]
    scene_dict["simulation"]["frames"] = 1
    result = run_weir("bake", write_scene(scene_dict), "--out", tmp_path / "out")
    lines = [ln for ln in result.stderr.splitlines() if "watertight" in ln]
    assert len(lines) == 1 and "non-manifold: 1 edge shared by more than two faces" in lines[0], \
        result.stderr


def test_fluid_only_inside_an_obstacle_is_refused(scene_dict, write_scene, run_weir, tmp_path):
    scene_dict["obstacle"] = [{"shape": "box", "scale": [0.5, 0.5, 0.6],
                               "translation": [0.15, 0.15, 0.2]}]
    out = tmp_path / "out"
    result = run_weir("bake", write_scene(scene_dict), "--out", out)
    assert result.returncode == 2
    line = one_error_line(result)
    assert f"all {SMALL_SCENE_PARTICLES} fluid particles lie inside the obstacles" in line, line
    assert "move the fluid or the obstacles" in line
    assert not out.exists()


def test_output_path_is_a_file(scene_dict, write_scene, run_weir, tmp_path):
    target = tmp_path / "taken"
    target.write_text("keep")
    result = run_weir("bake", write_scene(scene_dict), "--out", target)
    assert result.returncode == 2
    assert "taken: exists and is not a folder" in one_error_line(result)
    assert target.read_text() == "keep"


def test_version_and_help(run_weir):
    version = run_weir("--version")
    assert version.returncode == 0 and version.stdout.strip() == f"weir {__version__}"
    usage = run_weir("bake", "--help")
    assert usage.returncode == 0 and "--frames N" in usage.stdout and "--threads T" in usage.stdout
    assert "--resolution NAME" in usage.stdout


def test_ctrl_c_stops_cleanly(scene_dict, write_scene, start_weir, tmp_path):
    scene_dict["simulation"]["frames"] = 100_000
    out = tmp_path / "bake"
    proc = start_weir("bake", write_scene(scene_dict), "--out", out, "--quiet")
    deadline = time.monotonic() + 60
    while not (out / "frame_0002.ply").exists():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, "frame 2 never appeared"
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.startswith("weir: interrupted at frame ") and err.count("\n") == 1
    m = manifest(out)
    assert m["status"] == "interrupted" and m["message"] in err
    frames = frame_names(out)
    assert len(frames) >= 2
    assert m["files"] == frames and len(m["frame_stats"]) == len(frames)
    assert m["frames"] == list(range(1, len(frames) + 1))
    assert_no_temp_files(out)
    for name in frames:
        check_frame(out / name, SMALL_SCENE_PARTICLES)


def test_blow_up_names_the_frame(scene_dict, write_scene, run_weir, tmp_path):
    # time_step 0.015 s at 25 fps is 3 steps of 0.01333 s a frame, which allow
    # 0.5 * h / dt = 3.75 m/s; the column's first splash exceeds it.
    scene_dict["simulation"].update(time_step=0.015, fps=25, frames=40, adaptive=False)
    out = tmp_path / "bake"
    result = run_weir("bake", write_scene(scene_dict), "--out", out, "--threads", "1")
    assert result.returncode == 1, result.stderr
    line = result.stderr.splitlines()[-1]
    assert "Traceback" not in result.stderr
    assert line.startswith("weir: error: simulation blew up at frame ")
    assert "exceeds 3.75 m/s allowed by steps of 0.01333 s" in line and "lower time_step" in line
    frame = int(line.split("at frame ")[1].split()[0])
    m = manifest(out)
    assert m["status"] == "failed" and m["message"] in line
    assert frame >= 2, "pick a scene that blows up later so that earlier frames exist"
    assert m["frames"] == list(range(1, frame))
    assert frame_names(out) == [f"frame_{f:04d}.ply" for f in range(1, frame)]
    assert_no_temp_files(out)
    for name in frame_names(out):
        check_frame(out / name, SMALL_SCENE_PARTICLES)


def test_initial_speed_beyond_the_limit_blows_up_at_frame_1(scene_dict, write_scene, tmp_path):
    from weir.errors import SimulationError
    scene_dict["fluid_box"][0]["velocity"] = [0.0, 0.0, 80.0]  # limit: 0.5 * 0.1 / 0.002 = 25 m/s
    scene_dict["simulation"]["adaptive"] = False
    with pytest.raises(SimulationError, match=r"blew up at frame 1 \(step 1,"):
        bake(load_scene(write_scene(scene_dict)), tmp_path / "o", progress=False)
    assert manifest(tmp_path / "o")["status"] == "failed"


def test_fluid_placed_too_tightly_blows_up_with_advice_that_fits(scene_dict, write_scene,
                                                                 tmp_path):
    """Fluid that starts compressed is pushed apart within a step, the faster
    the shorter the step: the advice is to space it, not to lower time_step."""
    from weir.errors import SimulationError
    scene_dict["fluid"] = {"mass": 2 * 1000.0 * 0.05 ** 3}  # twice rho0 (2r)^3: 100 % compressed
    with pytest.raises(SimulationError, match=r"blew up at frame 1 \(step 1,.*the fluid starts "
                       r"compressed .* in the first step\): particles were placed closer than 2 "
                       r"particle_radius .*a lower time_step makes this worse"):
        bake(load_scene(write_scene(scene_dict)), tmp_path / "o", progress=False)


def test_a_blow_up_at_the_obstacles_names_them_and_the_fix(scene_dict, write_scene, tmp_path):
    """The baseline on a random sampling reads 36 % too dense next to the
    obstacle at step 1 (0.15 % in the mean): the advice names the
    obstacles' sampling, not the fluid's spacing."""
    from weir.errors import SimulationError
    scene_dict["simulation"].update(method="ihmsen", particle_radius=0.0125, time_step=0.001)
    scene_dict["container"]["max"] = [0.5, 0.3, 0.5]
    scene_dict["fluid_box"] = [{"min": [0.0, 0.0, 0.0], "max": [0.5, 0.3, 0.3]}]
    scene_dict["obstacle"] = [{"shape": "box", "scale": 0.15, "translation": [0.25, 0.15, 0.075],
                               "sampling": "random"}]
    with pytest.raises(SimulationError, match=r"blew up at frame 1 \(step 1,.*the fluid next to "
                       r"the obstacles starts compressed .*use sampling = \"even\" or method = "
                       r"\"nie\""):
        bake(load_scene(write_scene(scene_dict)), tmp_path / "o", progress=False)


def test_the_baseline_shut_in_under_a_slab_is_told_the_method_not_the_sampling(
        scene_dict, write_scene, tmp_path):
    """One layer of water 2r deep under a slab, evenly sampled: the baseline
    cannot decompress it (150 m/s at step 1; the paper's method rests
    there, test_boundary_physics), so the advice is the method alone."""
    from weir.errors import SimulationError
    scene_dict["simulation"].update(method="ihmsen", particle_radius=0.0125, time_step=0.001)
    scene_dict["container"]["max"] = [0.5, 0.3, 0.4]
    scene_dict["fluid_box"] = [{"min": [0.0, 0.0, 0.0], "max": [0.5, 0.3, 0.15]}]
    scene_dict["obstacle"] = [{"shape": "box", "scale": [0.2, 0.3, 0.1],
                               "translation": [0.25, 0.15, 0.075]}]
    with pytest.raises(SimulationError) as e:
        bake(load_scene(write_scene(scene_dict)), tmp_path / "o", progress=False)
    assert "the fluid next to the obstacles starts compressed" in str(e.value)
    assert 'use method = "nie" (the baseline cannot relieve fluid shut in' in str(e.value)
    assert "sampling" not in str(e.value)


DAM_BREAK = ROOT / "presets" / "scenes" / "dam_break.toml"


def test_default_scene_bakes_a_frame(run_weir, tmp_path):
    out = tmp_path / "dam"
    result = run_weir("bake", DAM_BREAK, "--out", out, "--frames", "1", timeout=600)
    assert result.returncode == 0, result.stderr
    check_frame(out / "frame_0001.ply", 20_736, box_max=(1.6, 0.6, 1.0))
    m = manifest(out)
    assert m["parameters"]["simulation"]["adaptive"] is True and m["steps_per_frame"] is None
    first = m["frame_stats"][0]
    assert first["steps"] * first["time_step_mean"] == pytest.approx(0.04, rel=1e-12)


@pytest.mark.slow
def test_default_scene_bakes_two_seconds(run_weir, tmp_path):
    out = tmp_path / "dam"
    result = run_weir("bake", DAM_BREAK, "--out", out, timeout=1800)
    assert result.returncode == 0, result.stderr
    m = manifest(out)
    assert m["status"] == "complete" and m["frames"] == list(range(1, 51))
    assert len(frame_names(out)) == 50
    for name in ("frame_0001.ply", "frame_0025.ply", "frame_0050.ply"):
        check_frame(out / name, 20_736, box_max=(1.6, 0.6, 1.0))


def test_ply_round_trip(tmp_path):
    n = 5
    rng = np.random.default_rng(1)
    pos, vel = rng.random((3, n), dtype=np.float32), rng.random((3, n), dtype=np.float32)
    density = np.full(n, 1000.0, np.float32)
    pressure = np.arange(n, dtype=np.float32)
    ids = np.array([3, 1, 4, 0, 2], np.int32)
    vertices = particle_vertices(pos, vel, density, pressure, ids)
    assert vertices.dtype == PARTICLE_DTYPE
    path = tmp_path / "f.ply"
    write_ply(path, vertices, comments=["made by a test"])
    data = path.read_bytes()
    header = data[: data.index(b"end_header\n") + 11].decode()
    assert header.startswith("ply\nformat binary_little_endian 1.0\ncomment made by a test\n"
                             "element vertex 5\nproperty float x\n")
    assert header.endswith("property float pressure\nproperty int id\nend_header\n")
    assert len(data) == len(header) + n * 36
    ours = read_ply(path)
    np.testing.assert_array_equal(ours["y"], pos[1])
    np.testing.assert_array_equal(ours["vz"], vel[2])
    np.testing.assert_array_equal(ours["id"], ids)
    ply = plyfile.PlyData.read(str(path))
    assert ply.comments == ["made by a test"]
    np.testing.assert_array_equal(ply["vertex"].data["pressure"], pressure)
    assert_no_temp_files(tmp_path)


def test_ply_writer_checks_shapes():
    with pytest.raises(ValueError, match=r"pos: expected shape \(3, 2\)"):
        z = np.zeros(2, np.float32)
        particle_vertices(np.zeros((2, 3), np.float32), np.zeros((3, 2)), z, z, np.arange(2))


def test_failed_write_leaves_no_temp_file(tmp_path):
    vertices = np.zeros(4, PARTICLE_DTYPE)
    (tmp_path / "frame_0001.ply").mkdir()  # os.replace onto a folder fails
    with pytest.raises(OSError):
        write_ply(tmp_path / "frame_0001.ply", vertices)
    assert_no_temp_files(tmp_path)


def test_read_ply_refuses_what_it_cannot_read(tmp_path):
    from weir.ply import PlyError
    path = tmp_path / "a.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    with pytest.raises(PlyError, match="binary_little_endian"):
        read_ply(path)
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 2\n"
                     b"property float x\nend_header\n\0\0\0\0")
    with pytest.raises(PlyError, match="expected 8 bytes"):
        read_ply(path)


def test_more_threads_than_cores_are_capped_with_one_warning(scene_dict, write_scene, run_weir,
                                                            tmp_path):
    """Issue 15, bug 4: threads = 100000 crashed libgomp, --threads 10000 hung."""
    from weir.core import usable_cores
    scene_dict["simulation"]["threads"] = 100000
    out = tmp_path / "out"
    result = run_weir("bake", write_scene(scene_dict), "--out", out, "--frames", "2", "-q")
    assert result.returncode == 0, result.stderr
    cores = usable_cores()
    assert result.stderr.strip().splitlines() == [
        f"weir: warning: threads = 100000 is more than the {cores} "
        f"core{'' if cores == 1 else 's'} this process may use: using {cores}"]
    assert manifest(out)["threads_used"] == cores
    result = run_weir("bake", write_scene(scene_dict), "--out", out, "--frames", "1", "-q",
                      "--threads", "10000", timeout=60)
    assert result.returncode == 0 and "threads = 10000 is more than" in result.stderr


@pytest.mark.parametrize("command", ["bake", "resume", "export"])
def test_a_path_too_long_for_the_file_system_is_one_line(command, scene_dict, write_scene,
                                                         run_weir, tmp_path):
    """Issue 15, bug 5: a name over 255 bytes or a path over 4096 gave a
    22-line traceback and exit 1."""
    scene = write_scene(scene_dict)
    for out in (tmp_path / ("a" * 300), tmp_path.joinpath(*["b" * 200] * 25)):
        args = {"bake": ["bake", scene, "--out", out], "resume": ["bake", scene, "--out", out,
                                                                 "--resume"],
                "export": ["export", out, "--mesh"]}[command]
        result = run_weir(*args)
        assert result.returncode == 2
        line, = result.stderr.strip().splitlines()
        assert line.startswith("weir: error: ...") and line.endswith(
            ": the path is too long for the file system (a name over 255 bytes, or a path over "
            "4096): choose a shorter one")


def test_a_folder_whose_files_would_be_too_long_is_refused_before_it_is_made(
        scene_dict, write_scene, run_weir, tmp_path):
    """Every name under 255 bytes and the folder's own path under 4096, but
    state/.state_0001.npz.tmp inside it over: the bake made the folders, then
    failed on the manifest with "File name too long", leaving them."""
    base = len(str(tmp_path)) + 1
    out = tmp_path.joinpath(*["c" * 199] * ((4080 - base) // 200), "d" * ((4080 - base) % 200))
    assert len(str(out)) < 4096
    result = run_weir("bake", write_scene(scene_dict), "--out", out)
    assert result.returncode == 2
    line, = result.stderr.strip().splitlines()
    assert line.startswith("weir: error: ...") and line.endswith(
        ": the path is too long for the file system (the files Weir writes in it would be over "
        "4096 bytes): choose a shorter one")
    assert not (tmp_path / ("c" * 199)).exists()


def test_a_reader_that_goes_away_does_not_stop_the_bake(scene_dict, write_scene, tmp_path):
    """`weir bake ... 2>&1 | head -2` exited 1 silently with the manifest still
    'running'; a Blender that quit under its bake did the same."""
    import subprocess
    from conftest import weir_command, weir_env
    scene_dict["simulation"]["frames"] = 6
    out = tmp_path / "out"
    proc = subprocess.Popen(weir_command() + ["bake", str(write_scene(scene_dict)), "--out",
                                              str(out), "--threads", "1"],
                            env=weir_env(), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    proc.stderr.readline()
    proc.stderr.close()  # the reader goes away after the first line
    assert proc.wait(timeout=120) == 0
    assert manifest(out)["status"] == "complete" and frame_names(out)[-1] == "frame_0006.ply"


def test_a_long_set_up_says_what_it_does(scene_dict, write_scene, tmp_path, capsys,
                                         monkeypatch):
    # Issue 15: a set-up that takes long (sampling a large mesh, a huge particle
    # count) shows the particle count and memory it will take, then each stage.
    import weir.progress
    monkeypatch.setattr(weir.progress, "SETUP_QUIET_SECONDS", 0.0)
    scene_dict["obstacle"] = [{"shape": "box", "scale": [0.1, 0.1, 0.1],
                               "translation": [0.45, 0.15, 0.1]}]
    out = tmp_path / "o"
    assert cli.main(["bake", str(write_scene(scene_dict)), "--out", str(out)]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == (f"weir: setting up {SMALL_SCENE_PARTICLES} fluid particles, about "
                        f"{manifest(out)['estimate']['memory_bytes'] / 1e6:.2g} MB of memory")
    assert lines[1] == "weir: obstacle 1/1 (shape 'box'): boundary particles"
    assert re.fullmatch(r"weir: fitting \d+ boundary masses to the obstacles' surfaces", lines[2])
    assert lines[3].startswith("weir: baking ")
    assert manifest(out)["estimate"]["particles"] == SMALL_SCENE_PARTICLES
    assert 1e4 < manifest(out)["estimate"]["memory_bytes"] < 1e7


def test_a_quick_set_up_stays_quiet(scene_dict, write_scene, tmp_path, capsys):
    assert cli.main(["bake", str(write_scene(scene_dict)), "--out", str(tmp_path / "o")]) == 0
    assert not any("setting up" in line for line in capsys.readouterr().err.splitlines())


def test_a_falling_particle_lands_on_the_frame_times(scene_dict, write_scene, tmp_path,
                                                     capsys):
    """Issue 15 finding 10, end to end: one particle falls freely at
    time_step 0.0012 s and 25 fps. The solver's symplectic Euler puts it at
    z0 - g dt^2 N (N + 1) / 2 after N steps; frame 3 must be N = 102 steps of
    0.04 / 34 s (0.12 s simulated), not 99 steps of 0.0012 s (0.1188 s, 1.4
    mm higher)."""
    scene_dict["simulation"].update(particle_radius=0.01, time_step=0.0012, fps=25, frames=3,
                                    adaptive=False)
    scene_dict["container"]["max"] = [0.5, 0.5, 1.0]
    scene_dict["fluid_box"] = [{"min": [0.24, 0.24, 0.8], "max": [0.26, 0.26, 0.82]}]
    path = write_scene(scene_dict)
    result = bake(load_scene(path), tmp_path / "fall", threads=1, progress=True)
    assert result.status == "complete" and result.frames == (1, 2, 3)
    err = capsys.readouterr().err
    assert ("weir: baking 1 particle, 3 frames of 34 steps of 1.176 ms (time_step 0.0012 s "
            "does not divide a frame at 25 fps)") in err
    m = manifest(tmp_path / "fall")
    assert m["steps_per_frame"] == 34
    assert m["derived"]["step_time"] == pytest.approx(0.04 / 34, rel=1e-12)
    z = read_ply(tmp_path / "fall" / "frame_0003.ply")["z"]
    assert z.shape == (1,)
    dt, n = 0.04 / 34, 102
    assert z[0] == pytest.approx(0.81 - 9.81 * dt * dt * n * (n + 1) / 2, abs=2e-6)


def test_sigterm_during_the_set_up_says_interrupted(scene_dict, write_scene, tmp_path,
                                                    start_weir):
    """A SIGTERM while the set-up samples a mesh ended weir with 143 and no
    line, where Ctrl-C says "interrupted"; nothing is left in --out."""
    scene_dict["simulation"]["particle_radius"] = 0.003
    scene_dict["fluid_box"] = [{"min": [0.0, 0.0, 0.0], "max": [0.03, 0.03, 0.03]}]
    scene_dict["obstacle"] = [{"shape": "creature", "scale": 0.5,
                               "translation": [0.45, 0.15, 0.2]}]
    out = tmp_path / "o"
    proc = start_weir("bake", write_scene(scene_dict), "--out", out, "--threads", "1")
    first = proc.stderr.readline()  # the set-up says what it does after 2 s
    assert first.startswith("weir: setting up "), first
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM
    assert err.strip().splitlines()[-1] == "weir: interrupted (SIGTERM)"
    assert not out.exists()


def test_a_check_across_keys_that_a_set_failed_names_the_set(scene_dict, write_scene,
                                                             run_weir, tmp_path):
    """The container's grid after --set container.max=[1000,1000,1000] named
    the scene file alone, which is fine; the --set is the cause."""
    path = write_scene(scene_dict)
    result = run_weir("bake", path, "--out", tmp_path / "o", "--set",
                      "container.max=[1000,1000,1000]")
    assert result.returncode == 2
    line, = result.stderr.strip().splitlines()
    assert line.startswith(f"weir: error: {path}: the container's grid ")
    assert line.endswith(" (with --set container.max=[1000,1000,1000])")
    result = run_weir("bake", path, "--out", tmp_path / "o", "--set", "simulation.time_step=0.06",
                      "--set", "simulation.fps=25")
    line, = result.stderr.strip().splitlines()
    assert "is longer than a frame" in line and line.endswith(
        "(with --set simulation.time_step=0.06 --set simulation.fps=25)")
    assert not (tmp_path / "o").exists()


def _ignore_sigterm() -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def test_a_sigterm_ignored_on_entry_stays_ignored(scene_dict, write_scene, tmp_path):
    """As the bake's own handler does: a parent that starts weir with SIGTERM
    ignored (nohup-like wrappers) keeps it ignored through the set-up too."""
    import subprocess
    from conftest import weir_env
    scene_dict["simulation"]["particle_radius"] = 0.003
    scene_dict["simulation"]["frames"] = 1
    scene_dict["fluid_box"] = [{"min": [0.0, 0.0, 0.0], "max": [0.03, 0.03, 0.03]}]
    scene_dict["obstacle"] = [{"shape": "creature", "scale": 0.5,
                               "translation": [0.45, 0.15, 0.2]}]
    out = tmp_path / "o"
    proc = subprocess.Popen(weir_command() + ["bake", str(write_scene(scene_dict)), "--out",
                                              str(out), "--threads", "1"],
                            env=weir_env(), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            text=True, preexec_fn=_ignore_sigterm)
    assert proc.stderr.readline().startswith("weir: setting up ")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert manifest(out)["status"] == "complete"
