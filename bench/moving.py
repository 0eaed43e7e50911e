"""What a moving obstacle costs per step: the same scene with it moving and static.

    .venv/bin/python bench/moving.py [--rounds 3] [--steps 100] [--threads 1]

A 1.2 x 0.6 m tank filled to 0.25 m at r = 7.5 mm (about 40K particles)
with a box of about 10K boundary particles standing in it: static,
keyframed to move along x at 0.2 m/s, or moved alike by a mesh per frame
(a ``mesh_sequence``, weir.deform: its particles placed from their
triangles, its masses summed again, every step). Issue 17 asks at most 15 %
more per step for the keyframed one. Each round steps the scenes
``--steps`` steps from their starts, in turn (the order reversed every
other round), and prints seconds per step; at the end the ratios to static
of the fastest rounds and of the medians.
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
from weir import assemble, deform, motion  # noqa: E402
from weir.mesh import load_mesh  # noqa: E402
from weir.scene import load_scene  # noqa: E402

TANK = """
[simulation]
particle_radius = 0.0075
time_step = 0.001
threads = {threads}
[container]
min = [0.0, 0.0, 0.0]
max = [1.2, 0.6, 0.6]
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [1.2, 0.6, 0.25]
[[obstacle]]
shape = "box"
scale = [0.4, 0.4, 0.5]
"""
STATIC = 'translation = [0.35, 0.3, 0.3]\n'
MOVING = """[[obstacle.keyframe]]
time = 0.0
translation = [0.35, 0.3, 0.3]
[[obstacle.keyframe]]
time = 1.0
translation = [0.55, 0.3, 0.3]
"""


def sequence(folder: Path) -> str:
    """The keyframed box's motion as a mesh per frame (25 fps, 1 s)."""
    box = load_mesh(load_scene(folder / "static.toml").obstacles[0], folder)
    for k in range(26):
        frame = box.copy()
        frame.apply_translation([0.2 * k / 25, 0.0, 0.0])
        frame.export(folder / f"box_{k:04d}.obj")
    return 'mesh_sequence = "box_####.obj"\n'


def setup(text: str, folder: Path, name: str):
    path = folder / f"{name}.toml"
    path.write_text(text)
    scene = load_scene(path)
    s = assemble.start(scene)
    return s.solver, s.solids.motions, s.solids.deforming, scene.simulation.time_step


def run(sim, motions, rows, dt, steps, first):
    t0 = time.perf_counter()
    for k in range(first, first + steps):
        if motions:
            deform.shape_solver(sim, rows, (k + 1) * dt, dt)
            sim.move_bodies(motion.poses(motions, (k + 1) * dt), motion.poses(motions, k * dt))
        sim.step()
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        head = TANK.format(threads=args.threads)
        scenes = {"static": setup(head + STATIC, Path(tmp), "static")}
        scenes["moving"] = setup(head + MOVING, Path(tmp), "moving")
        scenes["deforming"] = setup(head.replace('shape = "box"\nscale = [0.4, 0.4, 0.5]\n',
                                                 sequence(Path(tmp))), Path(tmp), "deforming")
    still = scenes["static"][0]
    print(f"{still.n:,} fluid, {still.boundary_mass.size:,} boundary particles; "
          f"{args.threads} thread(s), {args.steps} steps a round\n")
    print("| round | static s/step | moving s/step | deforming s/step | ratios |\n"
          "|---|---|---|---|---|")
    times = {name: [] for name in scenes}
    for r in range(args.rounds):
        order = list(scenes.items())
        for name, (sim, motions, rows, dt) in (order if r % 2 == 0 else order[::-1]):
            times[name].append(run(sim, motions, rows, dt, args.steps, r * args.steps))
        t = {name: v[-1] for name, v in times.items()}
        print(f"| {r + 1} | {t['static']:.4f} | {t['moving']:.4f} | {t['deforming']:.4f} | "
              f"{t['moving'] / t['static']:.3f}, {t['deforming'] / t['static']:.3f} |", flush=True)
    for name in ("moving", "deforming"):
        print(f"\n{name}/static: fastest rounds "
              f"{min(times[name]) / min(times['static']):.3f}, medians "
              f"{statistics.median(times[name]) / statistics.median(times['static']):.3f}")


if __name__ == "__main__":
    main()
