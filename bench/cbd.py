"""The paper's corner breaking dam at full size (targets P2 and P3).

    .venv/bin/python bench/cbd.py [--threads 2] [--rounds 2] [--out bench/results]

presets/scenes/cbd.toml at --resolution paper (451K fluid, the letters
"SPH" as boundary particles, dt 0.0012 s, 1 % threshold), with the paper's
boundary method (nie) and the Ihmsen 2010 baseline (ihmsen) alternating
(A B A B), each run in a fresh process. The dam is released for --warm
steps first. Prints a markdown table with the phase times, writes
cbd.png/.json. "CPU s/step / threads" is the process's CPU time per step
over the thread count: what a step costs when the threads keep their cores,
a hint (not a measurement) of the idle-machine figure on a busy machine.
"""
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402

PHASES = ("sort", "neighbors", "forces", "solve", "integrate")


def plot(table, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    bottom = [0.0] * len(table)
    names = list(table)
    for ph in PHASES:
        v = [table[m]["phases"][ph] for m in names]
        ax.bar(names, v, bottom=bottom, label=ph)
        bottom = [b + x for b, x in zip(bottom, v)]
    ax.axhline(0.4, color="r", lw=0.8, label="0.4 s (P2)")
    ax.set_ylabel("s per step")
    ax.set_title("CBD, 451K fluid, 1 % threshold")
    ax.legend(fontsize=8)
    benchlib.save_figure(fig, path)


def main():
    ap = benchlib.arguments(__doc__, warm=30, steps=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {os.cpu_count()} cpus, "
          f"{args.threads} threads, {benchlib.load_note()}", flush=True)
    runs = {"nie": [], "ihmsen": []}
    for _ in range(args.rounds):
        for method in runs:
            runs[method].append(benchlib.run_weir(scene="cbd", method=method, mode="1%",
                                                  threads=args.threads, warm=args.warm,
                                                  steps=args.steps))
    table = {}
    for method, rs in runs.items():
        k = len(rs)
        table[method] = dict(
            fluid=rs[0]["fluid"], boundary=rs[0]["boundary"],
            s_per_step=sum(r["s_per_step"] for r in rs) / k,
            cpu=sum(r["cpu_s_per_step"] for r in rs) / k,
            iterations=sum(r["iterations"] for r in rs) / k,
            phases={p: sum(r["phases"][p] for r in rs) / k for p in PHASES},
            bytes=max(r["step_peak_rss"] - r["base_rss"] for r in rs) / rs[0]["fluid"])
    print("| method | fluid | boundary | s/step | CPU s/step / threads | iterations | "
          + " | ".join(PHASES) + " | B/particle |")
    print("|---|---|---|---|---|---|" + "---|" * len(PHASES) + "---|")
    for method, t in table.items():
        ph = " | ".join(f"{t['phases'][p]:.3f}" for p in PHASES)
        print(f"| {method} | {t['fluid']:,} | {t['boundary']:,} | {t['s_per_step']:.3f} "
              f"| {t['cpu'] / args.threads:.3f} "
              f"| {t['iterations']:.1f} | {ph} | {t['bytes']:.0f} |")
    print(f"# nie / ihmsen s/step: {table['nie']['s_per_step'] / table['ihmsen']['s_per_step']:.3f}"
          f" ({benchlib.load_note()})")
    (args.out / "cbd.json").write_text(json.dumps(runs, indent=1))
    plot(table, args.out / "cbd.png")
    print(f"# wrote {args.out / 'cbd.png'}")


if __name__ == "__main__":
    main()
