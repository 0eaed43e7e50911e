"""How cost and memory grow with the particle count (target P4).

    .venv/bin/python bench/scaling.py [--sizes 50000,100000,200000,450000,1000000]
                                      [--threads 2] [--mode fixed10] [--out bench/results]

The 50K dam of ../shared/peer scaled in every length by (n / 50K)^(1/3) at
the same particle radius: the same shape and cells per particle, so a flat
cost per particle-step is what ideal scaling looks like. Each size runs in a
fresh process. Memory is the peak RSS while stepping (the kernel's VmHWM,
reset after set-up) less the RSS of the interpreter with numpy and weir
loaded, per fluid particle; the whole process's peak (set-up included) is
shown beside it. Prints a markdown table, writes scaling.png/.json.
"""
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = [r["fluid"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    cost = [1e9 * r["s_per_step"] / r["fluid"] for r in rows]
    a.plot(n, cost, "o-", label="Weir")
    a.axhspan(cost[0] / 1.2, cost[0] * 1.2, color="0.9", label="50K +- 20 % (P4)")
    a.set_xscale("log")
    a.set_xlabel("fluid particles")
    a.set_ylabel("ns per particle-step")
    a.set_ylim(0, 1.5 * max(cost))
    a.legend()
    b.plot(n, [(r["step_peak_rss"] - r["base_rss"]) / r["fluid"] for r in rows], "o-",
           label="peak RSS while stepping")
    b.plot(n, [r["max_rss"] / r["fluid"] for r in rows], "s--", label="whole process")
    b.axhline(250, color="r", lw=0.8, label="250 B (P4)")
    b.set_xscale("log")
    b.set_yscale("log")
    b.set_xlabel("fluid particles")
    b.set_ylabel("bytes per fluid particle")
    b.legend()
    fig.suptitle(f"Scaled dam break, {rows[0]['mode']}, {rows[0]['threads']} threads")
    benchlib.save_figure(fig, path)


def main():
    ap = benchlib.arguments(__doc__, warm=20, steps=10)
    ap.add_argument("--sizes", default="50000,100000,200000,450000,1000000")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--mode", default="fixed10", choices=["fixed10", "1%"])
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {os.cpu_count()} cpus, "
          f"{args.mode}, {args.threads} threads", flush=True)
    print("| fluid | s/step | particle-steps/s | ns per particle-step | vs first | iterations "
          "| B/particle stepping | B/particle whole process | load |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        load = benchlib.load_note()
        r = benchlib.run_weir(scene="scaled", n=n, mode=args.mode, threads=args.threads,
                              warm=args.warm, steps=args.steps)
        rows.append(r)
        cost = r["s_per_step"] / r["fluid"]
        first = rows[0]["s_per_step"] / rows[0]["fluid"]
        print(f"| {r['fluid']:,} | {r['s_per_step']:.4f} | {r['fluid'] / r['s_per_step']:.3g} "
              f"| {1e9 * cost:.0f} | {cost / first:.2f} | {r['iterations']:.1f} "
              f"| {(r['step_peak_rss'] - r['base_rss']) / r['fluid']:.0f} "
              f"| {r['max_rss'] / r['fluid']:.0f} | {load} |", flush=True)
    (args.out / f"scaling.json").write_text(json.dumps(rows, indent=1))
    plot(rows, args.out / "scaling.png")
    print(f"# wrote {args.out / 'scaling.png'}")


if __name__ == "__main__":
    main()
