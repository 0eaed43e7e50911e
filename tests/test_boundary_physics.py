"""The boundary models against numbers: masses, densities at rest, resting
fluid, no leaks.

Some boundary particles are made here with numpy, so that the physics is
tested apart from mesh sampling (tests/test_boundary.py covers that); the
scenes go through the product's own pipeline (weir.solids: sampling, the
move r into the solid, the checks).
"""
import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from weir import assemble, bake, refit, solids
from weir.boundary import sample_surface
from weir.core import KERNELS, Solver, SolverParams, kernel, lattice_mass
from weir.ply import read_ply
from weir.scene import load_scene
from weir.validation import cases

R = 0.0125
D = 2 * R
H = 4 * R
EVEN = 0.75 * D  # the default boundary spacing (1.5 r)


def block(nx, ny, nz, origin):
    axes = [origin[k] + D * np.arange(m) for k, m in enumerate((nx, ny, nz))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def square_plane(spacing, z, lo=0.0, hi=0.5):
    """Rows from lo to hi, both included, the spacing adjusted to fit; with
    each sample's area (the third item, as weir.solids gives it)."""
    n = max(1, round((hi - lo) / spacing))
    g = np.linspace(lo, hi, n + 1)
    x, y = np.meshgrid(g, g, indexing="ij")
    pts = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), ((hi - lo) / n) ** 2


def hex_plane(spacing, z, lo=0.0, hi=0.5):
    rows = np.arange(lo, hi + 1e-9, spacing * math.sqrt(3) / 2)
    pts = [np.c_[xs, np.full(len(xs), y), np.full(len(xs), z)]
           for j, y in enumerate(rows)
           for xs in [np.arange(lo + (spacing / 2 if j % 2 else 0), hi + 1e-9, spacing)]]
    pts = np.vstack(pts)
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), spacing**2 * math.sqrt(3) / 2


def sampled_plane(mode, z, lo=0.0, hi=0.5, seed=1):
    mesh = trimesh.Trimesh([[lo, lo, z], [hi, lo, z], [hi, hi, z], [lo, hi, z]],
                           [[0, 1, 2], [0, 2, 3]])
    pts, _ = sample_surface(mesh, EVEN, mode, seed)
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), EVEN**2  # as weir.solids has it


PLANES = {"square": lambda z: square_plane(EVEN, z), "hex": lambda z: hex_plane(EVEN, z),
          "even": lambda z: sampled_plane("even", z), "random": lambda z: sampled_plane("random", z)}


def params(**kw):
    base = dict(particle_radius=R, time_step=0.001, box_min=(0, 0, 0), box_max=(0.5, 0.5, 0.6))
    base.update(kw)
    return SolverParams(**base)


def static_density(method, plane, z0=0.1, **kw):
    """Densities of a fluid block at the rest spacing whose bottom layer lies
    d above a sampled plane, evaluated once (no gravity, one correction, so
    nothing moves first), by the block's lattice positions."""
    fluid = block(20, 20, 8, (R, R, z0 + D))
    sim = Solver(params(gravity=(0, 0, 0), min_iterations=1, max_iterations=1,
                        density_error=0.5, density_error_p99=0.5, method=method, **kw),
                 fluid, boundary=plane)
    sim.step()
    return fluid[sim.ids], sim.density.astype(np.float64), sim


def bottom_layer(positions, z0=0.1, margin=0.1):
    x, y, z = positions.T
    return (z < z0 + 1.5 * D) & (x > margin) & (x < 0.5 - margin) & (y > margin) & (y < 0.5 - margin)


