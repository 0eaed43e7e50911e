"""How cost and memory grow with the particle count (target P4).

    .venv/bin/python bench/scaling.py [--sizes 50000,100000,200000,450000,1000000]
                                      [--threads 2] [--mode fixed10] [--rounds 8]
                                      [--block-seconds 1.5] [--out bench/results]

The 50K dam of ../shared/peer scaled in every length by (n / 50K)^(1/3) at
the same particle radius: the same shape and cells per particle, so a flat
cost per particle-step is what ideal scaling looks like.

Time: one process holds a solver for every size; after --warm steps each,
they take turns, a block of about --block-seconds of steps each, for
--rounds rounds. The speed of these shared machines drifts by tens of
percent over seconds, so a size timed apart from the others would read
that drift as growth; here each round compares sizes that ran within
seconds of each other. The table gives the median ns per particle-step of
each size, and the median and range over the rounds of its cost over the
first size's in the same round.

Memory: each size also runs in a fresh process (--warm-memory steps): the
peak RSS while stepping (the kernel's VmHWM, reset after set-up) less the
RSS of the interpreter with numpy and weir loaded, per fluid particle; the
whole process's peak (set-up included) is shown beside it.
Prints a markdown table, writes scaling.png/.json.
"""
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402


def _child(cfg):
    """Solvers of every size, stepped in turns; prints one JSON line."""
    from weir.core import Solver, SolverParams
    sims, per_block = {}, {}
    for n in cfg["sizes"]:
        params, pos = benchlib.scaled_dam(n)
        kw = {**benchlib.iteration_kw(cfg["mode"]), "threads": cfg["threads"]}
        sim = Solver(SolverParams(**{**params.__dict__, **kw}), pos)
        for _ in range(cfg["warm"]):
            t0 = time.perf_counter()
            sim.step()
        per_block[n] = max(1, round(cfg["block_seconds"] / (time.perf_counter() - t0)))
        sims[n] = sim
    blocks = {n: [] for n in sims}
    for _ in range(cfg["rounds"]):
        for n, sim in sims.items():
            t0 = time.perf_counter()
            for _ in range(per_block[n]):
                st = sim.step()
            blocks[n].append((time.perf_counter() - t0) / per_block[n] / sim.n)
            if st.iterations != cfg["iterations"]:
                raise RuntimeError(f"{n}: {st.iterations} iterations, not {cfg['iterations']}")
    out = dict(cfg, fluid={n: s.n for n, s in sims.items()}, steps_per_block=per_block,
               blocks=blocks)
    print("SCALING " + json.dumps(out), flush=True)


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = [r["fluid"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    cost = [r["ns_per_particle_step"] for r in rows]
    lo = [c * (1 - r["vs_first_min"] / r["vs_first"]) for c, r in zip(cost, rows)]
    hi = [c * (r["vs_first_max"] / r["vs_first"] - 1) for c, r in zip(cost, rows)]
    a.errorbar(n, cost, yerr=[lo, hi], fmt="o-", capsize=3, label="Weir (range over rounds)")
    a.axhspan(cost[0] / 1.2, cost[0] * 1.2, color="0.9", label="first size +- 20 % (P4)")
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
    ap = benchlib.arguments(__doc__, warm=20)
    ap.add_argument("--sizes", default="50000,100000,200000,450000,1000000")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--mode", default="fixed10", choices=["fixed10", "1%"])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--block-seconds", type=float, default=1.5)
    ap.add_argument("--warm-memory", type=int, default=3)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.mode != "fixed10":
        raise SystemExit("--mode 1% changes the iteration count with size; time fixed10")
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {os.cpu_count()} cpus, {args.mode}, "
          f"{args.threads} threads, {args.rounds} rounds of about {args.block_seconds} s "
          f"per size", flush=True)
    mem = [benchlib.run_weir(scene="scaled", n=n, mode=args.mode, threads=args.threads,
                             warm=args.warm_memory, steps=1) for n in sizes]
    load = benchlib.load_note()
    r = benchlib.run_child([__file__, "--child", json.dumps(dict(
        sizes=sizes, mode=args.mode, iterations=10, threads=args.threads, warm=args.warm,
        rounds=args.rounds, block_seconds=args.block_seconds))], "SCALING")
    load = f"{load} / {benchlib.load_note()}"
    print(f"# load before / after timing: {load}")
    print("| fluid | s/step | particle-steps/s | ns per particle-step | vs first (median) "
          "| vs first (range) | B/particle stepping | B/particle whole process |")
    print("|---|---|---|---|---|---|---|---|")
    blocks = {int(n): v for n, v in r["blocks"].items()}
    rows = []
    for n, m in zip(sizes, mem):
        cost = statistics.median(blocks[n])
        ratios = [c / f for c, f in zip(blocks[n], blocks[sizes[0]])]
        row = dict(m, ns_per_particle_step=1e9 * cost, s_per_step=cost * m["fluid"],
                   vs_first=statistics.median(ratios), vs_first_min=min(ratios),
                   vs_first_max=max(ratios), blocks=blocks[n],
                   steps_per_block=r["steps_per_block"][str(n)], load=load)
        rows.append(row)
        print(f"| {m['fluid']:,} | {row['s_per_step']:.4f} | {1 / cost:.3g} "
              f"| {1e9 * cost:.0f} | {row['vs_first']:.2f} "
              f"| {min(ratios):.2f}-{max(ratios):.2f} "
              f"| {(m['step_peak_rss'] - m['base_rss']) / m['fluid']:.0f} "
              f"| {m['max_rss'] / m['fluid']:.0f} |", flush=True)
    (args.out / "scaling.json").write_text(json.dumps(rows, indent=1))
    plot(rows, args.out / "scaling.png")
    print(f"# wrote {args.out / 'scaling.png'}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        _child(json.loads(sys.argv[2]))
    else:
        main()
