"""Viscosity in physical units (issue 19): Morris et al.'s term with the
kinematic viscosity, no slip at the walls and the solids, the same flow at
any time step, and XSPH as a smoothing at a rate, not per step."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from weir.bake import bake
from weir.core import Solver, SolverParams
from weir.ply import read_ply
from weir.scene import SceneError, parse_scene
from weir.timestep import Steps
from weir.validation import measure

R = 0.002
W = 0.04        # the duct's width: 10 spacings
NU = 4e-3       # m^2/s; the viscous step limit 0.125 (2r)^2 / nu is 0.5 ms
G = 9.81


def duct_shape(y, z, width: float, terms: int = 100):
    """Flow in a square duct [0, width]^2 under a unit pressure gradient and
    viscosity, u(y, z): the Fourier series of fully developed duct flow
    (White, "Viscous Fluid Flow", section 3-3), without its factor
    16 a^2 / pi^3, a the half-width."""
    a = width / 2
    u = 0.0
    for n in range(1, 2 * terms, 2):
        u = u + ((-1) ** ((n - 1) // 2) / n**3
                 * (1 - np.cosh(n * np.pi * (y - a) / (2 * a)) / np.cosh(n * np.pi / 2))
                 * np.cos(n * np.pi * (z - a) / (2 * a)))
    return u


def duct_speed(y, z, width: float = W, nu: float = NU):
    """The fully developed speed of liquid falling under gravity through a
    square duct with no-slip sides, m/s (a vertical Poiseuille flow)."""
    return 16 * (width / 2) ** 2 * G / nu / np.pi**3 * duct_shape(y, z, width)


def falling_duct(walls: str, sampling: str = "even", method: str = "nie") -> dict:
    """A column of liquid 0.2 m tall falling through a vertical square duct
    of the container's walls or of four solid boxes, 0.16 s (8 times the
    slowest mode's decay time, W^2 / (2 pi^2 nu))."""
    table = {"simulation": {"particle_radius": R, "time_step": 0.0005, "fps": 100,
                            "frames": 16, "gravity": [0.0, 0.0, -G], "threads": 2,
                            "method": method},
             "fluid": {"kinematic_viscosity": NU, "xsph": 0.0},
             "container": {"min": [0.0, 0.0, 0.0], "max": [W, W, 0.4]},
             "fluid_box": [{"min": [0.0, 0.0, 0.16], "max": [W, W, 0.36]}]}
    if walls == "solids":
        table["container"] = {"min": [-0.03, -0.03, 0.0], "max": [W + 0.03, W + 0.03, 0.4]}
        table["obstacle"] = [
            {"shape": "box", "translation": list(c), "scale": list(s), "sampling": sampling}
            for c, s in (((-0.01, W / 2, 0.2), (0.02, 0.1, 0.4)),
                         ((W + 0.01, W / 2, 0.2), (0.02, 0.1, 0.4)),
                         ((W / 2, -0.01, 0.2), (W, 0.02, 0.4)),
                         ((W / 2, W + 0.01, 0.2), (W, 0.02, 0.4)))]
    return table


def profile(frame: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Across the duct's middle (|y - W/2| < 2.5 r, the column's middle
    40 %): per layer of x, the mean x, the speed down and the duct's."""
    x, y, z, v = frame["x"], frame["y"], frame["z"], -frame["vz"]
    lo, hi = z.min(), z.max()
    mid = (z > lo + 0.3 * (hi - lo)) & (z < hi - 0.3 * (hi - lo)) & (np.abs(y - W / 2) < 2.5 * R)
    rows = []
    for left in np.arange(0.0, W - 1e-9, 2 * R):
        m = mid & (x >= left) & (x < left + 2 * R)
        assert m.sum() >= 20
        rows.append((x[m].mean(), v[m].mean(), duct_speed(y[m], x[m]).mean()))
    return tuple(np.array(c) for c in zip(*rows))


@pytest.mark.parametrize("walls,sampling", [("walls", "even"), ("solids", "even"),
                                            ("solids", "random")])
