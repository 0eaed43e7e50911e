"""How much a sampling's boundary masses make the first fluid layer's density
vary: the paper's masses against those ``weir.refit`` fits to the ideal sheet.

    .venv/bin/python bench/boundary_noise.py

The plane of tests/test_boundary_physics.py (0.5 x 0.5 m, r = 0.0125 m,
sampled at 0.75 d as each sampling gives it). For each sampling it prints
the boundary's density sum_k m_k W(x - x_k) at 3000 points at a height t
over the plane's middle, against what the ideal sheet of mass mu per area
reads there (at t = d: the missing layer of the rest lattice, m S(d)): the
mean error, its spread and its largest, in kg/m^3, for

- the paper's masses as Weir sets them (Nie et al. eqs. (5)-(6) with the
  sheet mass of boundary.c), and
- the masses ``weir.refit`` fits to the ideal sheet (what a scene's
  obstacles get);

and, with each, the largest speed after the first step of the tests' block
at rest on that plane with g = 0 (rest_on_plane): what the spread costs.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))
sys.path.insert(0, str(ROOT / "tests"))
from weir import refit  # noqa: E402
from weir.core import Solver  # noqa: E402
import test_boundary_physics as tb  # noqa: E402

Z0 = 0.1  # the plane's height


def weights(points: np.ndarray, x: np.ndarray):
    """W(x_i - p_k) as a sparse (len(x), len(points)) matrix (weir.refit's)."""
    return refit._weights(points, x, tb.H, "cubic")


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    rng = np.random.default_rng(5)
    sheet = tb.ideal_sheet(Z0)
    probes = {t: np.c_[rng.uniform(0.15, 0.35, (3000, 2)), np.full(3000, Z0 + t * tb.D)]
              for t in (0.75, 1.0, 1.25)}
    print("errors against the ideal sheet in kg/m^3 (mean / spread / largest)\n")
    print("| sampling | masses | at 0.75 d | at d | at 1.25 d | first step, g = 0 (m/s) |")
    print("|---|---|---|---|---|---|")
    for sampling in ("square", "even", "random"):
        plane = tb.PLANES[sampling](Z0)
        sim = Solver(tb.params(gravity=(0, 0, 0)), tb.block(2, 2, 2, (0.2, 0.2, 0.3)),
                     boundary=plane)
        points = sim.boundary_pos.T.astype(np.float64)
        want = {t: weights(sheet[0], x) @ (sim.sheet_mass * sheet[2]) for t, x in probes.items()}
        for name, masses, refitted in (
                ("paper's", sim.boundary_mass.astype(np.float64), False),
                ("weir.refit", refit.refit(sim, sheet), True)):
            cells = []
            for t, x in probes.items():
                e = weights(points, x) @ masses - want[t]
                cells.append(f"{e.mean():+.2f} / {e.std():.2f} / {np.abs(e).max():.2f}")
            first = tb.rest_on_plane("nie", plane, 0.0, seconds=0.002, refitted=refitted)[0]
            print(f"| {sampling} | {name} | {' | '.join(cells)} | {first:.3f} |", flush=True)


if __name__ == "__main__":
    main()
