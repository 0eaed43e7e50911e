"""The C core's building blocks: kernel, neighbour search, wrapper checks."""
from pathlib import Path

import numpy as np
import pytest

from weir.core import Solver, SolverParams, WeirError, check_array, kernel

H = 0.05


def test_kernel_integrates_to_one():
    r = np.linspace(0.0, H, 200001)
    w, _ = kernel(r, H)
    integral = np.trapz(4.0 * np.pi * r**2 * w, r)
    assert abs(integral - 1.0) < 1e-3


def test_kernel_zero_at_and_beyond_support_and_nonnegative():
    w, dw = kernel(np.array([H, 1.0001 * H, 2 * H, 10 * H]), H)
    assert np.all(w == 0.0) and np.all(dw == 0.0)
    w, _ = kernel(np.linspace(0, H, 1001), H)
    assert np.all(w >= 0.0)
    assert w[0] == pytest.approx(8.0 / (np.pi * H**3), rel=1e-6)


def test_kernel_gradient_matches_finite_differences():
    r = np.linspace(0.05 * H, 0.95 * H, 50)
    eps = 1e-3 * H  # the kernel is evaluated in float32
    w_hi, _ = kernel(r + eps, H)
    w_lo, _ = kernel(r - eps, H)
    _, dw = kernel(r, H)
    scale = np.abs(dw).max()
    assert np.allclose(dw, (w_hi - w_lo) / (2 * eps), atol=2e-3 * scale)


def test_kernel_gradient_sums_to_zero_on_symmetric_lattice():
    d = H / 2
    g = np.arange(-3, 4) * d
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    r = np.linalg.norm(x, axis=1)
    _, dw = kernel(r, H)
    inside = r > 0
    grad = dw[inside, None] * x[inside] / r[inside, None]
    total = grad.sum(axis=0)
    assert np.abs(total).max() < 1e-6 * np.abs(grad).sum()
    assert np.abs(grad).sum() > 0


def _params(**kw):
    base = dict(particle_radius=H / 4, time_step=0.001, box_min=(0, 0, 0), box_max=(0.6, 0.4, 0.3))
    base.update(kw)
    return SolverParams(**base)


def _brute_force(pos):
    """Neighbour sets by the C side's float32 test (h^2 rounded from double), O(n^2)."""
    x = pos.astype(np.float32)
    d = x[:, :, None] - x[:, None, :]
    r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    nb = r2 < np.float32(H * H)
    np.fill_diagonal(nb, False)
    return nb


def test_neighbour_search_equals_brute_force():
    rng = np.random.default_rng(7)
    pts = rng.uniform((0, 0, 0), (0.6, 0.4, 0.3), (1500, 3))
    # Pairs at the edge of the support, along an axis and along a diagonal.
    base = rng.uniform((0.1, 0.1, 0.1), (0.5, 0.3, 0.2), (6, 3))
    edge = []
    for k, s in enumerate((0.9999, 1.0, 1.0001)):
        edge.append(base[k] + (s * H, 0, 0))
        edge.append(base[k + 3] + s * H * np.array([1, 1, 1]) / np.sqrt(3))
    pts = np.vstack([pts, base, np.array(edge)])
    sim = Solver(_params(), pts)
    offsets, indices = sim.neighbors()
    n = len(pts)
    found = np.zeros((n, n), bool)
    rows = np.repeat(np.arange(n), np.diff(offsets))
    found[rows, indices] = True
    expected = _brute_force(sim.pos)
    assert np.array_equal(found, expected)
    assert found.sum() > 0
    # The planted pairs: 0.9999 h is a neighbour, h and 1.0001 h are not.
    order = np.argsort(sim.ids)
    for k, s in enumerate((0.9999, 1.0, 1.0001)):
        for a, b in ((1500 + k, 1506 + 2 * k), (1503 + k, 1507 + 2 * k)):
            i, j = order[a], order[b]
            assert found[i, j] == (s < 1.0), (s, a, b)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_neighbour_lists_regrow_when_the_fluid_gets_denser(threads):
    """The one-pass build sizes each thread's segment from the last build: a
    much denser state overflows them, and the lists must still be exact."""
    rng = np.random.default_rng(11)
    sparse = rng.uniform((0, 0, 0), (0.6, 0.4, 0.3), (1200, 3))
    sim = Solver(_params(threads=threads), sparse)
    sim.neighbors()
    sim.pos[:] = rng.uniform((0.1, 0.1, 0.05), (0.4, 0.3, 0.25), (1200, 3)).T
    offsets, indices = sim.neighbors()
    n = sim.n
    found = np.zeros((n, n), bool)
    found[np.repeat(np.arange(n), np.diff(offsets)), indices] = True
    assert np.array_equal(found, _brute_force(sim.pos))
    # 1/6 of the volume: about 50 neighbours each, past the 40 the lists start with
    assert np.diff(offsets).mean() > 40