def test_a_column_falls_through_a_duct_at_the_poiseuille_profile(tmp_path, walls, sampling):
    """Vertical Poiseuille flow: gravity against the viscous stress of four
    no-slip sides. The speed across the duct's middle matches the analytic
    profile within 5 % of its peak (0.284 m/s), in every layer, from the
    wall's to the centre's: the absolute viscosity and the no-slip walls.
    (Boxes have no dense vertices, so "vertices" sampling does not apply.)"""
    bake(parse_scene(falling_duct(walls, sampling)), tmp_path / "b", progress=False)
    x, got, want = profile(read_ply(tmp_path / "b" / "frame_0016.ply"))
    peak = duct_speed(W / 2, W / 2)
    assert peak == pytest.approx(0.2947 * G * (W / 2) ** 2 / NU, rel=1e-3)  # the textbook's
    assert np.max(np.abs(got - want)) < 0.05 * peak, (x, got, want)
    assert got[0] < 0.3 * peak  # the layer beside the wall is held, not slipping


def test_without_viscosity_the_column_falls_freely(tmp_path):
    """The profile above is the viscosity's: with nu = 0 the same column
    falls as one, at g t within 2 % after 0.1 s."""
    table = falling_duct("walls")
    table["fluid"] = {"kinematic_viscosity": 0.0, "xsph": 0.0}
    table["simulation"]["frames"] = 10
    bake(parse_scene(table), tmp_path / "b", progress=False)
    x, got, _ = profile(read_ply(tmp_path / "b" / "frame_0010.ply"))
    assert np.allclose(got, G * 0.1, rtol=0.02)


def dam(step: float, nu: float, xsph: float = 10.0) -> dict:
    """A viscous dam break: 0.1 x 0.1 x 0.2 m of liquid (r = 4 mm) released
    in a 0.5 m tank, to T = t sqrt(2 g / a) = 2.5 (a = 0.1 m: 0.25 s)."""
    return {"simulation": {"particle_radius": 0.004, "time_step": step, "fps": 40, "frames": 10,
                           "threads": 2, "adaptive": False},
            "fluid": {"kinematic_viscosity": nu, "xsph": xsph},
            "container": {"min": [0.0, 0.0, 0.0], "max": [0.5, 0.1, 0.3]},
            "fluid_box": [{"min": [0.0, 0.0, 0.0], "max": [0.1, 0.1, 0.2]}]}


def front(out) -> float:
    frame = read_ply(out / "frame_0010.ply")
    return measure.front_position(np.column_stack([frame["x"], frame["y"], frame["z"]]), 0.008)


@pytest.mark.slow
def test_a_viscous_dam_break_flows_the_same_at_two_time_steps(tmp_path):
    """The same nu at steps of 1 and 0.5 ms: the fronts agree within 2 %
    (issue 19). The viscosity slows the front measurably: the inviscid one
    is ahead by more than 10 %."""
    fronts = {}
    for step, nu in ((0.001, 5e-3), (0.0005, 5e-3), (0.001, 0.0)):
        out = tmp_path / f"{step}_{nu}"
        bake(parse_scene(dam(step, nu)), out, progress=False)
        fronts[step, nu] = front(out)
    assert fronts[0.001, 5e-3] == pytest.approx(fronts[0.0005, 5e-3], rel=0.02)
    assert fronts[0.001, 0.0] > 1.1 * fronts[0.001, 5e-3]


def test_xsph_smooths_at_a_rate_not_per_step():
    """XSPH at 50 1/s on particles with random velocities (spread to 1.25
    spacings, so that no pressure acts; g = 0, nu = 0): after 0.02 s their
    velocities' spread is the same at steps of 1 and 0.25 ms, within 1 %,
    and it has shrunk: the smoothing is a rate. (Per step, as before issue
    19, the shorter step would have smoothed four times as often.)"""
    rng = np.random.default_rng(3)
    n = 6
    grid = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = (grid * 0.025 + 0.02).astype(np.float32)
    vel = rng.normal(0.0, 0.2, pos.shape).astype(np.float32)
    spread = {}
    for dt in (0.001, 0.00025):
        s = Solver(SolverParams(particle_radius=0.01, time_step=dt, box_min=(0, 0, 0),
                                box_max=(0.2, 0.2, 0.2), viscosity=0.0, xsph=50.0,
                                gravity=(0.0, 0.0, 0.0), threads=1), pos, vel)
        for _ in range(round(0.02 / dt)):
            s.step()
        spread[dt] = float(np.std(s.vel - s.vel.mean(axis=1, keepdims=True)))
    assert spread[0.001] == pytest.approx(spread[0.00025], rel=0.01)
    assert spread[0.001] < 0.85 * float(np.std(vel - vel.mean(axis=0)))


