"""Time the OpenVDB and surface-mesh export of one frame (weir.vdb).

    .venv/bin/python bench/bench_vdb.py [--n 100000] [--repeat 2] [--voxel-r 0.5]

Two clouds of about n particles at r = 0.0125 m: a lattice block of spacing
2r (a dam at rest) and a random blob (uniform in a ball, the same mean
spacing, with a random velocity field). Prints seconds per .vdb file, per
PLY mesh, for both through write_frame (one surface), and the file sizes.
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from weir import vdb

R = 0.0125


def lattice_block(n):
    side = round(n ** (1 / 3))
    axes = [R + 2 * R * np.arange(m) for m in (side, side, side)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def random_blob(n, rng):
    radius = 2 * R * (3 * n / (4 * np.pi)) ** (1 / 3)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return d * radius * rng.random(n)[:, None] ** (1 / 3)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--voxel-r", type=float, default=None,
                    help="voxel size in units of r (default: vdb.default_voxel_size)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    dx = vdb.default_voxel_size(R) if args.voxel_r is None else args.voxel_r * R
    with tempfile.TemporaryDirectory() as tmp:
        for name, pos in (("lattice block", lattice_block(args.n)),
                          ("random blob", random_blob(args.n, rng))):
            pos = np.ascontiguousarray(pos, np.float32)
            n = len(pos)
            vel = np.ascontiguousarray(rng.normal(size=(n, 3)), np.float32)
            density = np.full(n, 1000.0, np.float32)
            ids = np.arange(n, dtype=np.int32)
            times = {"vdb": [], "ply": [], "both": []}
            for _ in range(args.repeat):
                t = time.perf_counter()
                vdb.write_vdb(Path(tmp) / "f.vdb", pos, vel, density, ids, R, dx, {"frame": 0})
                times["vdb"].append(time.perf_counter() - t)
                t = time.perf_counter()
                vdb.write_surface_mesh(Path(tmp) / "f.ply", pos, vel, R, dx)
                times["ply"].append(time.perf_counter() - t)
                t = time.perf_counter()
                vdb.write_frame(Path(tmp) / "f.vdb", Path(tmp) / "f.ply", pos, vel, density, ids,
                                R, dx, {"frame": 0})
                times["both"].append(time.perf_counter() - t)
            sizes = {k: (Path(tmp) / f"f.{k}").stat().st_size / 1e6 for k in ("vdb", "ply")}
            print(f"{name}: {n} particles, voxel {dx} m: "
                  f"vdb {min(times['vdb']):.2f} s ({sizes['vdb']:.1f} MB), "
                  f"mesh {min(times['ply']):.2f} s ({sizes['ply']:.1f} MB), "
                  f"both via write_frame {min(times['both']):.2f} s")


if __name__ == "__main__":
    main()