def sheet_mass(kind="cubic"):
    """mu = m S(d) / I(d): the mass per area of a sheet that reads, at the
    rest distance d, what the missing layer of the rest lattice reads (the
    lattice's sum S over the sheet's integral I of W)."""
    m = lattice_mass(R, 1000.0, kind)
    g = np.arange(-2, 3) * D
    x, y = np.meshgrid(g, g)
    lattice = kernel(np.sqrt(x * x + y * y + D * D), H, kind)[0].sum()
    rho = np.linspace(0.0, math.sqrt(H * H - D * D), 20001)
    sheet = 2 * math.pi * np.trapz(kernel(np.sqrt(rho * rho + D * D), H, kind)[0] * rho, rho)
    return m * lattice / sheet


def layer_factor(kind="cubic"):
    """gamma = A0 mu / rho0, A0 the integral of W over a plane through its
    centre: d A0 if the sheet is rho0 d."""
    r = np.linspace(0.0, H, 20001)
    w, _ = kernel(r, H, kind)
    return 2 * math.pi * np.trapz(w * r, r) * sheet_mass(kind) / 1000.0


def ideal_sheet(z, lo=0.0, hi=0.5):
    """The plane at height z as weir.refit takes its surface: a square
    quadrature at d / 4 with each point's area."""
    pts, normals, area = square_plane(0.25 * D, z, lo, hi)
    return pts, normals, np.full(len(pts), area)


def rest_on_plane(method, plane, g, seconds=1.0, refitted=False, **kw):
    """A block resting on ``plane`` for ``seconds``: its largest speed after
    the first step and at the end, and its bottom layer's height over the
    plane in units of d; ``refitted``: with the masses of weir.refit, as a
    scene's obstacles get them."""
    z0 = 0.1
    fluid = block(20, 20, 8, (R, R, z0 + D))
    sim = Solver(params(gravity=(0, 0, -g), method=method, **kw), fluid, boundary=plane)
    if refitted:
        sim.set_boundary_mass(refit.refit(sim, ideal_sheet(z0)))
    first = sim.step().max_speed
    for _ in range(int(round(seconds / 0.001)) - 1):
        last = sim.step()
    p = sim.positions()
    bottom = p[:, 2] < p[:, 2].min() + D / 2
    return first, last.max_speed, (p[bottom, 2].mean() - z0) / D


RESTING = [("nie", "square"), ("nie", "even"), ("nie", "random"), ("ihmsen", "square")]


def gets_refit(method, sampling):
    """Whether a block on this sampling gets weir.refit's masses, as a scene's
    obstacles would: the paper's method on the product's samplings (the
    square one is the tests' own, exact for eqs. (5)-(6))."""
    return method == "nie" and sampling in ("even", "random")


@pytest.mark.slow
@pytest.mark.parametrize("method,sampling", RESTING)
def test_a_block_rests_on_a_sampled_plane(method, sampling):
    """Measured: first step 0.01-0.03 m/s (the paper's masses on the even
    and random samplings, unrefitted: 0.04 and 0.07), after 1 s 0.07-0.09
    m/s (a tank without solids: 0.08, the free surface settling), the bottom
    layer 0.97-0.99 of the rest spacing above the plane (gravity compresses
    it). The baseline's unweighted masses follow an irregular sampling's
    density (test_baseline_masses_follow_the_sampling): the even sampling
    kicks the block at 0.5 m/s, a random one blows it up (340 m/s in the
    first step)."""
    fitted = gets_refit(method, sampling)
    first, last, gap = rest_on_plane(method, PLANES[sampling](0.1), 9.81, refitted=fitted)
    assert first < (0.05 if fitted else 0.1)
    assert last < 0.12
    assert 0.9 < gap < 1.02


