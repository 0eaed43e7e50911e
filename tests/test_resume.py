"""``weir bake --resume``: a bake stopped by SIGKILL or Ctrl-C and resumed
writes the same bytes as an uninterrupted bake, with the same or another
thread count; resuming a complete bake, a changed scene or a folder without
state."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import toml_dumps, weir_command, weir_env
from conftest import frame_names as names, read_manifest as manifest, run_command as run
from weir import state
from weir.bake import bake
from weir.errors import WeirError
from weir.manifest import read_frames
from weir.scene import load_scene

FRAMES = 8
#: 20 x 10 x 12 = 2,400 particles at r = 0.025 m, 10 steps per frame.
SCENE = {
    "simulation": {"particle_radius": 0.025, "time_step": 0.002, "fps": 50,
                   "frames": FRAMES},
    "container": {"min": [0.0, 0.0, 0.0], "max": [1.6, 0.5, 0.8]},
    "fluid_box": [{"min": [0.0, 0.0, 0.0], "max": [1.0, 0.5, 0.6]}],
}
THREADS = "2"


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    path.write_text(toml_dumps(SCENE))
    return path


@pytest.fixture(scope="module")
def reference(scene_file, tmp_path_factory) -> Path:
    """An uninterrupted bake."""
    out = tmp_path_factory.mktemp("reference") / "bake"
    result = run("bake", scene_file, "--out", out, "--threads", THREADS, "--quiet")
    assert result.returncode == 0, result.stderr
    assert names(out) == [f"frame_{f:04d}.ply" for f in range(1, FRAMES + 1)]
    return out


def wait_for(proc: subprocess.Popen, path: Path) -> None:
    """Wait until ``path`` exists (at most 60 s) while ``proc`` runs."""
    deadline = time.monotonic() + 60
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, f"{path.name} never appeared"
        time.sleep(0.002)


def interrupt(scene_file: Path, out: Path, sig: int) -> subprocess.Popen:
    """Start a bake, wait for frame 3, send ``sig``, wait for the process to end."""
    proc = subprocess.Popen(weir_command() + ["bake", str(scene_file), "--out", str(out),
                                              "--threads", THREADS, "--quiet"],
                            env=weir_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT,
                                                                        signal.SIG_DFL))
    try:
        wait_for(proc, out / "frame_0003.ply")
        proc.send_signal(sig)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc


def assert_identical(out: Path, reference: Path) -> None:
    assert names(out) == names(reference)
    for name in names(reference):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    m = manifest(out)
    assert m["status"] == "complete"
    assert m["frames"] == list(range(1, FRAMES + 1))
    assert len(m["frame_stats"]) == FRAMES
    assert [s["frame"] for s in m["frame_stats"]] == m["frames"]
    assert m["files"] == names(reference)
    assert [p.name for p in (out / "state").iterdir()] == [f"state_{FRAMES:04d}.npz"]


#: The exit status after each signal: SIGTERM (what timeout, Slurm and
#: Kubernetes send) stops the bake after its step, as Ctrl-C does.
EXIT_AFTER = {signal.SIGKILL: -signal.SIGKILL, signal.SIGINT: 130, signal.SIGTERM: 143}


@pytest.mark.parametrize("sig", list(EXIT_AFTER), ids=["kill-9", "ctrl-c", "sigterm"])
def test_resume_is_identical_to_an_uninterrupted_bake(sig, scene_file, reference, tmp_path):
    out = tmp_path / "bake"
    proc = interrupt(scene_file, out, sig)
    done = len(names(out))
    if proc.returncode == 0 and done == FRAMES:
        pytest.skip("the bake finished before the signal arrived")
    assert proc.returncode == EXIT_AFTER[sig], proc.stderr
    assert 3 <= done, "the bake stopped before frame 3"
    if sig != signal.SIGKILL:
        assert manifest(out)["status"] == "interrupted"
    result = run("bake", scene_file, "--out", out, "--threads", THREADS, "--resume")
    assert result.returncode == 0, result.stderr
    assert "resuming at frame " in result.stderr
    assert_identical(out, reference)
    assert manifest(out)["resumed"][0]["from_frame"] >= 2


def test_resume_from_an_older_snapshot_rewrites_the_later_frames(scene_file, reference,
                                                                 tmp_path):
    # A crash between a frame's file and its snapshot leaves the snapshot
    # older than the last frame: resume simulates those frames again.
    out = tmp_path / "bake"
    scene = load_scene(scene_file)
    bake(scene, out, frames=5, threads=int(THREADS), progress=False)
    bake(scene, tmp_path / "three", frames=3, threads=int(THREADS), progress=False)
    (out / "state" / "state_0005.npz").unlink()
    (tmp_path / "three" / "state" / "state_0003.npz").rename(out / "state" / "state_0003.npz")
    (out / "frame_0005.ply").write_bytes(b"garbage")
    result = bake(scene, out, threads=int(THREADS), progress=False, resume=True)
    assert result.status == "complete"
    assert_identical(out, reference)


def test_resume_drops_the_frame_lines_after_the_snapshot(scene_file, reference, tmp_path):
    # A crash after frame 3's line in frames.jsonl but before its snapshot, in
    # the middle of writing frame 4's line.
    out = tmp_path / "bake"
    bake(load_scene(scene_file), out, frames=3, threads=int(THREADS), progress=False)
    bake(load_scene(scene_file), tmp_path / "two", frames=2, threads=int(THREADS),
         progress=False)
    (out / "state" / "state_0003.npz").unlink()
    (tmp_path / "two" / "state" / "state_0002.npz").rename(out / "state" / "state_0002.npz")
    with open(out / "frames.jsonl", "a") as f:
        f.write('{"frame": 4, "outp')
    assert [r["frame"] for r in read_frames(out)] == [1, 2, 3]
    assert bake(load_scene(scene_file), out, threads=int(THREADS), progress=False,
                resume=True).status == "complete"
    assert_identical(out, reference)
    assert [r["frame"] for r in read_frames(out)] == list(range(1, FRAMES + 1))
    assert manifest(out)["outputs"]["3"] == {"particles": "frame_0003.ply"}
    assert manifest(out)["resumed"][0]["from_frame"] == 2


def test_resume_refuses_a_frame_record_that_lacks_the_snapshots_frames(scene_file, tmp_path):
    out = tmp_path / "bake"
    bake(load_scene(scene_file), out, frames=3, threads=int(THREADS), progress=False)
    lines = (out / "frames.jsonl").read_text().splitlines(keepends=True)
    (out / "frames.jsonl").write_text("".join(lines[:1]))
    with pytest.raises(WeirError, match=r"frames.jsonl does not list frames 1 to 3"):
        bake(load_scene(scene_file), out, frames=5, threads=int(THREADS), progress=False,
             resume=True)


def test_state_every_resumes_from_the_last_snapshot(scene_file, reference, tmp_path,
                                                     monkeypatch):
    import weir.bake

    scene = load_scene(scene_file, overrides={"output": {"state_every": 3}})
    out = tmp_path / "bake"
    real = weir.bake.write_ply

    def stop_at_frame_6(path, *args, **kwargs):
        if Path(path).name == "frame_0006.ply":
            raise KeyboardInterrupt
        real(path, *args, **kwargs)

    monkeypatch.setattr(weir.bake, "write_ply", stop_at_frame_6)
    assert bake(scene, out, threads=int(THREADS), progress=False).status == "interrupted"
    assert names(out)[-1] == "frame_0005.ply"
    assert [p.name for p in (out / "state").iterdir()] == ["state_0003.npz"]
    monkeypatch.setattr(weir.bake, "write_ply", real)
    result = bake(scene, out, threads=int(THREADS), progress=False, resume=True)
    assert result.status == "complete"
    assert_identical(out, reference)


def test_snapshot_round_trip_keeps_the_order(tmp_path):
    rng = np.random.default_rng(3)
    n = 7
    snap = state.Snapshot(frame=4, steps=40, pos=rng.random((3, n), dtype=np.float32),
                          vel=rng.random((3, n), dtype=np.float32),
                          density=rng.random(n, dtype=np.float32),
                          pressure=rng.random(n, dtype=np.float32),
                          ids=rng.permutation(n).astype(np.int32),
                          scene_hash="abc", threads=2)
    state.save(tmp_path, snap)
    state.save(tmp_path, state.Snapshot(**{**snap.__dict__, "frame": 5}))
    assert [p.name for p in (tmp_path / "state").iterdir()] == ["state_0005.npz"]
    back = state.latest(tmp_path)
    assert back.frame == 5 and back.steps == 40 and back.threads == 2
    for name in ("pos", "vel", "density", "pressure", "ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(snap, name))
        assert getattr(back, name).dtype == getattr(snap, name).dtype
    assert sorted(p.name for p in (tmp_path / "state").glob(".*")) == []


def test_resume_of_a_complete_bake_does_nothing(scene_file, tmp_path):
    out = tmp_path / "bake"
    assert run("bake", scene_file, "--out", out, "--frames", "2", "--threads", THREADS,
               "-q").returncode == 0
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    result = run("bake", scene_file, "--out", out, "--frames", "2", "--threads", THREADS,
                 "--resume")
    assert result.returncode == 0, result.stderr
    assert "already complete (2 frames): nothing to resume" in result.stderr
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_resume_with_a_changed_scene_says_what_differs(scene_file, tmp_path):
    out = tmp_path / "bake"
    assert run("bake", scene_file, "--out", out, "--frames", "2", "--threads", THREADS,
               "-q").returncode == 0
    changed = tmp_path / "changed.toml"
    changed.write_text(scene_file.read_text().replace("time_step = 0.002", "time_step = 0.001"))
    result = run("bake", changed, "--out", out, "--frames", "4", "--threads", THREADS,
                 "--resume")
    assert result.returncode == 2
    line = result.stderr.strip().splitlines()[-1]
    assert "Traceback" not in result.stderr
    assert line.startswith(f"weir: error: cannot resume the bake in {out}: the scene differs")
    assert "[simulation] time_step" in line
    assert names(out) == ["frame_0001.ply", "frame_0002.ply"]


def test_resume_with_another_thread_count_is_identical(scene_file, reference, tmp_path):
    out = tmp_path / "bake"
    assert run("bake", scene_file, "--out", out, "--frames", "2", "--threads", THREADS,
               "-q").returncode == 0
    result = run("bake", scene_file, "--out", out, "--threads", "1", "--resume", "-q")
    assert result.returncode == 0, result.stderr
    assert names(out) == names(reference)
    for name in names(reference):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert manifest(out)["threads"] == 1


def test_resume_without_state_is_an_error(scene_file, tmp_path):
    out = tmp_path / "empty"
    result = run("bake", scene_file, "--out", out, "--resume")
    assert result.returncode == 2
    assert f"cannot resume: {out} holds no bake (no manifest.json)" in result.stderr
    assert not out.exists() or not any(out.iterdir())
    assert run("bake", scene_file, "--out", out, "--frames", "1", "-q").returncode == 0
    for p in (out / "state").iterdir():
        p.unlink()
    with pytest.raises(WeirError, match="holds no resume state"):
        bake(load_scene(scene_file), out, progress=False, resume=True)


def test_a_new_bake_replaces_only_what_the_earlier_one_wrote(scene_file, tmp_path):
    """The earlier bake's frames and snapshots (its manifest's folder, Weir's
    names) go; files under other names stay, in state/, vdb/ and mesh/ too
    (issue 15: a bake deleted those folders whole)."""
    out = tmp_path / "bake"
    bake(load_scene(scene_file), out, frames=2, progress=False)
    for folder in ("vdb", "mesh"):
        (out / folder).mkdir()
        (out / folder / "frame_0009.x").write_text("mine")
    (out / "state" / "state_0099.npz").write_text("a snapshot of Weir's name")
    (out / "state" / "notes.txt").write_text("mine")
    (out / "notes.txt").write_text("mine")
    bake(load_scene(scene_file), out, frames=1, progress=False)
    for name in ("vdb/frame_0009.x", "mesh/frame_0009.x", "state/notes.txt", "notes.txt"):
        assert (out / name).read_text() == "mine", name
    assert sorted(p.name for p in (out / "state").iterdir()) == ["notes.txt", "state_0001.npz"]
    assert names(out) == ["frame_0001.ply"]


def test_bakes_from_before_fluid_meshes_keep_their_scene_hash(scene_file):
    params = load_scene(scene_file).to_dict()
    assert params["fluid_mesh"] == []
    older = {k: v for k, v in params.items() if k != "fluid_mesh"}
    assert state.scene_hash(older) == state.scene_hash(params)
    with_mesh = dict(params, fluid_mesh=[{"mesh": "blob.obj", "scale": 1.0}])
    assert state.scene_hash(with_mesh) != state.scene_hash(params)


def test_a_second_process_cannot_write_into_a_folder_in_use(scene_file, tmp_path):
    """Issue 15, bug 2: a second bake into a folder another bake writes got
    frames mixed into it. It is refused, and so is an export; the lock dies
    with the process (kill -9), and the bake resumes."""
    out = tmp_path / "bake"
    proc = subprocess.Popen(weir_command() + ["bake", str(scene_file), "--out", str(out),
                                              "--threads", "1", "--quiet", "--frames", "400"],
                            env=weir_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        wait_for(proc, out / "frame_0001.ply")
        for command, what in ((["bake", scene_file, "--out", out, "--frames", "2"], "bake"),
                              (["bake", scene_file, "--out", out, "--resume"], "bake"),
                              (["export", out, "--mesh", "--workers", "1"], "export")):
            result = run(*command)
            assert result.returncode == 2, result.stderr
            assert result.stderr.strip().splitlines() == [
                f"weir: error: cannot {what} in {out}: another Weir process (a bake or an "
                "export) is writing there; wait for it to finish, or choose another folder"]
        assert proc.poll() is None  # the first bake goes on
    finally:
        proc.kill()
        proc.communicate()
    assert not (out / "mesh").exists()
    result = run("bake", scene_file, "--out", out, "--resume", "--frames", "2", "--quiet")
    assert result.returncode == 0, result.stderr


def test_the_lock_is_held_per_folder(tmp_path):
    from weir.lock import FolderBusy, folder_lock

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with folder_lock(tmp_path / "a", "bake"):
        with folder_lock(tmp_path / "b", "export"):
            pass
        with pytest.raises(FolderBusy, match=r"cannot export in .*a: another Weir process"):
            with folder_lock(tmp_path / "a", "export"):
                pass
    with folder_lock(tmp_path / "a", "export"):  # released at the end of the block
        pass


def test_resume_with_a_changed_mesh_file_names_it(tmp_path):
    """Issue 15, bug 9: moving or scaling an obstacle in its mesh file (the
    scene text unchanged) and resuming went on with the new solid."""
    import trimesh
    mesh = tmp_path / "rock.obj"
    trimesh.creation.box(extents=[0.2, 0.2, 0.2]).export(mesh)
    scene = dict(SCENE, obstacle=[{"mesh": "rock.obj", "translation": [1.3, 0.25, 0.1]}])
    path = tmp_path / "scene.toml"
    path.write_text(toml_dumps(scene))
    out = tmp_path / "bake"
    bake(load_scene(path), out, frames=2, progress=False)
    assert manifest(out)["inputs"] == {str(mesh): state.input_digests([str(mesh)])[str(mesh)]}
    trimesh.creation.box(extents=[0.2, 0.2, 0.3]).export(mesh)
    with pytest.raises(WeirError, match=r"the scene differs from the one it was baked with "
                       rf"\(the content of {mesh}\)"):
        bake(load_scene(path), out, frames=3, progress=False, resume=True)
    trimesh.creation.box(extents=[0.2, 0.2, 0.2]).export(mesh)  # restored: resumes
    result = bake(load_scene(path), out, frames=3, progress=False, resume=True)
    assert result.frames == (1, 2, 3)


def test_a_damaged_snapshot_is_named_and_an_older_one_used(scene_file, tmp_path):
    """Issue 15, finding 18: a truncated state_0010.npz said the folder
    'holds no resume state (the bake stopped before its first snapshot)'."""
    out = tmp_path / "bake"
    bake(load_scene(scene_file), out, frames=2, progress=False)
    older = (out / "state" / "state_0002.npz").read_bytes()
    bake(load_scene(scene_file), out, frames=3, progress=False)
    newest = out / "state" / "state_0003.npz"
    newest.write_bytes(newest.read_bytes()[:1000])  # a disk that filled up
    with pytest.raises(WeirError, match=rf"cannot resume: the snapshot {newest} is damaged "
                       r"\(.*\) and no older one is kept; bake again without --resume"):
        bake(load_scene(scene_file), out, frames=4, progress=False, resume=True)
    (out / "state" / "state_0002.npz").write_bytes(older)
    with pytest.warns(UserWarning, match=rf"the snapshot {newest} is damaged .*: resuming from "
                      "the one of frame 2"):
        result = bake(load_scene(scene_file), out, frames=4, progress=False, resume=True)
    assert result.frames == (1, 2, 3, 4)


def test_a_bake_started_by_the_add_on_stops_cleanly_when_blender_dies(scene_file, tmp_path):
    """Issue 15, bug 8, the farm half: a Blender stopped under its bake left
    the manifest 'running' (the bake wrote into a broken pipe). The add-on's
    bake subprocess now gets SIGTERM when its parent ends, and stops after
    its step with an 'interrupted' manifest."""
    import os
    import sys
    out = tmp_path / "bake"
    job = Path(__file__).resolve().parents[1] / "addon" / "weir_liquid" / "job.py"
    parent = f"""