@pytest.mark.parametrize("count, box", [(60, 0.1), (2000, 0.3)])
@pytest.mark.parametrize("threads", [2, 4])
def test_neighbour_lists_are_the_same_for_every_thread_count(threads, count, box):
    """Each thread fills its own segment of the index array and the segments
    are then closed up in parallel; with few particles a segment's shift is
    longer than each thread's part of it, with many shorter. Either way the
    lists equal the one-thread lists and the brute force."""
    rng = np.random.default_rng(count)
    pts = rng.uniform(0.0, box, (count, 3))
    lists = []
    for t in (1, threads):
        sim = Solver(_params(threads=t), pts)
        for _ in range(2):     # the second build sizes the segments from the first
            offsets, indices = sim.neighbors()
        lists.append((offsets, indices[:offsets[-1]].copy(), sim.pos.copy()))
    assert np.array_equal(lists[0][0], lists[1][0])
    assert np.array_equal(lists[0][1], lists[1][1])
    offsets, indices, pos = lists[1]
    found = np.zeros((count, count), bool)
    found[np.repeat(np.arange(count), np.diff(offsets)), indices] = True
    assert np.array_equal(found, _brute_force(pos))
    assert offsets[-1] > count


def test_a_pile_too_dense_for_the_halo_indices_is_refused():
    """A neighbour is stored as its 16-bit place in the halo of its particle's
    brick (4^3 cells and the cells around them): more than 65536 particles
    there, some 300 times the rest density, is refused, naming the place."""
    pts = np.random.default_rng(3).uniform(0.31, 0.32, (66000, 3))
    sim = Solver(_params(), pts)
    with pytest.raises(WeirError, match=r"66000 fluid particles within one cell of the 4\^3 "
                                        r"cells from \(0\.2, 0\.2, 0\.2\) m.*far too compressed"):
        sim.step()
    # the same pile as boundary particles next to a little fluid: an obstacle
    # sampled far too finely (the baseline's masses need no number density)
    fluid = np.random.default_rng(4).uniform(0.3, 0.33, (50, 3))
    sim = Solver(_params(method="ihmsen"), fluid, boundary=(pts, np.tile([0, 0, 1.0], (66000, 1))))
    with pytest.raises(WeirError, match=r"66000 boundary particles within one cell.*"
                                        r"raise their \[\[obstacle\]\] spacing"):
        sim.step()