@pytest.mark.slow
@pytest.mark.parametrize("method,sampling", RESTING)
def test_a_block_without_gravity_stays_on_a_sampled_plane(method, sampling):
    """g = 0: what moves is the sampling's own kick. Measured: on a square
    sampling nothing for the paper's masses (the walls and the sheet read as
    the rest lattice), the baseline 0.001 m/s and a gap of 1.005 d. The
    product's samplings get the refitted masses of weir.refit: even 0.012
    m/s in the first step, 0.002 after 1 s, a gap of 1.036 d; random 0.033,
    0.005 and 1.044 (the paper's masses alone: 0.04 and 0.075 m/s, gaps of
    1.10 and 1.17 d: the first layer's density varies by 1.18 and 2.16
    kg/m^3, 0.22 and 0.21 with the refit, bench/boundary_noise.py)."""
    first, last, gap = rest_on_plane(method, PLANES[sampling](0.1), 0.0,
                                     refitted=gets_refit(method, sampling))
    if sampling == "square" and method == "nie":  # measured: below 1e-4 m/s, the gap d
        assert first < 1e-3 and last < 1e-3
        assert 0.995 < gap < 1.005
    # issue 13's limits
    assert first < 0.05 and last < 0.02
    assert 0.95 < gap < 1.05


def test_refitted_masses_read_the_ideal_sheet():
    """weir.refit against the missing layer of the rest lattice, one spacing
    over the middle of a sampled plane (it reads m S(d)): the
    paper's masses on a random sampling read 0.7 kg/m^3 low on average there and
    spread by 2.2 kg/m^3; refitted, measured: within 0.02 on average and a
    spread of 0.21. A thin sheet's twin samples carry one layer between them."""
    rng = np.random.default_rng(3)
    x = np.c_[rng.uniform(0.15, 0.35, (2000, 2)), np.full(2000, 0.1 + D)]
    g = np.arange(-2, 3) * D
    gx, gy = np.meshgrid(g, g)
    exact = lattice_mass(R, 1000.0) * kernel(np.sqrt(gx * gx + gy * gy + D * D), H)[0].sum()
    plane = PLANES["random"](0.1)
    sim = Solver(params(gravity=(0, 0, 0)), block(2, 2, 2, (0.2, 0.2, 0.3)), boundary=plane)
    masses = refit.refit(sim, ideal_sheet(0.1))
    pos = sim.boundary_pos.T.astype(np.float64)
    tree = cKDTree(pos)

    def reading(m):
        near = tree.query_ball_point(x, H)
        rows = np.repeat(np.arange(len(x)), [len(p) for p in near])
        cols = np.concatenate(near)
        w = kernel(np.linalg.norm(x[rows] - pos[cols], axis=1), H)[0]
        return np.bincount(rows, w * m[cols], minlength=len(x))

    paper, fitted = reading(sim.boundary_mass.astype(np.float64)), reading(masses)
    assert abs(fitted.mean() - exact) < 0.05 and fitted.std() < 0.3
    assert paper.std() > 4 * fitted.std()
    # a sheet with fluid on either side: its samples twice, facing either way
    pts, normals, area = ideal_sheet(0.1)
    twin = refit.sheet_masses((np.r_[pts, pts], np.r_[normals, -normals], np.r_[area, area]),
                              sim.params, sim.sheet_mass)
    middle = np.all((pts[:, :2] > 0.1) & (pts[:, :2] < 0.4), axis=1)
    one = (twin[:len(pts)] + twin[len(pts):])[middle] / area[middle]
    assert np.allclose(one, sim.sheet_mass, rtol=1e-3)


def bake_scene(tmp_path, text, method, seconds, sampling=None, overrides=None):
    """Steps the scene ``text`` (with ``method`` and the tables of keys in
    ``overrides``) for ``seconds``: the solver, its solids, each step's
    largest speed and the most particles inside a solid (every 10 steps)."""
    path = tmp_path / "scene.toml"
    path.write_text(text)
    tables = {"simulation": {"method": method}}
    for table, keys in (overrides or {}).items():
        tables.setdefault(table, {}).update(keys)
    scene = load_scene(path, tables)
    if sampling:
        import dataclasses
        scene = dataclasses.replace(scene, obstacles=tuple(
            dataclasses.replace(o, sampling=sampling) for o in scene.obstacles))
    setup = assemble.start(scene)
    sim, obstacles = setup.solver, setup.solids
    worst_inside, speeds = 0, []
    for k in range(int(round(seconds / scene.simulation.time_step))):
        st = sim.step()
        speeds.append(st.max_speed)
        if obstacles.inside is not None and k % 10 == 9:
            worst_inside = max(worst_inside, int(obstacles.inside.contains(sim.positions()).sum()))
    return sim, obstacles, np.array(speeds), worst_inside


