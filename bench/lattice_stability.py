"""Is a fill lattice stable under pressure? The linear analysis of issue 13's
resting column.

    .venv/bin/python bench/lattice_stability.py [--pressure 2000] [--samples 4000]
        [--kernel cubic]

Under a uniform pressure P, the symmetric pressure force of Weir's step,
a_i = -(m / rho0^2) sum_j (p_i + p_j) grad W(x_i - x_j), acts on small
displacements e_j = e exp(i k.x_j) of a lattice as e'' = -(2 m P / rho0^2) D(k) e,
with D(k) = sum_j H(x_ij) (1 - cos k.x_ij) and H the Hessian of the
kernel (``weir.core.kernel``, support 4r). A negative eigenvalue of D is a
mode that grows at sqrt(2 m P |D| / rho0^2); a transverse one leaves the
density unchanged, so PCISPH's density constraint does not hold it. For
each lattice at Weir's number density (one particle per d^3) it prints the
neighbour count, the lattice sum of W d^3, the most negative eigenvalue
of D over random k (in units of 1 / d^5), its k and direction, and the
e-folding time at pressure P.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
from weir import core  # noqa: E402

R = 0.01
D, H = 2 * R, 4 * R
RHO0 = 1000.0


def lattice(kind: str) -> np.ndarray:
    """The lattice vectors within the support, one particle per d^3."""
    n = 6
    i = np.array(np.meshgrid(*[np.arange(-n, n + 1)] * 3, indexing="ij")).reshape(3, -1).T
    if kind == "simple cubic":
        x = i * D
    elif kind == "bcc":
        x = i[(i % 2 == i[:, :1] % 2).all(axis=1)] * (D * 2 ** (1 / 3) / 2)
    else:  # fcc
        x = i[i.sum(axis=1) % 2 == 0] * (D * 4 ** (1 / 3) / 2)
    r = np.linalg.norm(x, axis=1)
    return x[(r > 0) & (r < H)]


def hessians(x: np.ndarray, kind: str) -> np.ndarray:
    r = np.linalg.norm(x, axis=1)
    u = x / r[:, None]
    _, dw = core.kernel(r, H, kind)
    e = 1e-4 * D  # W is a piecewise cubic: the central difference of dW is exact off the knots
    d2w = (core.kernel(r + e, H, kind)[1] - core.kernel(r - e, H, kind)[1]) / (2 * e)
    uu = u[:, :, None] * u[:, None, :]
    return d2w[:, None, None] * uu + (dw / r)[:, None, None] * (np.eye(3) - uu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pressure", type=float, default=2000.0, help="Pa (mid-column: 2 kPa)")
    ap.add_argument("--samples", type=int, default=4000)
    ap.add_argument("--kernel", default="cubic", choices=core.KERNELS)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    ks = rng.uniform(-1.0, 1.0, (args.samples, 3)) * np.pi / (0.5 * D)
    ks = np.vstack([ks, np.pi / D * np.array([[1, 0, 1], [1, 0, 0], [1, 1, 1]], float)])
    print("| lattice | neighbours | sum W d^3 | min eigenvalue of D (1/d^5) | k (pi/d) | "
          "direction | e-folding at P |")
    print("|---|---|---|---|---|---|---|")
    w0 = float(core.kernel(np.zeros(1), H, args.kernel)[0][0])
    for kind in ("simple cubic", "bcc", "fcc"):
        x = lattice(kind)
        h = hessians(x, args.kernel)
        total = (float(core.kernel(np.linalg.norm(x, axis=1), H, args.kernel)[0].sum()) + w0) * D ** 3
        worst = (np.inf, None, None)
        for k in ks:
            ev, vec = np.linalg.eigh((h * (1.0 - np.cos(x @ k))[:, None, None]).sum(axis=0))
            if ev[0] < worst[0]:
                worst = (ev[0], k, vec[:, 0])
        ev, k, vec = worst
        mass = RHO0 * D ** 3
        rate = np.sqrt(2 * mass * args.pressure * -ev / RHO0 ** 2) if ev < 0 else 0.0
        fold = f"{1 / rate:.3f} s" if rate > 0 else "stable"
        print(f"| {kind} | {len(x)} | {total:.4f} | {ev * D ** 5:+.4f} | "
              f"{np.round(k * D / np.pi, 2)} | {np.round(vec, 2)} | {fold} |")


if __name__ == "__main__":
    main()
