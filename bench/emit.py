"""What an emitter and a sink cost per step: the same tank with and without them.

    .venv/bin/python bench/emit.py [--rounds 3] [--steps 100] [--threads 2]

A 1 x 0.5 m tank filled to 0.4 m at r = 5 mm (200K particles). "emitting"
has a disc emitter above it adding 10K particles per second (radius 5.6
cm, 1 m/s down); "and a sink" also has a sink box across the jet, 3 cm
below the emitter, that takes it all away again. Each step then adds the
layers due (weir.flow: the room test), holds the emitter's newest layers,
and removes what is in the sink. Issue 18 asks at most 5 % more per step.
Every scene runs a fixed ``--iterations`` PCISPH corrections per step, so
that the splash of the jet costs no extra iterations and the ratio is what
the flow itself costs. Each round steps the scenes ``--steps`` steps on
from where they were, in turn (the order reversed every other round), and
prints seconds per step; at the end the ratios of the fastest rounds and
of the medians, and the milliseconds per step spent in weir.flow.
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
min_iterations = {iterations}
max_iterations = {iterations}
[container]
min = [0.0, 0.0, 0.0]
max = [1.0, 0.5, 0.6]
[[fluid_box]]
min = [0.0, 0.0, 0.0]
max = [1.0, 0.5, 0.4]
"""
EMITTER = """
[[emitter]]
center = [0.5, 0.25, 0.55]
radius = 0.0564
speed = 1.0
"""
SINK = """
[[sink]]
min = [0.4, 0.15, 0.5]
max = [0.6, 0.35, 0.52]
"""


def setup(text: str, folder: Path, name: str):
    path = folder / f"{name}.toml"
    path.write_text(text)
    scene = load_scene(path)
    solver = assemble.start(scene).solver
    return solver, Flow(scene, solver.n), scene.step_time


def run(sim, flow, dt, steps, first):
    t0 = time.perf_counter()
    inside = 0.0
    for k in range(first, first + steps):
        t1 = time.perf_counter()
        flow.before(sim, k * dt, dt)
        inside += time.perf_counter() - t1
        sim.step()
        t1 = time.perf_counter()
        flow.hold(sim, (k + 1) * dt)
        flow.after(sim)
        inside += time.perf_counter() - t1
    return (time.perf_counter() - t0) / steps, inside / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=4)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        head = TANK.format(threads=args.threads, iterations=args.iterations)
        scenes = {"still": setup(head, Path(tmp), "still"),
                  "emitting": setup(head + EMITTER, Path(tmp), "emitting"),
                  "and a sink": setup(head + EMITTER + SINK, Path(tmp), "sink")}
    print(f"{scenes['still'][0].n:,} fluid particles; the emitter adds "
          f"{scenes['emitting'][1].emitters[0].rate:,.0f} per second; {args.threads} "
          f"thread(s), {args.iterations} iterations a step, {args.steps} steps a round\n")
    print("| round | still s/step | emitting s/step | and a sink s/step | ratios |\n"
          "|---|---|---|---|---|")
    times = {name: [] for name in scenes}
    spent = {name: [] for name in scenes}
    for r in range(args.rounds):
        order = list(scenes.items())
        for name, (sim, fl, dt) in (order if r % 2 == 0 else order[::-1]):
            total, inside = run(sim, fl, dt, args.steps, r * args.steps)
            times[name].append(total)
            spent[name].append(inside)
        t = {name: v[-1] for name, v in times.items()}
        print(f"| {r + 1} | {t['still']:.4f} | {t['emitting']:.4f} | {t['and a sink']:.4f} | "
              f"{t['emitting'] / t['still']:.3f}, {t['and a sink'] / t['still']:.3f} |",
              flush=True)
    for name in ("emitting", "and a sink"):
        sim, fl, _ = scenes[name]
        print(f"\n{name}/still: fastest rounds {min(times[name]) / min(times['still']):.3f}, "
              f"medians {statistics.median(times[name]) / statistics.median(times['still']):.3f}"
              f"; in weir.flow {1e3 * statistics.median(spent[name]):.2f} ms/step; "
              f"emitted {fl.added:,}, removed {fl.removed:,}, now {sim.n:,}")


if __name__ == "__main__":
    main()