ON_A_SOLID = """
[simulation]
particle_radius = 0.0125
time_step = 0.001
[container]
min = [0.0, 0.0, 0.0]
max = [0.4, 0.3, 0.5]
[[fluid_box]]                # flush on the solid's top face
min = [0.0, 0.0, 0.1]
max = [0.4, 0.3, 0.3]
[[obstacle]]                 # fills the container's floor to 0.1 m
shape = "box"
scale = [0.4, 0.3, 0.1]
translation = [0.2, 0.15, 0.05]
"""

AROUND_A_SOLID = """
[simulation]
particle_radius = 0.0125
time_step = 0.001
[container]
min = [0.0, 0.0, 0.0]
max = [0.6, 0.4, 0.5]
[[fluid_box]]                # the whole tank, around the solid
min = [0.0, 0.0, 0.0]
max = [0.6, 0.4, 0.2]
[[obstacle]]                 # stands on the floor, out of the water
shape = "box"
scale = [0.2, 0.15, 0.3]
translation = [0.3, 0.2, 0.15]
"""


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_fluid_flush_on_a_solid_rests(method, tmp_path):
    """Finding 1: this stopped at step 1 with 139.9 m/s. Measured now: the
    first step 0.07 m/s (0.94 for the baseline, whose unweighted masses follow
    the even sampling's spread), at most 0.2-0.3 m/s after 0.1 s and 0.12 m/s
    at 0.5 s, as in a tank without solids (the lattice settling)."""
    _, _, speeds, inside = bake_scene(tmp_path, ON_A_SOLID, method, 0.5)
    assert speeds[0] < (0.1 if method == "nie" else 1.5)
    assert speeds[100:].max() < 0.4 and speeds[-1] < 0.2
    assert inside == 0


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_a_tank_around_a_solid_on_the_floor_rests(method, tmp_path):
    """Finding 3: solids touching the container double counted the walls and
    the paper's method reached 190 m/s within 2 steps. Measured now: at most
    0.25 m/s (1.0 for the baseline), 0.13-0.15 m/s at 0.5 s."""
    sim, obstacles, speeds, inside = bake_scene(tmp_path, AROUND_A_SOLID, method, 0.5)
    assert obstacles.carved > 0
    assert speeds.max() < 1.5 and speeds[-1] < 0.2
    assert inside == 0


UNDER_A_SOLID = """
[simulation]
particle_radius = 0.0125
time_step = 0.001
[container]
min = [0.0, 0.0, 0.0]
max = [0.5, 0.3, 0.4]
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [0.5, 0.3, 0.15]
[[obstacle]]                 # a slab across the tank, one layer (2r) over the floor
shape = "box"
scale = [0.2, 0.3, 0.1]
translation = [0.25, 0.15, 0.075]
"""


@pytest.mark.slow
@pytest.mark.parametrize("sampling", ["even", "random"])
def test_one_layer_of_water_under_a_solid_rests(sampling, tmp_path):
    """A face 2r over the floor has room for one layer, which the fill puts
    there; its samples were left out as if the face lay on the floor, and
    the layer read 1150 kg/m^3 under the slab's edges and blew up at step 1
    (195 m/s). Measured now: the first step 0.016 m/s (even) and 0.018
    (random), at most 0.2 m/s after 0.1 s, 0.13-0.16 m/s at 0.5 s. (The
    baseline, whose boundary force is outside the pressure loop, cannot
    decompress a layer shut in like this: 150 m/s at step 1.)"""
    sim, obstacles, speeds, inside = bake_scene(tmp_path, UNDER_A_SOLID, "nie", 0.5, sampling)
    assert (sim.boundary_pos[2] < 0.025 + 2 * R).sum() > 0  # the slab's underside is sampled
    under = (np.abs(sim.positions()[:, 0] - 0.25) < 0.08) & (sim.positions()[:, 2] < 0.025)
    assert under.sum() > 50  # the layer stays there
    assert speeds[0] < 0.05 and speeds[100:].max() < 0.4 and speeds[-1] < 0.2
    assert inside == 0


