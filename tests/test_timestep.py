"""Adaptive time steps (``weir.timestep``, issue 19): frames on their times,
a resume that writes the same bytes, impacts that a fixed step cannot land,
a dam break that matches the fixed-step one, and the scene's checks."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import toml_dumps
from weir.bake import bake
from weir.errors import SimulationError, WeirError
from weir.ply import read_ply
from weir.scene import SceneError, load_scene, parse_scene
from weir.timestep import Steps
from weir.validation import measure

R = 0.004
#: A 0.1 m cube of water 0.15 m above the floor (1,728 particles): it meets
#: the floor at 1.7 m/s, 0.21 of the spacing in a step of 1 ms.
DROP = {"simulation": {"particle_radius": R, "time_step": 0.001, "fps": 25, "frames": 7,
                       "threads": 2, "adaptive": False},
        "container": {"min": [0.0, 0.0, 0.0], "max": [0.3, 0.2, 0.3]},
        "fluid_box": [{"min": [0.05, 0.05, 0.15], "max": [0.15, 0.15, 0.25]}]}


def adaptive(table: dict, **keys) -> dict:
    return {**table, "simulation": {**table["simulation"], "adaptive": True, **keys}}


def write(folder: Path, table: dict) -> Path:
    path = folder / "scene.toml"
    path.write_text(toml_dumps(table))
    return path


def lines(out: Path) -> list[dict]:
    return [json.loads(t)["stats"] for t in (out / "frames.jsonl").read_text().splitlines()]


# -- the sizes -----------------------------------------------------------------

def test_steps_land_on_the_frame_and_leave_no_sliver():
    scene = parse_scene(adaptive(DROP))
    sizes = Steps(scene, type("P", (), {"spacing": 2 * R, "support_radius": 4 * R,
                                        "particle_radius": R, "viscosity": 1e-6,
                                        "xsph": 10.0,
                                        "min_iterations": 3, "max_iterations": 50,
                                        "density_error": 0.01,
                                        "density_error_p99": 0.01})())
    frame = 1.0 / 25
    for proposal in (0.0004, 0.0011, 0.007, 0.015, 0.03, 0.05):
        sizes.proposal, t, steps = proposal, 0.0, []
        while t < frame:
            dt, t = sizes.size(len(steps) + 1, t, 1)
            steps.append(dt)
        assert t == frame  # exactly, not to rounding
        assert min(steps) >= min(0.5 * proposal, frame) * (1 - 1e-12)
        assert max(steps) <= proposal * (1 + 1e-12)


def test_an_adaptive_bake_lands_on_frame_times_and_its_steps_follow_the_flow(tmp_path):
    result = bake(parse_scene(adaptive(DROP)), tmp_path / "bake", progress=False)
    stats = lines(tmp_path / "bake")
    for s in stats:  # each frame's steps fill 1 / fps
        assert s["steps"] * s["time_step_mean"] == pytest.approx(0.04, rel=1e-12)
    # in free fall the force condition sets the step, 0.25 sqrt(d / g) = 7.1 ms,
    # and the frame is split into equal steps within it: 6 of 6.7 ms
    bound = 0.25 * math.sqrt(2 * R / 9.81)
    assert stats[1]["time_step_max"] == pytest.approx(0.04 / math.ceil(0.04 / bound), rel=1e-3)
    # the impact (frame 5) takes steps of well under a millisecond
    assert stats[4]["time_step_min"] < 0.0005 < stats[0]["time_step_max"]
    assert all(s.density_error_p99 < 0.01 and s.density_error_avg < 0.01 for s in result.stats)
    state = np.load(next((tmp_path / "bake").rglob("state_0007.npz")))
    clock = json.loads(state["meta"].tobytes())["clock"]
    assert clock[0] == 7 / 25  # the time reached, exactly
    record = json.loads((tmp_path / "bake" / "manifest.json").read_text())
    assert record["steps_per_frame"] is None
    assert record["adaptive"]["steps"] == sum(s["steps"] for s in stats)
    assert record["adaptive"]["retried"] == sum(s["retries"] for s in stats) >= 1
    # the speed limit is each step's, 0.5 h / dt: given from the longest step to the shortest
    assert record["derived"]["max_speed_allowed"] is None
    lo, hi = record["adaptive"]["min_time_step"], record["adaptive"]["max_time_step"]
    assert record["adaptive"]["max_speed_allowed"] == pytest.approx([2 * R / hi, 2 * R / lo])
    assert record["adaptive"]["viscous_time_step"] == pytest.approx(0.125 * (2 * R) ** 2 / 1e-6)


def test_the_progress_line_shows_each_frames_steps(tmp_path):
    from conftest import run_command

    path = write(tmp_path, adaptive({**DROP, "simulation": {**DROP["simulation"],
                                                            "frames": 2}}))
    result = run_command("bake", path, "--out", tmp_path / "bake")
    assert result.returncode == 0, result.stderr
    assert "of adaptive steps of 1.56e-05 to 0.04 s" in result.stderr
    first = next(line for line in result.stderr.splitlines() if line.startswith("frame 1/2"))
    # last on the line, where a narrow terminal cuts it before the ETA:
    # 1 ms, then up by 1.5 a step; what is left of the frame in equal steps
    # within the force condition's 7.1 ms
    assert "| ETA " in first and first.endswith("| 9 steps of 1-6.9 ms")


@pytest.mark.parametrize("solid, sampling", [(None, "even"), ("nie", "even"), ("nie", "random"),
                                             ("ihmsen", "even"), ("ihmsen", "random")])
def test_a_flat_drop_that_blows_up_at_a_fixed_step_lands_with_adaptive_ones(tmp_path, solid,
                                                                            sampling):
    # onto the floor, or onto a box standing on it (the cube then falls 0.07 m)
    table = {**DROP, "simulation": {**DROP["simulation"], "frames": 10}}
    if solid:
        table["simulation"]["method"] = solid
        table["obstacle"] = [{"shape": "box", "scale": [0.12, 0.12, 0.08],
                              "translation": [0.1, 0.1, 0.04], "sampling": sampling}]
    if solid is None:
        with pytest.raises(SimulationError, match="blew up"):
            bake(parse_scene(table), tmp_path / "fixed", progress=False)
    result = bake(parse_scene(adaptive(table)), tmp_path / "adaptive", progress=False)
    fall = 0.15 if solid is None else 0.07
    mass = 1000.0 * 0.1**3
    assert result.stats[-1].kinetic_energy < 0.5 * mass * 9.81 * fall
    assert max(s.leaks for s in result.stats) == 0
    assert sum(s.retries for s in result.stats) >= 1
    assert all(s.density_error_p99 < 0.01 for s in result.stats)
    for path in sorted((tmp_path / "adaptive").glob("frame_*.ply")) if solid else ():
        f = read_ply(path)  # over the box, never in it
        footprint = (np.abs(f["x"] - 0.1) < 0.06) & (np.abs(f["y"] - 0.1) < 0.06)
        assert footprint.any() and f["z"][footprint].min() >= 0.08


def test_two_cubes_meeting_head_on_land(tmp_path):
    # 0.85 m/s each: a fixed step of 1 ms closes 0.21 of the spacing a step and blows up
    table = {"simulation": {"particle_radius": R, "time_step": 0.001, "fps": 50, "frames": 3,
                            "gravity": [0.0, 0.0, 0.0], "threads": 2, "adaptive": False},
             "container": {"min": [0.0, 0.0, 0.0], "max": [1.2, 1.0, 1.0]},
             "fluid_box": [{"min": [0.3, 0.3, 0.3], "max": [0.396, 0.396, 0.396],
                            "velocity": [0.85, 0.0, 0.0]},
                           {"min": [0.412, 0.3, 0.3], "max": [0.508, 0.396, 0.396],
                            "velocity": [-0.85, 0.0, 0.0]}]}
    with pytest.raises(SimulationError, match="blew up"):
        bake(parse_scene(table), tmp_path / "fixed", progress=False)
    result = bake(parse_scene(adaptive(table)), tmp_path / "adaptive", progress=False)
    assert all(s.density_error_p99 < 0.01 for s in result.stats)
    last = read_ply(tmp_path / "adaptive" / "frame_0003.ply")
    # momentum along x stays zero: equal and opposite
    assert abs(last["vx"].mean()) < 1e-3


@pytest.mark.slow
def test_an_adaptive_dam_break_matches_the_fixed_step_one(tmp_path):
    # the validation's quick dam break (column a = 0.146 m, 2a high, a slice
    # four spacings thick) to T = t sqrt(2 g / a) = 2.03
    a, d = 0.146, 2 * R
    table = {"simulation": {"particle_radius": R, "time_step": 0.0005, "fps": 200,
                            "frames": 35, "threads": 2, "adaptive": False},
             "container": {"min": [0, 0, 0], "max": [4 * a, 4 * d, 2.5 * a]},
             "fluid_box": [{"min": [0, 0, 0], "max": [a, 4 * d, 2 * a]}]}
    fronts = {}
    for name, t in (("fixed", table), ("adaptive", adaptive(table))):
        result = bake(parse_scene(t), tmp_path / name, progress=False)
        last = read_ply(tmp_path / name / "frame_0035.ply")
        fronts[name] = measure.front_position(np.stack([last["x"], last["y"], last["z"]], 1), d)
        assert all(s.density_error_avg < 0.01 and s.density_error_p99 < 0.01
                   for s in result.stats)
    assert fronts["adaptive"] == pytest.approx(fronts["fixed"], rel=0.02)
    stats = lines(tmp_path / "adaptive")
    assert sum(s["steps"] for s in stats) < 350  # the fixed bake's 350


@pytest.mark.slow
def test_an_adaptive_bake_killed_resumes_identically(tmp_path):
    from conftest import killed_and_resumed

    table = adaptive({**DROP, "simulation": {**DROP["simulation"], "frames": 8},
                      "output": {"state_every": 1}})
    whole = killed_and_resumed(write(tmp_path, table), tmp_path, 8, 4)

    def sizes(folder):
        return [(s["steps"], s["time_step_min"], s["time_step_max"], s["retries"])
                for s in lines(folder)]
    assert sizes(tmp_path / "bake") == sizes(whole)
    assert sum(s["retries"] for s in lines(whole)) >= 1  # the retried steps replayed too


# -- the scene -------------------------------------------------------------------

@pytest.mark.parametrize("keys, message", [
    ({"cfl": 0.3}, "cfl applies to adaptive steps only: set adaptive = true, or remove it"),
    ({"max_time_step": 0.01}, "max_time_step applies to adaptive steps only"),
    ({"adaptive": True, "min_time_step": 0.002}, "must lie between min_time_step"),
    ({"adaptive": True, "max_time_step": 0.0005}, "must lie between min_time_step"),
    ({"adaptive": True, "max_time_step": 0.05}, "longer than a frame"),
    ({"adaptive": True, "cfl": 2.0}, "cfl"),
    ({"adaptive": True, "min_time_step": 0.01, "max_time_step": 0.005},
     r"min_time_step \(0.01 s\) is above max_time_step \(0.005 s\)"),
])
def test_bad_adaptive_keys_are_refused_with_the_fix(keys, message):
    table = {**DROP, "simulation": {**DROP["simulation"], **keys}}
    with pytest.raises(SceneError, match=message):
        parse_scene(table)


def test_a_fixed_step_scene_keeps_its_hash_keys():
    from weir import state

    fixed = parse_scene(DROP).to_dict()
    assert fixed["simulation"]["adaptive"] is False and "cfl" not in fixed["simulation"]
    # a fixed-step bake from before adaptive steps (no adaptive key) hashes the same
    before = {**fixed, "simulation": {k: v for k, v in fixed["simulation"].items()
                                      if k != "adaptive"}}
    assert state.scene_hash(before) == state.scene_hash(fixed)
    assert parse_scene(before).simulation.adaptive  # read now, it is adaptive: another scene
    keys = parse_scene(adaptive(DROP)).to_dict()["simulation"]
    assert keys["adaptive"] is True and keys["cfl"] == 0.4
    # bounds written as their defaults are the defaults: a resume still matches
    explicit = parse_scene(adaptive(DROP, min_time_step=0.001 / 64, max_time_step=0.04))
    assert explicit.to_dict() == parse_scene(adaptive(DROP)).to_dict()


def test_a_solver_set_to_a_step_matches_one_made_with_it_and_its_state_goes_back():
    from weir.core import Solver, SolverParams

    g = (np.arange(10) + 0.5) * 2 * R
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)

    def solver(dt):
        return Solver(SolverParams(particle_radius=R, time_step=dt, box_min=(0, 0, 0),
                                   box_max=(0.1, 0.1, 0.2), threads=2), x)

    made, changed = solver(0.0005), solver(0.002)
    changed.set_time_step(0.0005)
    assert changed.delta == made.delta and changed.time_step == 0.0005
    changed.save()
    pos, ids = changed.pos.copy(), changed.ids.copy()
    for _ in range(5):
        made.step()
        changed.step()
    assert np.array_equal(made.pos, changed.pos) and np.array_equal(made.vel, changed.vel)
    assert not np.array_equal(changed.pos, pos)
    changed.restore()
    assert np.array_equal(changed.pos, pos) and np.array_equal(changed.ids, ids)
    changed.step()  # from the state put back: the same step as the first
    first = solver(0.0005)
    first.step()
    assert np.array_equal(changed.pos, first.pos)
    with pytest.raises(Exception, match="time_step must be > 0"):
        changed.set_time_step(0.0)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_a_paddle_pushes_water_with_adaptive_steps_and_none_crosses_it(tmp_path, method):
    # the animated paddle of test_motion.py, randomly sampled: each retried
    # step moves it again, to where the shorter step ends
    from test_motion import PADDLE

    text = (PADDLE.replace('scale = [0.05, 0.3, 0.3]', 'scale = [0.05, 0.3, 0.3]\nsampling = "random"')
            .replace("frames = 10", "frames = 5"))
    ahead = {}
    for name, scene in (("fixed", text.replace("time_step = 0.001",
                                               "time_step = 0.001\nadaptive = false")),
                        ("adaptive", text)):
        path = tmp_path / f"{name}.toml"
        path.write_text(scene)
        result = bake(load_scene(path, {"simulation": {"method": method, "threads": 2}}),
                      tmp_path / name, progress=False)
        last = read_ply(tmp_path / name / "frame_0005.ply")  # t = 0.2 s: the paddle at x = 0.4 m
        x, z = last["x"], last["z"]
        if name == "adaptive":
            assert all(s.leaks == 0 for s in result.stats)
            assert not np.any((np.abs(x - 0.4) < 0.025 - 0.0125) & (z > 0.05) & (z < 0.35))
            assert z[(x > 0.275) & (x < 0.375)].max() < 0.13
            assert sum(s.steps for s in result.stats) < 200  # the fixed bake's 200
        ahead[name] = z[(x > 0.425) & (x < 0.525)].max()
    # The water ahead rises from 0.15 m as with fixed steps, within 10 %
    # (measured: 0.296 against 0.326 m for nie, 0.399 against 0.426 for the
    # baseline, in 54-60 steps of about 3.5 ms: the longer steps' own
    # damping, the same with XSPH off, 0.322 against 0.348).
    assert ahead["adaptive"] > 0.9 * ahead["fixed"] and ahead["fixed"] > 0.3


def test_a_threshold_no_step_can_meet_stops_the_bake_and_names_it(tmp_path):
    # water at rest reads 0.005 % at its 99th percentile: no step size meets 1e-5 %
    table = adaptive({**DROP, "simulation": {**DROP["simulation"], "frames": 1,
                                             "density_error": 1e-7, "density_error_p99": 1e-7,
                                             "max_iterations": 5}})
    with pytest.raises(SimulationError, match=r"did not converge at frame 1 \(step 1 of .*"
                                              r"halving it would pass min_time_step = 1.56e-05 s"
                                              r".*density_error_p99 = 1e-07; raise those "
                                              r"thresholds or max_iterations"):
        bake(parse_scene(table), tmp_path / "bake", progress=False)


def test_a_fixed_step_bake_resumed_under_the_adaptive_default_says_what_to_add(tmp_path):
    """A bake made with fixed steps, before adaptive ones were the default,
    resumed from a scene file without ``adaptive``: the scene now reads as
    adaptive, and the refusal says to add adaptive = false."""
    table = {**DROP, "simulation": {**DROP["simulation"], "frames": 2}}
    out = tmp_path / "bake"
    bake(parse_scene(table), out, frames=1, progress=False)
    unset = {**table, "simulation": {k: v for k, v in table["simulation"].items()
                                     if k != "adaptive"}}
    with pytest.raises(WeirError, match=r"\(\[simulation\] adaptive\); it "
                                        r"took fixed steps; .* add adaptive = false to "
                                        r"\[simulation\]"):
        bake(parse_scene(unset), out, progress=False, resume=True)
    assert bake(parse_scene(table), out, progress=False, resume=True).status == "complete"
