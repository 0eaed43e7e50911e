"""Thread scaling (target P5): s/step on 1 .. N threads, interleaved.

    .venv/bin/python bench/threads.py [--threads 1,2] [--blocks 12] [--out bench/results]

The 50K and 200K dams of ../shared/peer at 10 fixed iterations and at the
1 % threshold. Each case runs in a fresh process that holds one solver per
thread count, all started from the same state; they take turns, a block of
--block-steps steps each, for --blocks rounds. Results do not depend on the
thread count, so every solver steps through the same states, and two
neighbouring blocks see the same machine: the speed of these shared
machines drifts by tens of percent over seconds, which separate runs
would read as a change of speedup. The table gives the median s/step of
each thread count, the median of the blocks' speedups (first thread count's
time over the last's, within one round) and their range. Prints a markdown
table, writes threads.png/.json.
"""
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402

SCENES = {"50K": benchlib.PEER_DAM, "200K": benchlib.PEER_DAM_200K}


def _child(cfg):
    """One case: solvers for every thread count, stepped in turns; prints JSON."""
    from weir.core import Solver, SolverParams
    params, pos = benchlib.peer_dam(*cfg["dam"])
    kw = benchlib.iteration_kw(cfg["mode"])
    sims = {t: Solver(SolverParams(**{**params.__dict__, **kw, "threads": t}), pos)
            for t in cfg["threads"]}
    for sim in sims.values():
        for _ in range(cfg["warm"]):
            sim.step()
    blocks = {t: [] for t in sims}
    iterations = []
    for _ in range(cfg["blocks"]):
        for t, sim in sims.items():
            t0 = time.perf_counter()
            for _ in range(cfg["block_steps"]):
                st = sim.step()
            blocks[t].append((time.perf_counter() - t0) / cfg["block_steps"])
        iterations.append(st.iterations)
    states = [sim.pos.tobytes() for sim in sims.values()]
    out = dict(cfg, fluid=len(pos), blocks={str(t): v for t, v in blocks.items()},
               iterations=statistics.mean(iterations), same_state=len(set(states)) == 1)
    print("THREADS " + json.dumps(out), flush=True)


def run_case(**cfg):
    return benchlib.run_child([__file__, "--child", json.dumps(cfg)], "THREADS")


def plot(table, threads, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(threads, [t / threads[0] for t in threads], "k:", label="ideal")
    for key, speedup in table.items():
        ax.plot(threads, [speedup[t] for t in threads], "o-", label=" ".join(key))
    ax.axhline(1.8, color="r", lw=0.8, label="1.8 (P5)")
    ax.set_xlabel("threads")
    ax.set_ylabel(f"speedup over {threads[0]} thread(s)")
    ax.set_xticks(threads)
    ax.legend(fontsize=8)
    benchlib.save_figure(fig, path)


def main():
    ap = benchlib.arguments(__doc__, warm=20)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--scenes", default="50K,200K")
    ap.add_argument("--modes", default="fixed10,1%")
    ap.add_argument("--blocks", type=int, default=12)
    ap.add_argument("--block-steps", type=int, default=4)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    threads = [int(t) for t in args.threads.split(",")]
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {os.cpu_count()} cpus, "
          f"{args.blocks} blocks of {args.block_steps} steps", flush=True)
    header = " | ".join(f"{t} thr s/step" for t in threads)
    print(f"| scene | fluid | iterations | {header} | speedup {threads[-1]} / {threads[0]} "
          f"| range over blocks | load |")
    print("|---|---|---|" + "---|" * len(threads) + "---|---|---|")
    table, raw = {}, []
    for scene in args.scenes.split(","):
        for mode in args.modes.split(","):
            load = benchlib.load_note()
            r = run_case(dam=SCENES[scene], mode=mode, threads=threads, warm=args.warm,
                         blocks=args.blocks, block_steps=args.block_steps)
            if not r["same_state"]:
                raise RuntimeError(f"{scene} {mode}: the thread counts reached different states")
            raw.append(r)
            times = {t: r["blocks"][str(t)] for t in threads}
            median = {t: statistics.median(v) for t, v in times.items()}
            ratios = {t: [a / b for a, b in zip(times[threads[0]], v)] for t, v in times.items()}
            table[(scene, mode)] = {t: statistics.median(v) for t, v in ratios.items()}
            last = ratios[threads[-1]]
            cells = " | ".join(f"{median[t]:.4f}" for t in threads)
            print(f"| dam {scene} | {r['fluid']:,} | {mode} | {cells} "
                  f"| {statistics.median(last):.2f} | {min(last):.2f}-{max(last):.2f} "
                  f"| {load} |", flush=True)
    (args.out / "threads.json").write_text(json.dumps(raw, indent=1))
    plot(table, threads, args.out / "threads.png")
    print(f"# wrote {args.out / 'threads.png'}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        _child(json.loads(sys.argv[2]))
    else:
        main()