def ball_drop(folder, obstacle):
    """weir validate's ball drop onto the [[obstacle]] of these keys, with
    its ball.obj written into folder."""
    trimesh.creation.icosphere(3, 0.08).export(folder / "ball.obj")
    return cases.ball_drop(obstacle)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
@pytest.mark.parametrize("sampling", ["even", "random"])
def test_a_ball_of_water_on_a_sphere_does_not_leak(method, sampling, tmp_path):
    """Finding 5: with "random" sampling the paper's method let 13 particles
    into the sphere."""
    text = ball_drop(tmp_path, 'shape = "sphere"\nscale = 0.2')
    _, _, speeds, inside = bake_scene(tmp_path, text, method, 0.5, sampling)
    assert inside == 0
    assert speeds.max() < 5.0


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
@pytest.mark.parametrize("subdivisions,vertices", [(3, 642), (4, 2562)])
def test_a_ball_of_water_on_a_mesh_sampled_at_its_vertices_does_not_leak(
        method, subdivisions, vertices, tmp_path):
    """Point 4: "vertices" sampling too. An icosphere of radius 0.1 m with
    642 or 2562 vertices (0.56 or 0.28 d apart), sampled at them. Measured:
    0 inside, at most 3.7-3.9 m/s. The baseline's masses take the mesh's
    area per vertex; with the obstacle's spacing instead, 2562 vertices
    stood for 7 times too much fluid and threw the ball at 8.6 m/s."""
    trimesh.creation.icosphere(subdivisions, 0.1).export(tmp_path / "rock.obj")
    text = ball_drop(tmp_path, 'mesh = "rock.obj"\nsampling = "vertices"')
    _, obstacles, speeds, inside = bake_scene(tmp_path, text, method, 0.5)
    assert len(obstacles.boundary()[0]) == vertices
    assert inside == 0
    assert speeds.max() < 5.0


def through_the_plate(sim):
    """Particles below the plate (which they started above)."""
    return int((sim.pos[2] < 0.19).sum())


@pytest.mark.slow
@pytest.mark.parametrize("method,sampling,speed,dt", [
    ("nie", "random", 3.0, 0.001), ("nie", "even", 3.0, 0.001),
    ("ihmsen", "even", 3.0, 0.001), ("nie", "random", 10.0, 0.0005),
    ("nie", "even", 10.0, 0.0005)])
def test_a_jet_on_a_thin_plate_neither_enters_nor_crosses_it(method, sampling, speed, dt,
                                                           tmp_path):
    """At 10 m/s a step of 0.001 s moves the jet 0.4 spacings: the impact
    then throws single particles past the blow-up limit, and lowering the
    time step, as the bake's message says, is the way. The baseline crosses
    the plate at 10 m/s (9 particles) and with "random" at 3 m/s (8)."""
    sim, _, speeds, inside = bake_scene(tmp_path, cases.plate_jet(speed, dt), method,
                                        0.25, sampling)
    assert inside == 0
    assert through_the_plate(sim) == 0
    assert speeds.max() < 0.5 * H / dt  # the bake's blow-up limit


