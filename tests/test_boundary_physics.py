"""The paper's boundary method against the Ihmsen 2010 baseline, with numbers.

Boundary particles are made here with numpy so the physics is tested apart
from mesh sampling (tests/test_boundary.py covers that).
"""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from weir.core import Solver, SolverParams

R = 0.0125
D = 2 * R
EVEN = 0.75 * D  # the default boundary spacing (1.5 r)


def block(nx, ny, nz, origin):
    axes = [origin[k] + D * np.arange(m) for k, m in enumerate((nx, ny, nz))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def plane_grid(spacing, z, size=0.5, normal=1.0):
    g = np.arange(0.0, size + 1e-9, spacing)
    x, y = np.meshgrid(g, g, indexing="ij")
    pts = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    return pts, np.tile([0.0, 0.0, normal], (len(pts), 1))


def warp(u, a=0.5):
    """A monotone map of [0, 1] whose local stretch varies between 1 - a and
    1 + a: samples warped by it are 3 times denser in some places than in
    others (9 times in area), without holes, as in the paper's Figure 3."""
    return u + a * np.sin(2 * np.pi * u) / (2 * np.pi)


def irregular_plate(lo, hi, z_top, z_bottom):
    """Both faces of a thin plate over [lo, hi]^2, irregularly sampled."""
    n = int(round((hi - lo) / EVEN)) + 1
    u = warp(np.linspace(0, 1, n))
    x, y = np.meshgrid(lo + (hi - lo) * u, lo + (hi - lo) * u, indexing="ij")
    faces = []
    for z, nz in ((z_top, 1.0), (z_bottom, -1.0)):
        faces.append((np.c_[x.ravel(), y.ravel(), np.full(x.size, z)],
                      np.tile([0.0, 0.0, nz], (x.size, 1))))
    return np.vstack([f[0] for f in faces]), np.vstack([f[1] for f in faces])


def irregular_sphere(centre, radius):
    """A Fibonacci sphere warped in latitude: dense and sparse bands."""
    n = int(4 * np.pi * radius**2 / EVEN**2)
    k = np.arange(n) + 0.5
    phi = np.pi * warp(np.arccos(1 - 2 * k / n) / np.pi)
    theta = np.pi * (1 + 5**0.5) * k
    u = np.c_[np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]
    return centre + radius * u, u


def params(**kw):
    base = dict(particle_radius=R, time_step=0.001, box_min=(0, 0, 0), box_max=(0.5, 0.5, 0.6))
    base.update(kw)
    return SolverParams(**base)


def near_wall_density(method, spacing):
    """Density of the fluid layer resting one spacing above a sampled plane,
    evaluated once (no gravity, one correction, so nothing moves first)."""
    z0 = 0.1
    fluid = block(20, 20, 8, (R, R, z0 + D))
    sim = Solver(params(gravity=(0, 0, 0), min_iterations=1, max_iterations=1,
                        density_error=0.5, method=method),
                 fluid, boundary=plane_grid(spacing, z0))
    sim.step()
    x, y, z = fluid[sim.ids].T  # where each particle was when its density was taken
    layer = (z < z0 + 1.5 * D) & (x > 0.1) & (x < 0.4) & (y > 0.1) & (y < 0.4)
    return sim.density[layer].mean()


def test_weighted_masses_make_density_independent_of_sampling():
    # Twice and half as dense (in area) as the even sampling.
    spacings = (EVEN, EVEN / np.sqrt(2), EVEN * np.sqrt(2))
    nie = [near_wall_density("nie", s) for s in spacings]
    plain = [near_wall_density("ihmsen", s) for s in spacings]
    for rho in nie[1:]:
        assert abs(rho / nie[0] - 1) < 0.01
    # Unweighted masses: the density follows the sampling (measured 6-12 %).
    for rho in plain[1:]:
        assert abs(rho / plain[0] - 1) > 0.05


def test_weights_follow_equation_6():
    sim = Solver(params(), block(2, 2, 2, (0.2, 0.2, 0.3)), boundary=plane_grid(EVEN, 0.1))
    b = sim.boundary_pos
    inner = (b[0] > 0.1) & (b[0] < 0.4) & (b[1] > 0.1) & (b[1] < 0.4)
    # rho_n of a square lattice: W(0) + 4 W(s) + 4 W(sqrt(2) s) + ... within h
    from weir.core import kernel
    g = np.arange(-3, 4) * EVEN
    gx, gy = np.meshgrid(g, g)
    w, _ = kernel(np.hypot(gx, gy).ravel(), 4 * R)
    expected = 1000.0 / w.sum()
    assert np.allclose(sim.boundary_mass[inner], expected, rtol=1e-4)


def drop(method, boundary, inside, speed, steps=400):
    fluid = block(8, 8, 6, (0.15 + R, 0.15 + R, 0.3))
    sim = Solver(params(method=method), fluid, np.tile([0.0, 0.0, -speed], (len(fluid), 1)),
                 boundary=boundary)
    worst = 0
    for _ in range(steps):
        sim.step()
        worst = max(worst, int(inside(sim.positions()).sum()))
    return worst, sim


@pytest.mark.parametrize("speed", [3.0, 5.0])
def test_no_fluid_enters_a_thin_irregular_plate(speed):
    top, bottom = 0.16, 0.14
    plate = irregular_plate(0.1, 0.4, top, bottom)

    def inside(p):
        return ((p[:, 2] < top) & (p[:, 2] > bottom) & (p[:, 0] > 0.1) & (p[:, 0] < 0.4)
                & (p[:, 1] > 0.1) & (p[:, 1] < 0.4))

    worst, sim = drop("nie", plate, inside, speed)
    assert worst == 0
    # the water did reach the plate and was stopped on it
    assert sim.positions()[:, 2].min() < 0.2


@pytest.mark.parametrize("speed", [3.0, 5.0])
def test_no_fluid_enters_an_irregular_closed_shape(speed):
    centre, radius = np.array([0.25, 0.25, 0.15]), 0.08
    sphere = irregular_sphere(centre, radius)
    worst, sim = drop("nie", sphere, lambda p: np.linalg.norm(p - centre, axis=1) < radius, speed)
    assert worst == 0


def surface_run(corrected, steps=300):
    sim = Solver(params(box_max=(12 * D, 12 * D, 0.5), clamp_pressure=False,
                        corrected_kernel=corrected, viscosity=0.05),
                 block(12, 12, 10, (R, R, R)))
    lowest = 0.0
    for _ in range(steps):
        sim.step()
        lowest = min(lowest, float(sim.pressure.min()))
    p = sim.positions()
    top = p[:, 2] > p[:, 2].max() - D
    nn, _ = cKDTree(p).query(p[top], k=2)
    return lowest, nn[:, 1].mean() / D


def test_corrected_kernel_removes_negative_pressure_and_clumping():
    lowest, spacing = surface_run(corrected=True)
    assert lowest >= 0.0
    assert spacing > 0.7  # top layer: measured 0.76-0.82 d (bulk 0.97 d)
    # Without it (and without the clamp) the surface pulls itself together:
    # measured 0.48 d after 0.4 s, 0.12 d and a blow-up after 0.8 s.
    lowest_off, spacing_off = surface_run(corrected=False)
    assert lowest_off < -1000.0
    assert spacing_off < 0.6


def splash(method, steps):
    centre, radius = np.array([0.25, 0.25, 0.12]), 0.08
    fluid = block(10, 10, 6, (0.125 + R, 0.125 + R, 0.3))
    sim = Solver(params(method=method, viscosity=0.02), fluid,
                 np.tile([0.0, 0.0, -3.0], (len(fluid), 1)),
                 boundary=irregular_sphere(centre, radius))
    return [sim.step().kinetic_energy for _ in range(steps)]


@pytest.mark.slow
def test_splash_on_irregular_obstacle_settles():
    ke = splash("nie", 2500)
    start = max(ke[:100])
    assert np.mean(ke[-100:]) < 0.01 * start
    baseline = splash("ihmsen", 2500)
    print(f"kinetic energy after 2.5 s / peak: nie {np.mean(ke[-100:]) / start:.2e}, "
          f"ihmsen {np.mean(baseline[-100:]) / max(baseline[:100]):.2e}")
