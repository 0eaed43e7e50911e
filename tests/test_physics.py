"""Physics of the PCISPH core with numbers: hydrostatics and a dam break."""
import numpy as np
import pytest

from weir.core import Solver, SolverParams

R = 0.0125
D = 2 * R
G = 9.81


def lattice(nx, ny, nz, origin=(0.0, 0.0, 0.0)):
    """(n, 3) particle centres of a block at rest spacing starting at origin."""
    axes = [origin[k] + R + D * np.arange(m) for k, m in enumerate((nx, ny, nz))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def settle(nx, nz, steps, **kw):
    params = SolverParams(particle_radius=R, time_step=0.001, box_min=(0, 0, 0),
                          box_max=(nx * D, nx * D, nz * D + 0.2), xsph=50.0, **kw)
    sim = Solver(params, lattice(nx, nx, nz))
    stats = [sim.step() for _ in range(steps)]
    return sim, stats


@pytest.fixture(scope="module")
def column():
    return settle(8, 16, 1500)


def test_column_at_rest_is_incompressible(column):
    sim, stats = column
    last = stats[-100:]
    assert max(s.avg_density_error for s in last) < 0.01
    assert max(s.max_density_error for s in last) < 0.05


def test_column_pressure_is_hydrostatic(column):
    sim, _ = column
    height = 16 * D
    depth = height - sim.pos[2]
    expected = 1000.0 * G * depth
    deep = depth > 2 * D  # below the top layers
    ratio = sim.pressure[deep].mean() / expected[deep].mean()
    assert abs(ratio - 1.0) < 0.10
    # and layer by layer
    for lo in np.arange(2 * D, height - D, 2 * D):
        layer = (depth >= lo) & (depth < lo + 2 * D)
        assert abs(sim.pressure[layer].mean() / expected[layer].mean() - 1.0) < 0.10, lo


def test_column_comes_to_rest(column):
    sim, stats = column
    speed = np.linalg.norm(sim.vel, axis=0)
    assert stats[-1].max_speed < 0.1          # m/s; free fall over one spacing: 0.7
    assert np.median(speed) < 0.02
    # No convection roll: a roll rises in the middle and sinks at the walls
    # (0.07-0.15 m/s before the walls' hydrostatic support, walls.c).
    x, y = sim.pos[0], sim.pos[1]
    middle = (x > 2 * D) & (x < 6 * D) & (y > 2 * D) & (y < 6 * D)
    assert abs(sim.vel[2][middle].mean()) < 0.01


@pytest.mark.parametrize("kind", ["cubic", "wendland"])
def test_fluid_beside_the_walls_is_held_as_fluid_amid_fluid(kind):
    """A block flush with the four walls and the floor, settled (its
    velocities zeroed after each of 500 steps), then stepped from rest: the
    acceleration a = v / dt beside a wall, on an edge and in a corner, the
    top layer's included, and in the middle, and the largest speed 0.1 s
    after release. With the walls as tables alone (one pressure, the
    hydrostatic part for a linear field) the particles beside a wall sank
    at up to 1.2 m/s^2 (Wendland 1.0), those in the middle at 0.6 (0.5),
    and the block moved at 0.06-0.07 m/s after 0.1 s. Measured with the
    mirror images: 0.070 beside and 0.107 in the middle (Wendland 0.073 and
    0.081), 0.0056 m/s after 0.1 s for both."""
    nx, nz = 20, 8
    params = SolverParams(particle_radius=R, time_step=0.001, box_min=(0, 0, 0),
                          box_max=(nx * D, nx * D, 0.6), kernel=kind)
    sim = Solver(params, lattice(nx, nx, nz))
    for _ in range(500):
        sim.step()
        sim.vel[:] = 0.0
    sim.step()
    a = sim.velocities() / params.time_step
    x = sim.positions()
    beside = np.min(np.minimum(x[:, :2], nx * D - x[:, :2]), axis=1) < D
    assert beside.sum() == 4 * (nx - 1) * nz
    speed = np.linalg.norm(a, axis=1)
    assert speed[beside].max() < 0.15 and speed[~beside].max() < 0.15
    for _ in range(99):
        last = sim.step()
    assert last.max_speed < 0.01


def params_weight(sim):
    return sim.params.particle_mass * G


def dam_break(threads, steps=300, min_iterations=3):
    params = SolverParams(particle_radius=R, time_step=0.001, box_min=(0, 0, 0),
                          box_max=(0.8, 0.3, 0.5), threads=threads,
                          min_iterations=min_iterations)
    sim = Solver(params, lattice(10, 12, 16))
    stats, energy = [], []
    weight = params.particle_mass * G
    for _ in range(steps):
        stats.append(sim.step())
        energy.append(stats[-1].kinetic_energy + weight * float(sim.pos[2].sum()))
        assert np.all(sim.pos >= np.array(params.box_min, np.float32)[:, None])
        assert np.all(sim.pos <= np.array(params.box_max, np.float32)[:, None])
    order = np.argsort(sim.ids)
    sim.energy = (weight * float(lattice(10, 12, 16)[:, 2].sum()), np.array(energy))
    return sim, stats, sim.pos[:, order], sim.vel[:, order]


@pytest.fixture(scope="module")
def dam_runs():
    return dam_break(1), dam_break(1), dam_break(2)


def test_dam_break_stays_in_container_and_conserves_particles(dam_runs):
    sim, stats, pos, _ = dam_runs[0]
    assert sim.n == 10 * 12 * 16
    assert np.array_equal(np.sort(sim.ids), np.arange(sim.n))
    # the mass of rho0 times the block's volume, to the 3e-5 of the lattice mass
    assert sim.n * sim.params.particle_mass == pytest.approx(1000.0 * 10 * 12 * 16 * D**3,
                                                             rel=3e-5)
    assert np.isfinite(pos).all()
    # the dam did break: the front moved well beyond the initial 0.25 m
    assert pos[0].max() > 0.5
    # No energy from nowhere: kinetic plus potential energy never rises above
    # the start (measured: within 1 mJ of 58.9 J, of which 35.6 J of
    # potential energy is released and 4.5 J dissipated by 0.3 s).
    start, energy = sim.energy
    assert energy.max() < start + 0.01
    released = start - params_weight(sim) * float(sim.pos[2].sum())
    assert released > 20.0 and 0.0 < start - energy[-1] < released
    # and no blow-up: the run-up jet at the far wall reaches 5.2 m/s
    assert max(s.max_speed for s in stats) < 0.5 * 4 * R / 0.001
    assert np.mean([s.avg_density_error for s in stats]) < 0.01


def test_dam_break_is_bit_identical_when_repeated(dam_runs):
    (_, s1, p1, v1), (_, s2, p2, v2), _ = dam_runs
    assert np.array_equal(p1, p2) and np.array_equal(v1, v2)
    assert [s.iterations for s in s1] == [s.iterations for s in s2]


def test_dam_break_one_and_two_threads_agree(dam_runs):
    (_, s1, p1, _), _, (_, s2, p2, _) = dam_runs
    assert s2[0].threads == 2
    # Per-particle work does not depend on the thread count; only the order
    # of the density-error sum does, which can change an iteration count.
    # Tolerance: 1 mm (4 % of the spacing) after 0.3 s.
    assert np.abs(p1 - p2).max() < 1e-3


def _drop(tmp_path, time_step: float):
    """A 0.1 m cube at r = 4 mm dropped flat from 0.15 m onto the floor (bench/impact.py)."""
    from weir.bake import bake
    from weir.scene import parse_scene

    scene = parse_scene({
        "simulation": {"particle_radius": 0.004, "time_step": time_step, "fps": 25,
                       "frames": 8, "adaptive": False},
        "container": {"min": [0.0, 0.0, 0.0], "max": [0.3, 0.2, 0.3]},
        "fluid_box": [{"min": [0.05, 0.05, 0.15], "max": [0.15, 0.15, 0.25]}]})
    return bake(scene, tmp_path / f"drop_{time_step:g}", threads=2, progress=False)


@pytest.mark.slow
def test_a_blow_up_on_impact_names_the_time_step_that_lands_it(tmp_path):
    # The bottom layer meets the floor at 1.71 m/s, 0.21 of the spacing per
    # 1 ms step: the pressure solve cannot stop it in one step. The advice
    # is the step that closes 0.08 of the spacing; with it the cube lands.
    import re

    from weir.errors import SimulationError
    from weir.ply import read_ply

    with pytest.raises(SimulationError, match=r"moving at up to 1.71 m/s, 0.21 of the spacing "
                                              r".* set adaptive = true in \[simulation\].* lower "
                                              r"time_step to 0.00037 s or less") as e:
        _drop(tmp_path, 0.001)
    advised = float(re.search(r"lower time_step to ([0-9.]+) s", str(e.value)).group(1))
    result = _drop(tmp_path, advised)
    assert result.status == "complete"
    # landed: no more kinetic energy than the fall released (M g 0.15 m)
    mass = 1728 * 1000.0 * 0.008 ** 3
    assert result.stats[-1].kinetic_energy < mass * 9.81 * 0.15
    last = read_ply(tmp_path / f"drop_{advised:g}" / "frame_0008.ply")
    assert np.median(last["z"]) < 0.03  # on the floor, spread: it was 0.1 m tall