def test_adaptive_steps_keep_to_the_viscous_limit(tmp_path):
    """Honey-like liquid with adaptive steps: no step is longer than
    0.125 (2r)^2 / nu, which is shorter here than the force condition's."""
    table = dam(0.00015, 0.05)
    table["simulation"].update(adaptive=True, frames=2)
    scene = parse_scene(table)
    limit = 0.125 * (2 * 0.004) ** 2 / 0.05
    assert limit == pytest.approx(1.6e-4)
    bake(scene, tmp_path / "b", progress=False)
    rows = [json.loads(t)["stats"] for t in (tmp_path / "b" / "frames.jsonl").read_text()
            .splitlines()]
    assert max(r["time_step_max"] for r in rows) <= limit * (1 + 1e-9)
    assert rows[-1]["time_step_mean"] > 0.9 * limit


def test_the_old_viscosity_key_is_refused_with_the_new_keys():
    table = dam(0.001, 0.0)
    table["fluid"] = {"viscosity": 0.01}
    with pytest.raises(SceneError, match="viscosity is no longer a key: use "
                       r"kinematic_viscosity in m\^2/s \(water 1e-6"):
        parse_scene(table)


@pytest.mark.parametrize("adaptive,message", [
    (False, r"time_step = 0.001 s is longer than the 0.00032 s that \[fluid\] "
            r"kinematic_viscosity = 0.025 m\^2/s allows at particle_radius = 0.004 m "
            r"\(0.125 \(2r\)\^2 / nu, Morris et al. 1997\); set time_step to at most "
            r"0.00032 s or adaptive = true, or lower the viscosity"),
    (True, r"time_step = 0.001 s, the first step, is longer than the 0.00032 s")])
def test_a_step_beyond_the_viscous_limit_is_refused(adaptive, message):
    table = dam(0.001, 0.025)
    table["simulation"]["adaptive"] = adaptive
    with pytest.raises(SceneError, match=message):
        parse_scene(table)


def test_fluid_defaults_to_water_with_the_old_smoothing():
    fluid = parse_scene({k: v for k, v in dam(0.001, 0.0).items() if k != "fluid"}).fluid
    assert (fluid.kinematic_viscosity, fluid.xsph) == (1e-6, 10.0)


def test_the_steps_know_the_viscous_limit():
    def steps(nu: float) -> Steps:
        table = dam(0.0001, nu)
        table["simulation"]["adaptive"] = True
        return Steps(parse_scene(table), SolverParams(
            particle_radius=0.004, time_step=0.0001, box_min=(0, 0, 0), box_max=(1, 1, 1),
            viscosity=nu))
    assert steps(0.01).viscous == pytest.approx(0.125 * 0.008**2 / 0.01)
    assert math.isinf(steps(0.0).viscous)


def test_adaptive_steps_keep_to_xsph_rather_than_refuse_a_long_frame(tmp_path):
    """At 5 fps a frame is 0.2 s, twice what the default xsph (10 1/s)
    allows a step: the scene is accepted and no step is longer than 0.1 s;
    a fixed step that long is refused."""
    table = dam(0.001, 0.0)
    table["simulation"].update(adaptive=True, fps=5, frames=1)
    table["container"]["max"] = [0.5, 0.1, 0.3]
    table["fluid_box"] = [{"min": [0.0, 0.0, 0.0], "max": [0.5, 0.1, 0.008]}]  # one layer at rest
    scene = parse_scene(table)
    assert Steps(scene, SolverParams(particle_radius=0.004, time_step=0.001, box_min=(0, 0, 0),
                                     box_max=(1, 1, 1), xsph=10.0)).smoothing == pytest.approx(0.1)
    bake(scene, tmp_path / "b", progress=False)
    row = json.loads((tmp_path / "b" / "frames.jsonl").read_text().splitlines()[0])["stats"]
    assert row["time_step_max"] <= 0.1 and row["steps"] * row["time_step_mean"] == pytest.approx(0.2)
    table["simulation"].update(adaptive=False, time_step=0.2)
    with pytest.raises(SceneError, match=r"xsph = 10 1/s would smooth more than a particle's "
                                         r"whole velocity in a step of 0.2 s \(time_step\)"):
        parse_scene(table)
