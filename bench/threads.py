"""Thread scaling (target P5): s/step on 1 .. N threads, interleaved.

    .venv/bin/python bench/threads.py [--threads 1,2] [--rounds 3] [--out bench/results]

The 50K and 200K dams of ../shared/peer at 10 fixed iterations and at the
1 % threshold. The thread counts alternate within each round (1 2 1 2 ...),
each run in a fresh process; the table gives the mean and the speedup over
the first thread count. Prints a markdown table, writes threads.png/.json.
"""
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402

SCENES = {"50K": benchlib.PEER_DAM, "200K": benchlib.PEER_DAM_200K}


def plot(table, threads, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(threads, [t / threads[0] for t in threads], "k:", label="ideal")
    for key, row in table.items():
        base = row[threads[0]]
        ax.plot(threads, [base / row[t] for t in threads], "o-", label=" ".join(key))
    ax.axhline(1.8, color="r", lw=0.8, label="1.8 (P5)")
    ax.set_xlabel("threads")
    ax.set_ylabel(f"speedup over {threads[0]} thread(s)")
    ax.set_xticks(threads)
    ax.legend(fontsize=8)
    benchlib.save_figure(fig, path)


def main():
    ap = benchlib.arguments(__doc__, warm=20, steps=20)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--scenes", default="50K,200K")
    ap.add_argument("--modes", default="fixed10,1%")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    threads = [int(t) for t in args.threads.split(",")]
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {os.cpu_count()} cpus", flush=True)
    header = " | ".join(f"{t} thr s/step" for t in threads)
    print(f"| scene | fluid | iterations | {header} | speedup {threads[-1]} / {threads[0]} | load |")
    print("|---|---|---|" + "---|" * len(threads) + "---|---|")
    table, raw = {}, []
    for scene in args.scenes.split(","):
        for mode in args.modes.split(","):
            load = benchlib.load_note()
            times = {t: [] for t in threads}
            for _ in range(args.rounds):
                for t in threads:
                    r = benchlib.run_weir(scene="dam", dam=SCENES[scene], mode=mode, threads=t,
                                          warm=args.warm, steps=args.steps)
                    times[t].append(r["s_per_step"])
                    raw.append(r)
            mean = {t: sum(v) / len(v) for t, v in times.items()}
            table[(scene, mode)] = mean
            cells = " | ".join(f"{mean[t]:.4f}" for t in threads)
            print(f"| dam {scene} | {r['fluid']:,} | {mode} | {cells} "
                  f"| {mean[threads[0]] / mean[threads[-1]]:.2f} | {load} |", flush=True)
    (args.out / "threads.json").write_text(json.dumps(raw, indent=1))
    plot(table, threads, args.out / "threads.png")
    print(f"# wrote {args.out / 'threads.png'}")


if __name__ == "__main__":
    main()