import importlib.util, sys, time
spec = importlib.util.spec_from_file_location("job", {str(job)!r})
job = importlib.util.module_from_spec(spec); sys.modules["job"] = job; spec.loader.exec_module(job)
job.BakeJob({weir_command() + ["bake", str(scene_file), "--out", str(out), "--threads", "1",
                               "--frames", "400"]!r})
time.sleep(600)
"""
    blender = subprocess.Popen([sys.executable, "-c", parent], env=weir_env())
    try:
        wait_for(blender, out / "frame_0002.ply")
        os.kill(blender.pid, signal.SIGKILL)
        blender.wait()
        deadline = time.monotonic() + 30
        while manifest(out)["status"] == "running":
            assert time.monotonic() < deadline, "the bake ran on"
            time.sleep(0.1)
        assert manifest(out)["status"] == "interrupted"
    finally:
        if blender.poll() is None:
            blender.kill()
    result = run("bake", scene_file, "--out", out, "--resume", "--frames", "3", "--quiet")
    assert result.returncode == 0, result.stderr


def test_a_frame_costs_the_same_to_record_at_the_end_as_at_the_start(tmp_path, monkeypatch):
    # Issue 15, bug 6: the manifest and the snapshot held every earlier frame's
    # statistics, so a long bake wrote more per frame the longer it ran.
    from conftest import SMALL_SCENE
    from weir import manifest as record
    scene = load_scene(toml_file(tmp_path, {**SMALL_SCENE, "simulation": {
        **SMALL_SCENE["simulation"], "time_step": 0.004, "fps": 250, "frames": 60,
        "adaptive": False}}))  # the clock of adaptive steps adds digits of its own
    written: dict[str, list[int]] = {"manifest.json": [], "state": []}
    real_write, real_save = record._write_atomic, state.write_atomic

    def count_manifest(path, text):
        if path.name == "manifest.json":
            written["manifest.json"].append(len(text))
        real_write(path, text)

    def count_state(path, data):
        written["state"].append(len(data))
        real_save(path, data)

    monkeypatch.setattr(record, "_write_atomic", count_manifest)
    monkeypatch.setattr(state, "write_atomic", count_state)
    out = tmp_path / "bake"
    bake(scene, out, threads=1, progress=False)
    sizes = written["manifest.json"]
    assert len(sizes) == 62  # when it starts, after each frame, when it ends
    assert max(sizes[1:-1]) - min(sizes[1:-1]) < 40  # digits of times and counts
    assert len(written["state"]) == 61  # frame 0, then each frame
    assert max(written["state"]) - min(written["state"]) < 16  # the digits of frame and steps
    lines = (out / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 60
    assert max(map(len, lines)) < 2 * min(map(len, lines))


def toml_file(folder: Path, table: dict) -> Path:
    path = folder / "scene.toml"
    path.write_text(toml_dumps(table))
    return path


def test_a_tank_around_a_solid_resumes(tmp_path):
    # The fluid the obstacle displaces is carved at the start: the resume must
    # count the same particles (it compared the uncarved count and refused).
    table = {**SCENE, "simulation": {**SCENE["simulation"], "frames": 4},
             "obstacle": [{"shape": "box", "scale": [0.2, 0.2, 0.2],
                           "translation": [0.5, 0.25, 0.1]}]}
    path = toml_file(tmp_path, table)
    whole, out = tmp_path / "whole", tmp_path / "bake"
    bake(load_scene(path), whole, threads=int(THREADS), progress=False)
    bake(load_scene(path), out, frames=2, threads=int(THREADS), progress=False)
    assert bake(load_scene(path), out, threads=int(THREADS), progress=False,
                resume=True).status == "complete"
    assert names(out) == names(whole) == [f"frame_{f:04d}.ply" for f in range(1, 5)]
    for name in names(whole):
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name
    assert manifest(out)["particles_carved"] == manifest(whole)["particles_carved"] > 0
    assert manifest(out)["particles"] == manifest(whole)["particles"]


def test_an_animated_obstacle_resumes_identically(tmp_path):
    # Its pose is a function of the step's time, its boundary particles set
    # from their rest pose every step: a resume on another thread count
    # writes the same bytes.
    path = toml_file(tmp_path, {**SCENE, "simulation": {**SCENE["simulation"], "frames": 4}})
    path.write_text(path.read_text() + """