def test_an_obstacle_sampled_too_coarsely_is_refused(tmp_path):
    """A 2 mm plate sampled at its 8 vertices: refused, naming it, before
    anything is baked."""
    path = tmp_path / "scene.toml"
    path.write_text(cases.plate_jet(3.0, 0.001).replace(
        'shape = "plate"', 'shape = "plate"\nsampling = "vertices"').replace(
        "scale = [0.6, 0.4, 1.0]", "scale = [0.4, 0.3, 0.1]"))
    scene = load_scene(path)
    with pytest.raises(solids.SolidError, match=r"\[\[obstacle\]\] #1 \(shape 'plate'\): its "
                       r"'vertices' sampling leaves the surface point .* from the nearest "
                       r"boundary particle.*use sampling = \"even\""):
        solids.Solids(scene).boundary()
    # already even, at too large a spacing: the fix is the spacing alone
    path.write_text(cases.plate_jet(3.0, 0.001).replace(
        'shape = "plate"', 'shape = "plate"\nspacing = 0.2'))
    with pytest.raises(solids.SolidError, match=r"its 'even' sampling leaves .*so fluid would "
                       r"pass through there; use a lower spacing \(now 0.2 m\)$"):
        solids.Solids(load_scene(path)).boundary()


def test_an_obstacle_smaller_than_the_fluid_spacing_is_refused(tmp_path):
    """Issue 15, finding 20: a sphere scaled to one boundary particle baked."""
    path = tmp_path / "scene.toml"
    path.write_text(cases.plate_jet(3.0, 0.001).replace(
        'shape = "plate"', 'shape = "sphere"').replace("scale = [0.6, 0.4, 1.0]", "scale = 0.004"))
    with pytest.raises(solids.SolidError, match=r"#1 \(shape 'sphere'\) is 0.004 m across, "
                       r"smaller than the fluid spacing 0.025 m: .*scale it up or remove it"):
        solids.Solids(load_scene(path)).boundary()


