"""``weir wedge`` and ``weir export --scheduler`` on real Dask clusters.

Every cluster runs on 127.0.0.1: the wedge's own local cluster (2 worker
processes), and for ``--scheduler`` a LocalCluster this module starts. The
frames of a wedge must equal, byte for byte, those of the same bakes run one
by one with ``weir bake --set``; a worker killed with SIGKILL must leave a
report naming the lost variant, which ``--resume`` completes.
"""
from __future__ import annotations

import copy
import io
import json
import os
import re
import shutil
import signal
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any, Iterator

import pytest

from conftest import SMALL_SCENE, frame_names, read_manifest, weir_command, weir_env
from weir.scene import parse_scene
from weir.progress import WedgeView as View
from weir.wedge import WEDGE_NAME, WedgeReport, parse_vary, variants

VISCOSITY = "fluid.xsph=0.01,0.2"
VELOCITY = "fluid_box.1.velocity=[0,0,0],[1,0,0]"
#: Variant name -> the --set options of the same bake run alone.
VARIANTS = {
    "xsph-0.01_velocity-0_0_0": ["fluid.xsph=0.01", "fluid_box.1.velocity=[0,0,0]"],
    "xsph-0.01_velocity-1_0_0": ["fluid.xsph=0.01", "fluid_box.1.velocity=[1,0,0]"],
    "xsph-0.2_velocity-0_0_0": ["fluid.xsph=0.2", "fluid_box.1.velocity=[0,0,0]"],
    "xsph-0.2_velocity-1_0_0": ["fluid.xsph=0.2", "fluid_box.1.velocity=[1,0,0]"],
}
#: 12 x 12 x 16 = 2,304 particles, 40 frames of 10 steps: a few seconds per
#: bake on one thread, long enough to kill its worker in the middle.
LONG_SCENE: dict[str, Any] = {
    "simulation": {"particle_radius": 0.0125, "time_step": 0.002, "fps": 50, "frames": 40},
    "container": {"min": [0.0, 0.0, 0.0], "max": [0.6, 0.3, 0.5]},
    "fluid_box": [{"min": [0.0, 0.0, 0.0], "max": [0.3, 0.3, 0.4]}],
}


def frames_bytes(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in frame_names(out)}


def read_wedge(out: Path) -> dict[str, Any]:
    return json.loads((out / WEDGE_NAME).read_text())


def statuses(out: Path) -> dict[str, str]:
    return {v["name"]: v["status"] for v in read_wedge(out)["variants"]}


def serial_bake(run_weir, scene: Path, out: Path, sets: list[str],
                threads: int = 1) -> dict[str, bytes]:
    """The frames of ``weir bake --set ...`` with ``threads`` solver threads."""
    args = [a for s in sets for a in ("--set", s)]
    result = run_weir("bake", scene, "--out", out, "--threads", str(threads), "-q", *args)
    assert result.returncode == 0, result.stderr
    return frames_bytes(out)


@pytest.fixture(scope="module")
def cluster() -> Iterator[Any]:
    """A LocalCluster of 2 worker processes on 127.0.0.1, with its dashboard."""
    import logging

    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0",
                           silence_logs=logging.CRITICAL)
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.fixture
def scheduler(cluster) -> str:
    return cluster.scheduler_address


def test_variants_are_every_combination_with_readable_names():
    scene = parse_scene(copy.deepcopy(SMALL_SCENE))
    chosen = variants(scene, [parse_vary(VISCOSITY), parse_vary(VELOCITY)])
    assert [v.name for v in chosen] == list(VARIANTS)
    assert chosen[1].parameters == {"fluid.xsph": 0.01,
                                    "fluid_box.1.velocity": [1, 0, 0]}
    assert chosen[3].scene.fluid.xsph == 0.2
    assert chosen[3].scene.fluid_boxes[0].velocity == (1.0, 0.0, 0.0)
    assert scene.fluid.xsph == 10.0  # the base scene is unchanged
    same_leaf = variants(scene, [parse_vary("fluid_box.1.velocity=[0,0,0],[1,0,0]"),
                                 parse_vary("container.max=[0.6,0.3,0.5]")])
    assert same_leaf[1].name == "velocity-1_0_0_max-0.6_0.3_0.5"