[[obstacle]]
shape = "box"
scale = [0.1, 0.5, 0.4]
[[obstacle.keyframe]]
time = 0.0
translation = [1.1, 0.25, 0.3]
[[obstacle.keyframe]]
time = 0.08
translation = [0.9, 0.25, 0.35]
rotation = [0.0, 20.0, 0.0]
""")
    whole, out = tmp_path / "whole", tmp_path / "bake"
    bake(load_scene(path), whole, threads=2, progress=False)
    bake(load_scene(path), out, frames=2, threads=1, progress=False)
    assert bake(load_scene(path), out, threads=2, progress=False,
                resume=True).status == "complete"
    assert names(out) == names(whole) == [f"frame_{f:04d}.ply" for f in range(1, 5)]
    differ = [n for n in names(whole) if (out / n).read_bytes() != (whole / n).read_bytes()]
    assert not differ


def test_a_second_sigterm_still_ends_the_bake_cleanly():
    # The add-on's PR_SET_PDEATHSIG sends SIGTERM once per thread of the dying
    # Blender the bake is handed to: the second one killed the bake with its
    # manifest 'running' (the add-on test above failed one run in three).
    script = """
import os, signal, threading
from weir.bake import _signals_stop
stop = threading.Event()
with _signals_stop(stop) as caught:
    os.kill(os.getpid(), signal.SIGTERM)
    os.kill(os.getpid(), signal.SIGTERM)
    print(stop.is_set(), caught == [signal.SIGTERM] * 2)
"""
    result = subprocess.run([sys.executable, "-c", script], env=weir_env(),
                            capture_output=True, text=True, timeout=60)
    assert (result.returncode, result.stdout.strip()) == (0, "True True"), result.stderr
