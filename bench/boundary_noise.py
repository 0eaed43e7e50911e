"""How much a sampling's boundary masses make the first fluid layer's density
vary, and what masses fitted by least squares would leave.

    .venv/bin/python bench/boundary_noise.py [--ridge 0.1]

The plane of tests/test_boundary_physics.py (0.5 x 0.5 m, r = 0.0125 m,
sampled at 0.75 d as each sampling gives it). For each sampling it prints
the boundary's density sum_k m_k W(x - x_k) at 3000 points at a height t
over the plane's middle, against the ideal sheet (the same sheet mass per
area mu spread evenly, a square sampling at d / 4): the mean error, its
spread and its largest, in kg/m^3, for

- the paper's masses as Weir sets them (Nie et al. eqs. (5)-(6) with the
  sheet mass of boundary.c), and
- masses refitted by least squares to the ideal sheet at 8 points per
  boundary particle, heights 0.5 d to 1.75 d, with a ridge (``--ridge``,
  relative to a column's norm) towards the paper's masses;

and, for the paper's masses, the largest speed after the first step of the
tests' block at rest on that plane with g = 0 (rest_on_plane): what the
spread costs.
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))
sys.path.insert(0, str(ROOT / "tests"))
from weir.core import Solver, kernel  # noqa: E402
import test_boundary_physics as tb  # noqa: E402

Z0 = 0.1  # the plane's height


def weights(points: np.ndarray, x: np.ndarray) -> sp.csr_matrix:
    """W(x_i - p_k) as a sparse (len(x), len(points)) matrix."""
    pairs = cKDTree(points).query_ball_point(x, tb.H)
    rows = np.repeat(np.arange(len(x)), [len(p) for p in pairs])
    cols = np.concatenate(pairs).astype(np.int64)
    w = kernel(np.linalg.norm(x[rows] - points[cols], axis=1), tb.H)[0]
    return sp.csr_matrix((w, (rows, cols)), shape=(len(x), len(points)))


def paper_masses(plane) -> tuple[np.ndarray, np.ndarray]:
    sim = Solver(tb.params(gravity=(0, 0, 0)), tb.block(2, 2, 2, (0.2, 0.2, 0.2)), boundary=plane)
    return sim.boundary_pos.T.astype(np.float64), sim.boundary_mass.astype(np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ridge", type=float, default=0.1)
    args = ap.parse_args()
    rng = np.random.default_rng(5)
    square = tb.PLANES["square"](Z0)
    _, m = paper_masses(square)
    mu = float(np.median(m)) / square[2]  # the sheet's mass per area, kg/m^2
    fine = tb.square_plane(0.25 * tb.D, Z0)
    ideal = lambda x: weights(fine[0], x) @ np.full(len(fine[0]), mu * fine[2])  # noqa: E731
    probes = {t: np.c_[rng.uniform(0.05, 0.45, (3000, 2)), np.full(3000, Z0 + t * tb.D)]
              for t in (0.75, 1.0, 1.25)}
    targets = {t: ideal(x) for t, x in probes.items()}
    print(f"sheet mass mu {mu:.3f} kg/m^2; errors against the ideal sheet in kg/m^3 "
          f"(mean / spread / largest)\n")
    print("| sampling | masses | at 0.75 d | at d | at 1.25 d | first step, g = 0 (m/s) |")
    print("|---|---|---|---|---|---|")
    for sampling in ("square", "even", "random"):
        plane = tb.PLANES[sampling](Z0)
        points, m0 = paper_masses(plane)
        x = np.c_[rng.uniform(0.0, 0.5, (8 * len(points), 2)),
                  Z0 + tb.D * rng.uniform(0.5, 1.75, 8 * len(points))]
        a = weights(points, x) * m0.mean()
        lam = args.ridge * float(np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).mean()))
        fit = sla.lsqr(sp.vstack([a, lam * sp.identity(len(points))]),
                       np.concatenate([ideal(x) - a @ (m0 / m0.mean()), np.zeros(len(points))]),
                       atol=1e-10, btol=1e-10, iter_lim=5000)[0]
        refit = np.maximum(m0 + fit * m0.mean(), 0.0)
        first = tb.rest_on_plane("nie", plane, 0.0, seconds=0.002)[0]
        for name, masses in (("paper's", m0), ("least squares", refit)):
            cells = []
            for t, xp in probes.items():
                e = weights(points, xp) @ masses - targets[t]
                cells.append(f"{e.mean():+.2f} / {e.std():.2f} / {np.abs(e).max():.2f}")
            kick = f"{first:.3f}" if name == "paper's" else ""
            print(f"| {sampling} | {name} | {' | '.join(cells)} | {kick} |", flush=True)


if __name__ == "__main__":
    main()