BAD = {
    "unknown key": (["--vary", "fluid.kinematic_viscosty=0.1,0.2"],
                    "--vary fluid.kinematic_viscosty=0.1,0.2: [fluid] unknown key 'kinematic_viscosty' "
                    "(did you mean 'kinematic_viscosity'?)"),
    "value out of range": (["--vary", "fluid.xsph=0.1,1500"],
                           "--vary fluid.xsph=1500: [fluid] xsph = 1500: "
                           "must be between 0 and 1"),
    "wrong type": (["--vary", "simulation.frames=2,many"], '--vary simulation.frames=many: '
                   '[simulation] frames: expected an integer, got the string "many"'),
    "value twice": (["--vary", "fluid.xsph=0.1,0.1"], "the value 0.1 is given twice"),
    "key twice": (["--vary", "fluid.xsph=0.1", "--vary", "fluid.xsph=0.2"],
                  "--vary fluid.xsph is given twice"),
    "no values": (["--vary", "fluid.xsph="], "expected TABLE.KEY=A,B,..."),
    "scheduler and workers": (["--vary", "fluid.xsph=0.1", "--workers", "2",
                               "--scheduler", "tcp://127.0.0.1:1"],
                              "not allowed with argument"),
    "resume of nothing": (["--vary", "fluid.xsph=0.1", "--resume"],
                          "holds no wedge (no wedge.json)"),
}


@pytest.mark.parametrize("options, message", BAD.values(), ids=BAD.keys())
def test_bad_wedge_options_fail_before_any_cluster(run_weir, write_scene, scene_dict, tmp_path,
                                                   options, message):
    out = tmp_path / "wedge"
    start = time.monotonic()
    result = run_weir("wedge", write_scene(scene_dict), "--out", out, *options)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("weir: error: "), result.stderr
    assert message in lines[0]
    assert not out.exists()
    assert time.monotonic() - start < 20


