"""What an animated obstacle costs per step: the same scene with it moving and static.

    .venv/bin/python bench/moving.py [--rounds 3] [--steps 100] [--threads 1]

A 1.2 x 0.6 m tank filled to 0.25 m at r = 7.5 mm (about 40K particles)
with a box of about 10K boundary particles standing in it, static, or keyframed to
move along x at 0.2 m/s (issue 17: at most 15 % more per step). Each round
steps both scenes ``--steps`` steps from their starts, in turn (static,
moving, moving, static, ...), and prints seconds per step; at the end the
ratio of the fastest rounds and of the medians.
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
from weir import assemble, motion  # noqa: E402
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


def setup(text: str, folder: Path, name: str):
    path = folder / f"{name}.toml"
    path.write_text(text)
    scene = load_scene(path)
    s = assemble.start(scene)
    return s.solver, s.solids.motions, scene.simulation.time_step


def run(sim, motions, dt, steps, first):
    t0 = time.perf_counter()
    for k in range(first, first + steps):
        if motions:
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
        still = setup(head + STATIC, Path(tmp), "static")
        moving = setup(head + MOVING, Path(tmp), "moving")
    print(f"{still[0].n:,} fluid, {still[0].boundary_mass.size:,} boundary particles; "
          f"{args.threads} thread(s), {args.steps} steps a round\n")
    print("| round | static s/step | moving s/step | ratio |\n|---|---|---|---|")
    times = {"static": [], "moving": []}
    for r in range(args.rounds):
        order = [("static", still), ("moving", moving)]
        for name, (sim, motions, dt) in (order if r % 2 == 0 else order[::-1]):
            times[name].append(run(sim, motions if name == "moving" else [], dt, args.steps,
                                   r * args.steps))
        print(f"| {r + 1} | {times['static'][-1]:.4f} | {times['moving'][-1]:.4f} | "
              f"{times['moving'][-1] / times['static'][-1]:.3f} |", flush=True)
    print(f"\nfastest rounds: {min(times['moving']) / min(times['static']):.3f}, "
          f"medians: {statistics.median(times['moving']) / statistics.median(times['static']):.3f}")


if __name__ == "__main__":
    main()