def test_an_obstacle_outside_the_container_is_refused(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(cases.plate_jet(3.0, 0.001).replace(
        "translation = [0.3, 0.2, 0.2]", "translation = [2.0, 0.2, 0.2]"))
    with pytest.raises(solids.SolidError, match=r"#1 \(shape 'plate'\) has no boundary "
                       r"particles inside the container"):
        solids.Solids(load_scene(path)).boundary()


def test_boundary_particles_lie_r_inside_the_surface(tmp_path):
    """Fluid flush with a solid face has its centres r from the face and 2r
    from the boundary particles, as at a container wall."""
    path = tmp_path / "scene.toml"
    path.write_text(ON_A_SOLID)
    points, normals, spacing = solids.Solids(load_scene(path)).boundary()
    top = normals[:, 2] > 0.5
    assert np.allclose(points[top, 2], 0.1 - R, atol=1e-9)
    # the bottom face rests on the floor: left to the wall
    assert not (normals[:, 2] < -0.5).any()
    assert np.all(spacing > 0)


def surface_run(free_surface, steps=300):
    sim = Solver(params(box_max=(12 * D, 12 * D, 0.5), free_surface=free_surface,
                        xsph=50.0), block(12, 12, 10, (R, R, R)))
    lowest, fastest = 0.0, 0.0
    for _ in range(steps):
        fastest = max(fastest, sim.step().max_speed)
        lowest = min(lowest, float(sim.pressure.min()))
    p = sim.positions()
    top = p[:, 2] > p[:, 2].max() - D
    nn, _ = cKDTree(p).query(p[top], k=2)
    return lowest, nn[:, 1].mean() / D, p, fastest


def test_corrected_kernel_removes_negative_pressure_and_clumping():
    lowest, spacing, corrected, fastest = surface_run("corrected_kernel")
    assert lowest >= 0.0 and fastest < 1.0
    assert spacing > 0.7  # top layer: measured 0.76-0.82 d (bulk 0.97 d)
    # Without it the top layer, reading 870 kg/m^3, pulls: its pressure
    # falls to -10 MPa in the first step, and the block blows up at 200 m/s.
    lowest_off, _, _, fastest_off = surface_run("none", steps=1)
    assert lowest_off < -1e6 and fastest_off > 10.0
    # The clamp is another choice, not the same one twice
    lowest_clamp, spacing_clamp, clamped, _ = surface_run("clamp")
    assert lowest_clamp >= 0.0 and spacing_clamp > 0.7
    assert not np.array_equal(np.sort(corrected, axis=0), np.sort(clamped, axis=0))


def test_the_stopping_rule_binds_on_the_99th_percentile():
    """The mean compression is diluted by every uncompressed particle: on a
    dam break at dt 0.002 it stayed below 1 % while single particles reached
    several percent, so the loop always stopped at its minimum. The 99th
    percentile bound holds in every step and the iteration count follows it."""
    fluid = block(16, 12, 24, (R, R, R))
    runs = {}
    for bound in (0.5, 0.005):
        sim = Solver(params(time_step=0.002, box_max=(1.0, 0.3, 0.7), density_error_p99=bound,
                            viscosity=0.0, xsph=0.0), fluid)
        runs[bound] = [sim.step() for _ in range(150)]
    loose, tight = runs[0.5], runs[0.005]
    assert all(s.iterations == 3 for s in loose)
    assert max(s.p99_density_error for s in loose) > 0.005
    assert all(s.p99_density_error < 0.005 for s in tight)
    assert max(s.iterations for s in tight) > 3
    assert all(s.avg_density_error < 0.01 for s in tight)


def open_mesh_bake(folder, method, mesh, fluid, obstacle_at, seconds):
    """Bake the fluid box (min, max) with the open mesh at obstacle_at, in a
    0.6 x 0.4 x 0.6 m tank; the frames' stats (leaks: particles whose step
    crossed the surface, from either side) and the last positions."""
    mesh.export(folder / "open.obj")
    (folder / "scene.toml").write_text(f"""
[simulation]
particle_radius = 0.0125
time_step = 0.001
method = "{method}"
frames = {round(seconds * 24)}
[container]
min = [0.0, 0.0, 0.0]
max = [0.6, 0.4, 0.6]
[[fluid_box]]
min = {list(fluid[0])}
max = {list(fluid[1])}
[[obstacle]]
mesh = "open.obj"
translation = {list(obstacle_at)}
""")
    with pytest.warns(UserWarning, match="thin sheet"):
        result = bake.bake(load_scene(folder / "scene.toml"), folder / "out", threads=2,
                           progress=False)
    assert result.status == "complete"
    last = read_ply(folder / "out" / f"frame_{len(result.stats):04d}.ply")
    return result.stats, np.c_[last["x"], last["y"], last["z"]]


def open_cup():
    """A 0.2 m box without its top face: one surface, not watertight."""
    box = trimesh.creation.box(extents=[0.2, 0.2, 0.2])
    return trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_water_poured_into_an_open_cup_stays_in_it(method, tmp_path):
    """An open mesh is a sheet: its samples stay on it, once facing either
    way. Water placed in a cup was refused before ("all fluid particles lie
    inside the obstacles": the winding number called the cup's hollow
    inside). Measured: none crosses the walls; the water, carved 2r off
    them, spreads to them at up to 1.4 m/s and moves at 0.2 m/s after 1 s.
    The baseline's direct forcing keeps kicking particles in the cup's
    corners with the floor (1.9 m/s after 1 s): not solved."""
    stats, p = open_mesh_bake(tmp_path, method, open_cup(),
                              ((0.2, 0.1, 0.0), (0.4, 0.3, 0.15)), (0.3, 0.2, 0.1), 1.0)
    assert len(p) > 150
    assert sum(s.leaks for s in stats) == 0
    inner = (p[:, 0] > 0.2) & (p[:, 0] < 0.4) & (p[:, 1] > 0.1) & (p[:, 1] < 0.3)
    assert inner.all() and p[:, 2].max() < 0.2
    if method == "nie":
        assert stats[-1].max_speed < 0.3


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nie", "ihmsen"])
def test_water_poured_on_an_open_sheet_flows_off_and_never_crosses_it(method, tmp_path):
    """A block of water falling 0.15 m onto a single 0.4 x 0.3 m sheet tilted
    20 degrees. Measured: no particle crosses the sheet; the water runs off
    onto the floor at up to 3.3 m/s (the baseline 4.2; free fall from the
    block's top to the floor: 3.1 m/s), at fixed steps of 1 and 2 ms and
    adaptive ones. Before the sheet's rim had no inside (mesh.pseudo_normals),
    water passing beside the rim below the sheet's plane was put on the rim
    as if it had gone through: rows of particles met there, the paper's
    method kicked them to 6-7 m/s at 1 ms, 15.6 at 1.5 ms, and blew up at 2
    ms and with adaptive steps (pairs 0.5 mm apart that no pressure parts)."""
    ramp = trimesh.Trimesh([[-0.2, -0.15, 0], [0.2, -0.15, 0], [0.2, 0.15, 0], [-0.2, 0.15, 0]],
                           [[0, 1, 2], [0, 2, 3]])
    ramp.apply_transform(trimesh.transformations.rotation_matrix(math.radians(20), [0, 1, 0]))
    stats, p = open_mesh_bake(tmp_path, method, ramp, ((0.1, 0.1, 0.35), (0.3, 0.3, 0.5)),
                              (0.3, 0.2, 0.2), 1.0)
    assert sum(s.leaks for s in stats) == 0
    assert (p[:, 2] < 0.1).mean() > 0.5  # most of it on the floor, past the sheet
    assert max(s.max_speed for s in stats) < (4.0 if method == "nie" else 5.5)


def test_an_open_border_has_no_inside():
    """The pseudo-normals of a sheet's rim are zero, so that the keep-out
    does not take a point beside the rim for one through the sheet; a
    closed mesh has none."""
    from weir.mesh import pseudo_normals

    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0]],
                            [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    n = pseudo_normals(sheet)  # face, corners a b c, edges ab bc ca
    assert np.allclose(n[:, 0], [0, 0, 1])
    assert np.allclose(n[:, 1:3], 0) and np.allclose(n[:, 3], [0, 0, 1])  # rim corners; the centre
    assert np.allclose(n[:, 4], 0) and np.allclose(n[:, 5:], [0, 0, 1])  # the rim; inner edges
    box = pseudo_normals(trimesh.creation.box())
    assert np.allclose(np.linalg.norm(box, axis=2), 1.0)


@pytest.mark.parametrize("scale, kept", [(0.025, 0), (0.035, 5)])
def test_an_obstacle_left_with_too_few_boundary_particles_is_refused(tmp_path, scale, kept):
    """Issue 15, finding 20: a cube 1 or 1.2 fluid spacings across passed
    the size check and baked with 0 or 1 boundary particles, since setting
    the samples r inside it leaves out all those within r of its edges
    (here 1 and 1.4 spacings: 0 of 12 and 5 of 24 are left)."""
    path = tmp_path / "scene.toml"
    path.write_text(cases.plate_jet(3.0, 0.001).replace(
        'shape = "plate"', 'shape = "box"').replace("scale = [0.6, 0.4, 1.0]", f"scale = {scale}"))
    with pytest.raises(solids.SolidError, match=rf"#1 \(shape 'box'\) is too small for the fluid "
                       rf"spacing 0.025 m: set r inside it, only {kept} of its \d+ boundary "
                       r"particles stay clear of its edges, .*scale it up \(to about 0.05 m"):
        solids.Solids(load_scene(path)).boundary()
    # two spacings across, it holds: most of its samples stay
    path.write_text(path.read_text().replace(f"scale = {scale}", "scale = 0.05"))
    points, _, _ = solids.Solids(load_scene(path)).boundary()
    assert len(points) >= 10