@pytest.mark.slow
def test_2x2_wedge_on_two_local_workers_equals_the_bakes_one_by_one(run_weir, write_scene,
                                                                     scene_dict, tmp_path):
    scene, out = write_scene(scene_dict), tmp_path / "wedge"
    result = run_weir("wedge", scene, "--out", out, "--vary", VISCOSITY, "--vary", VELOCITY,
                      "--workers", "2", timeout=300)
    assert result.returncode == 0, result.stderr
    wedge = read_wedge(out)
    assert wedge["status"] == "complete" and wedge["threads"] == max(1, os.cpu_count() // 2)
    assert statuses(out) == dict.fromkeys(VARIANTS, "complete")
    assert wedge["vary"] == {"fluid.xsph": [0.01, 0.2],
                             "fluid_box.1.velocity": [[0, 0, 0], [1, 0, 0]]}
    assert "weir: Dask dashboard at http://127.0.0.1:" in result.stderr
    assert "4 of 4 variants complete" in result.stderr
    for name in VARIANTS:  # the progress view: one line per variant
        assert re.search(rf"^{re.escape(name)} +complete +frame 3/3$", result.stderr, re.M)
    baked = {}
    for name, sets in VARIANTS.items():
        assert read_manifest(out / name)["status"] == "complete"
        alone = serial_bake(run_weir, scene, tmp_path / "alone" / name, sets, wedge["threads"])
        assert len(alone) == 3
        assert frames_bytes(out / name) == alone, name
        baked[name] = alone["frame_0003.ply"]
    assert len(set(baked.values())) == 4  # each value changes the result


def _wait_for(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = condition()
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _running_with_frames(out: Path):
    try:
        wedge = read_wedge(out)
    except (OSError, ValueError):
        return None
    for v in wedge["variants"]:
        if v["status"] == "running" and v["pid"] and 2 <= v["frames"] < 30:
            return v
    return None


@pytest.mark.slow
def test_a_killed_worker_loses_its_variant_and_resume_completes_it(start_weir, run_weir,
                                                                   write_scene, tmp_path):
    scene, out = write_scene(LONG_SCENE), tmp_path / "wedge"
    args = ("wedge", scene, "--out", out, "--vary", "fluid.xsph=0.01,0.05",
            "--workers", "2", "--threads", "1")
    proc = start_weir(*args)
    victim = _wait_for(lambda: _running_with_frames(out), 120, "a variant at frame 2")
    os.kill(victim["pid"], signal.SIGKILL)
    _, stderr = proc.communicate(timeout=180)
    assert proc.returncode == 1, stderr
    lost, = [name for name, s in statuses(out).items() if s == "lost"]
    assert lost == victim["name"]
    other, = [name for name in statuses(out) if name != lost]
    assert statuses(out)[other] == "complete"
    assert f"weir: variant {lost} lost: its worker {victim['worker']} died at frame" in stderr
    assert "1 of 2 variants complete" in stderr
    partial = read_manifest(out / lost)
    assert partial["status"] == "running" and len(partial["frames"]) < 40
    other_updated = read_manifest(out / other)["updated"]

    result = run_weir(*args[:-2], "--resume", timeout=300)
    assert result.returncode == 0, result.stderr
    assert statuses(out) == {lost: "complete", other: "complete"}
    resumed = read_manifest(out / lost)
    assert resumed["status"] == "complete" and len(resumed["resumed"]) == 1
    assert read_manifest(out / other)["updated"] == other_updated  # not baked again
    xsph = [v["parameters"] for v in read_wedge(out)["variants"]
                 if v["name"] == lost][0]["fluid.xsph"]
    alone = serial_bake(run_weir, scene, tmp_path / "alone", [f"fluid.xsph={xsph}"])
    assert len(alone) == 40
    assert frames_bytes(out / lost) == alone


@pytest.mark.slow
def test_wedge_on_an_existing_scheduler(run_weir, write_scene, scene_dict, tmp_path,
                                        cluster, scheduler):
    scene, out = write_scene(scene_dict), tmp_path / "wedge"
    result = run_weir("wedge", scene, "--out", out, "--vary", "fluid.xsph=0.01,0.2",
                      "--scheduler", scheduler, "-q", timeout=300)
    assert result.returncode == 0, result.stderr
    wedge = read_wedge(out)
    # 2 workers of 1 thread on one host: the cores split between them
    assert wedge["scheduler"] == scheduler
    assert wedge["threads"] == max(1, os.cpu_count() // 2)
    assert statuses(out) == {"xsph-0.01": "complete", "xsph-0.2": "complete"}
    workers = {v["worker"] for v in wedge["variants"]}
    assert all(w and w.startswith("tcp://127.0.0.1:") for w in workers)
    # the dashboard named in wedge.json is the cluster's, and serves its status page
    assert wedge["dashboard"] == cluster.dashboard_link
    with urllib.request.urlopen(wedge["dashboard"], timeout=10) as page:
        html = page.read().decode()
    assert "Dask Diagnostic UI" in html and "needs bokeh" not in html


@pytest.mark.slow
def test_distributed_re_export_equals_the_serial_export(run_weir, write_scene, scene_dict,
                                                        tmp_path, scheduler):
    from test_export import VDB_UUID, real_vdb

    real_vdb()
    scene_dict["simulation"]["frames"] = 4
    baked = tmp_path / "baked"
    assert run_weir("bake", write_scene(scene_dict), "--out", baked, "--threads", "1",
                    "-q").returncode == 0
    serial, spread = tmp_path / "serial", tmp_path / "spread"
    shutil.copytree(baked, serial)
    shutil.copytree(baked, spread)
    result = run_weir("export", serial, "--vdb", "--mesh", "--workers", "1", "-q", timeout=300)
    assert result.returncode == 0, result.stderr
    result = run_weir("export", spread, "--vdb", "--mesh", "--scheduler", scheduler,
                      timeout=300)
    assert result.returncode == 0, result.stderr
    assert "export frame 4/4" in result.stderr and "exported 4 frames" in result.stderr
    for sub in ("vdb", "mesh"):
        names = sorted(p.name for p in (serial / sub).iterdir())
        assert names == sorted(p.name for p in (spread / sub).iterdir()) and len(names) == 4
        for name in names:
            a, b = (serial / sub / name).read_bytes(), (spread / sub / name).read_bytes()
            if sub == "vdb":  # each VDB file has its own random UUID in its header
                a, b = (x[:VDB_UUID.start] + x[VDB_UUID.stop:] for x in (a, b))
            assert a == b, name
    a, b = read_manifest(serial), read_manifest(spread)
    assert a["outputs"] == b["outputs"] and b["export"]["status"] == "complete"
    assert b["export"]["frames"] == [1, 2, 3, 4]


@pytest.mark.slow
def test_ctrl_c_stops_the_bakes_at_a_step_and_resume_finishes_them(run_weir, write_scene,
                                                                   tmp_path):
    scene, out = write_scene(LONG_SCENE), tmp_path / "wedge"
    args = ["wedge", str(scene), "--out", str(out), "--vary",
            "fluid.xsph=0.01,0.05,0.1", "--workers", "2", "--threads", "1", "-q"]

    def terminal():  # its own process group, SIGINT at its default, as in a shell
        os.setsid()
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(weir_command() + args, env=weir_env(), stderr=subprocess.PIPE,
                            text=True, preexec_fn=terminal)
    try:
        _wait_for(lambda: _running_with_frames(out), 120, "a variant at frame 2")
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the workers too
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    wedge = read_wedge(out)
    assert wedge["status"] == "interrupted"
    assert set(statuses(out).values()) == {"interrupted"}
    started = [v["name"] for v in wedge["variants"] if v["message"] != "not started (Ctrl-C)"]
    assert len(started) == 2
    for name in started:  # stopped after a step by the bake itself, not killed
        partial = read_manifest(out / name)
        assert partial["status"] == "interrupted" and len(partial["frames"]) < 40

    result = run_weir(*args, "--resume", timeout=300)
    assert result.returncode == 0, result.stderr
    assert set(statuses(out).values()) == {"complete"}
    alone = serial_bake(run_weir, scene, tmp_path / "alone", ["fluid.xsph=0.01"])
    assert frames_bytes(out / "xsph-0.01") == alone


def test_the_progress_view_redraws_one_line_per_variant_on_a_terminal():
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    scene = parse_scene(copy.deepcopy(SMALL_SCENE))
    chosen = variants(scene, [parse_vary("fluid.xsph=0.01,0.2")])
    report = WedgeReport(Path("w"), chosen, threads=1)
    stream = Terminal()
    view = View(report, stream=stream)
    view.draw(chosen)
    first = stream.getvalue()
    assert first == "xsph-0.01 pending     frame 0/3\nxsph-0.2  pending     frame 0/3\n"
    chosen[0].status, chosen[0].frames, chosen[0].frames_requested = "running", 2, 3
    chosen[0].eta, chosen[0].worker = 75.0, "tcp://127.0.0.1:4000"
    view.draw(chosen)
    # the cursor goes back up the 2 lines and clears them before the new block
    assert stream.getvalue()[len(first):] == (
        "\x1b[2F\x1b[J"
        "xsph-0.01 running     frame 2/3 ETA 0:01:15 on tcp://127.0.0.1:4000\n"
        "xsph-0.2  pending     frame 0/3\n")


@pytest.mark.parametrize("command", ["wedge", "export"])
def test_an_unreachable_scheduler_is_one_clear_line(run_weir, write_scene, scene_dict,
                                                    tmp_path, monkeypatch, command):
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT", "2s")
    out = tmp_path / "out"
    if command == "wedge":
        args = ["wedge", write_scene(scene_dict), "--out", out, "--vary", "fluid.xsph=0.1"]
    else:
        scene_dict["simulation"]["frames"] = 1
        assert run_weir("bake", write_scene(scene_dict), "--out", out, "-q").returncode == 0
        args = ["export", out, "--vdb"]
    before = sorted(p.name for p in out.iterdir()) if out.exists() else None
    result = run_weir(*args, "--scheduler", "tcp://127.0.0.1:1", timeout=60)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("weir: error: cannot reach the Dask scheduler at "
                               "tcp://127.0.0.1:1: ")
    assert "leave out --scheduler" in lines[0]
    assert (sorted(p.name for p in out.iterdir()) if out.exists() else None) == before


@pytest.mark.slow
def test_a_variant_that_blows_up_is_reported_and_the_other_completes(run_weir, write_scene,
                                                                     scene_dict, tmp_path):
    out = tmp_path / "wedge"
    # 30 m/s crosses more than half the support radius (0.05 m) in one fixed 2 ms step
    scene_dict["simulation"]["adaptive"] = False
    result = run_weir("wedge", write_scene(scene_dict), "--out", out, "--vary",
                      "fluid_box.1.velocity=[0,0,0],[30,0,0]", "-q", timeout=300)
    assert result.returncode == 1
    assert statuses(out) == {"velocity-0_0_0": "complete", "velocity-30_0_0": "failed"}
    failed, = [v for v in read_wedge(out)["variants"] if v["status"] == "failed"]
    assert failed["message"].startswith("simulation blew up at frame 1 (step 1")
    assert f"weir: variant velocity-30_0_0 failed: {failed['message']}" in result.stderr
    assert "1 of 2 variants complete" in result.stderr
    assert read_manifest(out / "velocity-30_0_0")["status"] == "failed"


@pytest.mark.slow
def test_resume_with_more_frames_extends_the_complete_variants(run_weir, write_scene,
                                                               scene_dict, tmp_path):
    scene, out = write_scene(scene_dict), tmp_path / "wedge"
    args = ("wedge", scene, "--out", out, "--vary", "fluid.xsph=0.01,0.2", "-q")
    assert run_weir(*args, timeout=300).returncode == 0
    result = run_weir(*args, "--resume", "--frames", "5", timeout=300)
    assert result.returncode == 0, result.stderr
    threads = read_wedge(out)["threads"]
    for name, value in (("xsph-0.01", "0.01"), ("xsph-0.2", "0.2")):
        manifest = read_manifest(out / name)
        assert manifest["frames"] == [1, 2, 3, 4, 5] and manifest["resumed"][0]["from_frame"] == 3
        alone = serial_bake(run_weir, scene, tmp_path / name,
                            [f"fluid.xsph={value}", "simulation.frames=5"], threads)
        assert frames_bytes(out / name) == alone
