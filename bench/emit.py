"""What an emitter and a sink cost per step: the same tank with and without them.

    .venv/bin/python bench/emit.py [--rounds 3] [--steps 100] [--threads 2]

A 1 x 0.5 m tank filled to 0.4 m at r = 5 mm (200K particles). The flowing
one has a disc emitter above it adding 10K particles per second (radius
5.6 cm, 1 m/s down) and a sink box in a corner of the tank: each step then
adds the layers due (weir.flow: the room test), holds the emitter's
newest layers, and removes what is in the sink. Issue 18 asks at most 5 %
more per step. Each round steps both scenes ``--steps`` steps on from
where they were, in turn (the order reversed every other round), and prints
seconds per step and the particle counts; at the end the ratios of the
fastest rounds and of the medians.
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
from weir import assemble  # noqa: E402
from weir.flow import Flow  # noqa: E402
from weir.scene import load_scene  # noqa: E402

TANK = """
[simulation]
particle_radius = 0.005
time_step = 0.001
threads = {threads}
[container]
min = [0.0, 0.0, 0.0]
max = [1.0, 0.5, 0.6]
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [1.0, 0.5, 0.4]
"""
FLOW = """
[[emitter]]
center = [0.5, 0.25, 0.55]
radius = 0.0564
speed = 1.0
[[sink]]
min = [0.9, 0.4, 0.0]
max = [1.0, 0.5, 0.1]
"""


def setup(text: str, folder: Path, name: str):
    path = folder / f"{name}.toml"
    path.write_text(text)
    scene = load_scene(path)
    solver = assemble.start(scene).solver
    return solver, Flow(scene, solver.n), scene.step_time


def run(sim, flow, dt, steps, first):
    t0 = time.perf_counter()
    for k in range(first, first + steps):
        flow.before(sim, k * dt, dt)
        sim.step()
        flow.hold(sim, (k + 1) * dt)
        flow.after(sim)
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        head = TANK.format(threads=args.threads)
        scenes = {"still": setup(head, Path(tmp), "still"),
                  "flowing": setup(head + FLOW, Path(tmp), "flowing")}
    flow = scenes["flowing"][1]
    print(f"{scenes['still'][0].n:,} fluid particles; the emitter adds "
          f"{flow.emitters[0].rate:,.0f} per second; {args.threads} thread(s), "
          f"{args.steps} steps a round\n")
    print("| round | still s/step | flowing s/step | ratio | flowing particles |\n"
          "|---|---|---|---|---|")
    times = {name: [] for name in scenes}
    for r in range(args.rounds):
        order = list(scenes.items())
        for name, (sim, fl, dt) in (order if r % 2 == 0 else order[::-1]):
            times[name].append(run(sim, fl, dt, args.steps, r * args.steps))
        t = {name: v[-1] for name, v in times.items()}
        print(f"| {r + 1} | {t['still']:.4f} | {t['flowing']:.4f} | "
              f"{t['flowing'] / t['still']:.3f} | {scenes['flowing'][0].n:,} |", flush=True)
    print(f"\nflowing/still: fastest rounds {min(times['flowing']) / min(times['still']):.3f}, "
          f"medians {statistics.median(times['flowing']) / statistics.median(times['still']):.3f}"
          f"; emitted {flow.added:,}, removed {flow.removed:,}")


if __name__ == "__main__":
    main()