def test_steps_are_the_same_for_every_thread_count():
    """Chunked sums in chunk order: the state after some steps does not
    depend on the number of threads, bit for bit."""
    d = H / 2
    axes = [d / 2 + d * np.arange(k) for k in (20, 12, 10)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    states = []
    for threads in (1, 2):
        sim = Solver(_params(threads=threads), pts)
        for _ in range(5):
            st = sim.step()
        order = np.argsort(sim.ids)
        states.append((sim.pos[:, order].copy(), sim.vel[:, order].copy(), st.avg_density_error))
    assert np.array_equal(states[0][0], states[1][0])
    assert np.array_equal(states[0][1], states[1][1])
    assert states[0][2] == states[1][2]


def test_a_liquid_without_viscosity_or_smoothing_skips_their_sums_and_moves_the_same():
    """With nu, xsph and cohesion all 0 the core skips their neighbour sums:
    the same steps, bit for bit, as with an XSPH rate too small to show
    (1e-30 1/s), which still sums them."""
    d = H / 2
    axes = [d / 2 + d * np.arange(k) for k in (20, 12, 10)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    vel = np.random.default_rng(3).normal(0.0, 0.2, pts.shape)
    states = []
    for xsph in (0.0, 1e-30):
        sim = Solver(_params(threads=2, viscosity=0.0, xsph=xsph), pts, vel)
        for _ in range(5):
            sim.step()
        states.append((sim.pos.copy(), sim.vel.copy()))
    assert np.array_equal(states[0][0], states[1][0])
    assert np.array_equal(states[0][1], states[1][1])


def _has_avx2():
    cpuinfo = Path("/proc/cpuinfo")
    return cpuinfo.exists() and " avx2" in cpuinfo.read_text()


@pytest.mark.parametrize("solid", [False, True])
def test_vector_and_scalar_neighbour_sums_agree(monkeypatch, solid):
    """simd.c's AVX2 sums (density, pressure force with the walls' and
    solids' pressure, XSPH, surface tension) add the scalar loops' kernel
    values in another order: one step of each path must agree to rounding,
    and on an AVX2 CPU differ in the last bits (else the vector path did not
    run). With a solid, a sampled plane through the block's middle."""
    d = H / 2
    axes = [d / 2 + d * np.arange(k) for k in (20, 12, 10)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    pts += np.random.default_rng(3).uniform(-0.05 * d, 0.05 * d, pts.shape)
    plane = None
    if solid:
        g = np.arange(0.0, 20 * d, 0.75 * d)
        gx, gy = np.meshgrid(g, g[g < 12 * d], indexing="ij")
        plane = (np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, 5.25 * d)],
                 np.tile([0.0, 0.0, 1.0], (gx.size, 1)))
        pts = pts[np.abs(pts[:, 2] - 5.25 * d) > d]
    runs = {}
    for simd in ("0", "1"):
        monkeypatch.setenv("WEIR_SIMD", simd)
        sim = Solver(_params(threads=2, viscosity=0.05, xsph=50.0, surface_tension=0.5,
                             min_iterations=2, max_iterations=2), pts, boundary=plane)
        sim.step()
        runs[simd] = sim
    a, b = runs["0"], runs["1"]
    assert np.array_equal(a.ids, b.ids)
    # density: sums of ~30 kernel values, float32 rounding
    assert np.abs(a.density - b.density).max() < 2e-6 * a.density.max()
    # the pressure solve amplifies density differences; velocities of order 1 m/s
    assert np.abs(a.vel - b.vel).max() < 1e-4 * np.abs(a.vel).max()
    assert np.abs(a.vel).max() > 0.1
    if _has_avx2():
        assert not np.array_equal(a.vel, b.vel)


def test_sort_permutes_every_array_consistently():
    rng = np.random.default_rng(3)
    pts = rng.uniform((0, 0, 0), (0.6, 0.4, 0.3), (800, 3))
    vel = rng.normal(size=(800, 3))
    sim = Solver(_params(), pts, vel)
    sim.neighbors()
    order = np.argsort(sim.ids)
    assert np.array_equal(sim.ids[order], np.arange(800))
    assert np.allclose(sim.positions()[order], pts.astype(np.float32))
    assert np.allclose(sim.velocities()[order], vel.astype(np.float32))
    # z-order: cell codes along the sorted arrays never decrease
    cells = np.floor(sim.pos * np.float32(1.0 / H)).astype(np.int64)  # as the C side

    def spread(v):
        out = np.zeros_like(v)
        for bit in range(10):
            out |= ((v >> bit) & 1) << (3 * bit)
        return out

    code = spread(cells[0]) | spread(cells[1]) << 1 | spread(cells[2]) << 2
    assert np.all(np.diff(code) >= 0)


def test_check_array_refuses_wrong_dtype_shape_and_layout():
    good = np.zeros((3, 10), np.float32)
    check_array("pos", good, np.float32, (3, 10))
    with pytest.raises(WeirError, match="dtype float32"):
        check_array("pos", good.astype(np.float64), np.float32, (3, 10))
    with pytest.raises(WeirError, match=r"shape \(3, 10\)"):
        check_array("pos", np.zeros((10, 3), np.float32), np.float32, (3, 10))
    with pytest.raises(WeirError, match="C-contiguous"):
        check_array("pos", np.zeros((3, 20), np.float32)[:, ::2], np.float32, (3, 10))
    with pytest.raises(WeirError, match="numpy array"):
        check_array("pos", [[0.0] * 10] * 3, np.float32, (3, 10))


@pytest.mark.parametrize("attr, bad, message", [
    ("pos", lambda a: a.astype(np.float64), "pos: expected dtype float32"),
    ("vel", lambda a: np.asfortranarray(a), "vel: array must be C-contiguous"),
    ("density", lambda a: a[:-1].copy(), r"density: expected shape \(50,\)"),
    ("ids", lambda a: a.astype(np.int64), "ids: expected dtype int32"),
])
def test_solver_refuses_bad_arrays_before_calling_c(attr, bad, message):
    sim = Solver(_params(), np.random.default_rng(0).uniform(0.1, 0.2, (50, 3)))
    setattr(sim, attr, bad(getattr(sim, attr)))
    with pytest.raises(WeirError, match=message):
        sim.step()


def test_c_errors_become_exceptions_with_the_c_message():
    with pytest.raises(WeirError, match="particle_radius must be > 0"):
        Solver(_params(particle_radius=-0.01), np.zeros((1, 3)))
    with pytest.raises(WeirError, match="container max must exceed min on axis y"):
        Solver(_params(box_max=(1.0, 0.0, 1.0)), np.zeros((1, 3)))


def test_the_core_takes_the_threads_it_is_given_up_to_its_limit():
    """A scene's threads are capped at the cores (weir.core.threads_to_use);
    the core itself runs the count it is given, so the thread-count tests
    above run 3 and 4 threads on 2 cores too, and refuses what crashed
    libgomp (issue 15, bug 4)."""
    from weir.core import MAX_THREADS
    sim = Solver(_params(threads=3), np.random.default_rng(0).uniform(0.1, 0.3, (200, 3)))
    assert sim.step().threads == 3
    with pytest.raises(WeirError, match=rf"threads must be 0 \(all cores\) to {MAX_THREADS}, "
                       "got 100000"):
        Solver(_params(threads=100000), np.zeros((1, 3)) + 0.1)


def test_acceleration_is_the_step_s_velocity_change():
    """Solver.acceleration is what the step added to the velocities (dt a,
    symplectic Euler), in the arrays' own order: gravity alone for a drop
    far from everything, and that plus the pressure force in a block."""
    params = SolverParams(particle_radius=0.01, time_step=0.001, box_min=(0, 0, 0),
                          box_max=(1, 1, 1), viscosity=0.0)
    drop = Solver(params, [[0.5, 0.5, 0.5]])
    drop.step()
    np.testing.assert_array_equal(drop.acceleration[:, 0], np.float32([0.0, 0.0, -9.81]))
    block = Solver(params, 0.3 + 0.02 * np.indices((6, 6, 6)).reshape(3, -1).T)
    block.vel[:] = 0.05 * np.random.default_rng(1).standard_normal(block.vel.shape)
    before = dict(zip(block.ids, block.vel.T.copy()))
    block.step()
    change = (block.vel - np.array([before[i] for i in block.ids]).T) / 0.001
    np.testing.assert_allclose(block.acceleration, change, atol=2e-3)
    assert np.abs(block.acceleration[2] + 9.81).max() > 0.1  # the pressure force is in it
