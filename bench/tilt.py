"""Is the liquid a liquid? A tank under tilted gravity, relaxed: its surface's slope.

    .venv/bin/python bench/tilt.py [--degrees 2] [--blocks 8] [--kernels cubic,wendland]

A liquid at rest holds no shear stress, so its surface settles
perpendicular to gravity whatever the particles' packing. The tank of
``weir validate``'s level_surface case (the standing wave's: 0.5 m long,
filled to 0.2 m, four spacings wide, r = 5 mm, dt 0.5 ms) starts as the
fill's lattice with gravity tilted by ``--degrees`` about y, and is relaxed
by FIRE (``weir.validation.cases.relax``) in blocks of 500 steps. After each
block it prints, per kernel, the slope of the top particles' heights along
x over the slope a liquid takes (the tangent of the tilt).

A ratio below 1 is shear the particles hold, as a solid does: a lattice
that is stable under pressure holds it, one that rearranges does not. In a
standing wave that share adds to gravity's restoring pull, so the period is
short by about the square root of the ratio (``weir validate``'s
standing_wave).
"""
import argparse
import math
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
from weir import assemble, core  # noqa: E402
from weir.scene import load_scene  # noqa: E402
from weir.validation import cases, measure  # noqa: E402

R = 0.005


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--degrees", type=float, default=cases.TILT_DEGREES)
    ap.add_argument("--blocks", type=int, default=cases.TILT_BLOCKS)
    ap.add_argument("--kernels", default=",".join(core.KERNELS))
    args = ap.parse_args()
    kernels = args.kernels.split(",")
    liquid = math.tan(math.radians(args.degrees))
    sims = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.toml"
        path.write_text(cases.tilted_tank(R, args.degrees))
        for kernel in kernels:
            scene = load_scene(path, {"simulation": {"kernel": kernel}})
            sims.append(assemble.start(scene).solver)
    print(f"gravity tilted {args.degrees:g} degrees: the surface's slope / tan(tilt), "
          f"by FIRE steps\n\n| steps | " + " | ".join(kernels) + " |\n|---|"
          + "---|" * len(kernels))
    for block in range(1, args.blocks + 1):
        ratios = []
        for sim in sims:
            cases.relax(sim, cases.TILT_BLOCK)
            ratios.append(measure.surface_slope(sim.positions(), 2 * R)[2] / liquid)
        print(f"| {block * cases.TILT_BLOCK} | " + " | ".join(f"{q:.3f}" for q in ratios)
              + " |", flush=True)


if __name__ == "__main__":
    main()
