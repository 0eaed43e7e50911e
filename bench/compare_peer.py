"""Weir against SPlisHSPlasH's PCISPH on the same dam breaks, interleaved.

    .venv/bin/python bench/compare_peer.py [--quick] [--rounds 2] [--out bench/results]

Each configuration (fluid 50K or 200K; 10 fixed iterations or the 1 %
threshold; 1 or 2 threads) runs Weir, then SPlisHSPlasH, `--rounds` times
(A B A B ...), each run in a fresh process, so both see the same machine
load. Same particle radius (0.0125 m), time step (0.001 s), gravity, fluid
block and container; each simulator handles the container its own standard
way (Weir: wall weights; SPlisHSPlasH: Akinci 2012 boundary particles).
At 1 % each uses its own rule and minimum (Weir: mean compression, at least
3 iterations; SPlisHSPlasH: signed mean error, at least 2) and the table says
how many iterations each used. The solve cost per fluid particle and
iteration compares the solvers apart from the container: Weir's phase timer
around the correction loop, SPlisHSPlasH's own `pressureSolve` average
(which includes its warm-up steps) divided by its mean iterations.

SPlisHSPlasH comes from ../shared/peer/run_splishsplash.sh, set up into
`--peer-dir` (default .peer in the checkout) on first use.
Prints a markdown table and writes compare_peer.png and compare_peer.json.
"""
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib  # noqa: E402

PEER_SCRIPT = benchlib.ROOT.parent / "shared" / "peer" / "run_splishsplash.sh"
GLDISPATCH = "/lib/x86_64-linux-gnu/libGLdispatch.so.0"
SCENES = {"50K": benchlib.PEER_DAM, "200K": benchlib.PEER_DAM_200K}


def peer_setup(peer_dir: Path, script: Path) -> None:
    if (peer_dir / "scenes" / "bench.py").exists():
        return
    print(f"# setting up SPlisHSPlasH in {peer_dir} (downloads)", file=sys.stderr)
    subprocess.run(["bash", str(script), "setup"], check=True,
                   env=dict(os.environ, PEER_DIR=str(peer_dir)))


def run_peer(peer_dir: Path, dam, mode: str, threads: int, warm: int, steps: int,
             timeout: float) -> dict:
    """One SPlisHSPlasH run through the peer script's scene generator and
    timing driver. Weir's (nx, ny, nz) with Z up is SPlisHSPlasH's
    (nx, nz, ny) with Y up."""
    nx, ny, nz, depth = dam
    py = str(peer_dir / "venv" / "bin" / "python")
    tag = f"cmp_{nx * ny * nz}_{'it10' if mode == 'fixed10' else 'err1'}"
    scene = peer_dir / "scenes" / f"{tag}.json"
    pmin, pmax = (10, 10) if mode == "fixed10" else (2, 100)
    env = dict(os.environ, PCI_MIN=str(pmin), PCI_MAX=str(pmax))
    subprocess.run([py, str(peer_dir / "scenes" / "gen_scene.py"), str(scene), str(nx), str(nz),
                    str(ny), "4.0", "2.0", str(depth), "0"], check=True, env=env)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), LD_PRELOAD=GLDISPATCH)
    res = subprocess.run([py, str(peer_dir / "scenes" / "bench.py"), str(scene), str(warm),
                          str(steps), str(peer_dir / "out" / tag)], capture_output=True,
                         text=True, env=env, timeout=timeout)
    line = next((ln for ln in res.stdout.splitlines() if ln.startswith("RESULT")), None)
    if line is None:
        raise RuntimeError(f"SPlisHSPlasH run failed:\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}")
    kv = dict(item.split("=", 1) for item in line.split()[1:])
    solve = re.search(r"Average time: pressureSolve: ([0-9.eE+-]+) ms", res.stdout)
    out = dict(fluid=int(kv["fluid"]), boundary=int(kv["boundary"]),
               s_per_step=float(kv["s_per_step"]), iterations=float(kv["avg_iters"]),
               max_iterations_used=int(kv["max_iters"]), vmax_end=float(kv["vmax_end"]))
    if solve:
        out["solve_per_iteration_particle"] = (float(solve.group(1)) / 1e3 / out["iterations"]
                                               / out["fluid"])
    return out


def mean(xs):
    return sum(xs) / len(xs)


def summarize(rows):
    """Mean over the rounds of each configuration."""
    table = []
    for r in rows:
        w, p = r["weir"], r["peer"]
        table.append(dict(
            scene=r["scene"], fluid=w[0]["fluid"], mode=r["mode"], threads=r["threads"],
            peer=mean([x["s_per_step"] for x in p]), weir=mean([x["s_per_step"] for x in w]),
            peer_its=mean([x["iterations"] for x in p]), weir_its=mean([x["iterations"] for x in w]),
            peer_iter=mean([x.get("solve_per_iteration_particle", float("nan")) for x in p]),
            weir_iter=mean([x["solve_per_iteration_particle"] for x in w]),
            spread_peer=(min(x["s_per_step"] for x in p), max(x["s_per_step"] for x in p)),
            spread_weir=(min(x["s_per_step"] for x in w), max(x["s_per_step"] for x in w)),
            load=r["load"]))
    return table


def print_table(table):
    print("| scene | fluid | iterations | threads | SPlisHSPlasH s/step | Weir s/step | ratio "
          "| SPlisHSPlasH ns per particle-iteration | Weir ns per particle-iteration | load |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for t in table:
        its = ("10 fixed" if t["mode"] == "fixed10" else
               f"1 % (SPlisHSPlasH {t['peer_its']:.1f}, Weir {t['weir_its']:.1f})")
        print(f"| dam {t['scene']} | {t['fluid']:,} | {its} | {t['threads']} | {t['peer']:.3f} "
              f"| {t['weir']:.4f} | {t['weir'] / t['peer']:.3f} | {1e9 * t['peer_iter']:.0f} "
              f"| {1e9 * t['weir_iter']:.1f} | {t['load']} |")


def plot(table, path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    labels = [f"{t['scene']}\n{'10 it' if t['mode'] == 'fixed10' else '1 %'}\n{t['threads']} thr"
              for t in table]
    xs = range(len(table))
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(table)), 4.5))
    ax.bar([x - 0.2 for x in xs], [t["peer"] for t in table], 0.4, label="SPlisHSPlasH 2.19 PCISPH")
    ax.bar([x + 0.2 for x in xs], [t["weir"] for t in table], 0.4, label="Weir")
    for x, t in zip(xs, table):
        ax.annotate(f"{t['weir'] / t['peer']:.2f}x", (x + 0.2, t["weir"]), ha="center",
                    va="bottom", fontsize=8)
    ax.set_yscale("log")
    ax.set_xticks(list(xs))
    ax.set_xticklabels(labels, fontsize=8)
    ax.set_ylabel("s per step")
    ax.set_title("Dam break, same layout and dt: Weir / SPlisHSPlasH (interleaved runs)")
    ax.legend()
    benchlib.save_figure(fig, path)


def main():
    ap = benchlib.arguments(__doc__)
    ap.add_argument("--quick", action="store_true", help="50K only")
    ap.add_argument("--rounds", type=int, default=2, help="A B pairs per configuration")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--modes", default="fixed10,1%")
    ap.add_argument("--peer-dir", type=Path, default=benchlib.ROOT / ".peer")
    ap.add_argument("--peer-script", type=Path, default=PEER_SCRIPT)
    ap.add_argument("--timeout", type=float, default=290.0, help="s per SPlisHSPlasH run")
    args = ap.parse_args()
    peer_setup(args.peer_dir.resolve(), args.peer_script)
    args.out.mkdir(parents=True, exist_ok=True)
    # (warm-up steps, timed steps) per scene: 200K runs stay under the timeout
    counts = {"50K": (20, 40), "200K": (5, 15)}
    scenes = ["50K"] if args.quick else ["50K", "200K"]
    rows = []
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {os.cpu_count()} cpus, "
          f"{benchlib.load_note()}", flush=True)
    for scene in scenes:
        warm, steps = counts[scene]
        for mode in args.modes.split(","):
            for threads in (int(t) for t in args.threads.split(",")):
                row = dict(scene=scene, mode=mode, threads=threads, weir=[], peer=[],
                           load=benchlib.load_note())
                for _ in range(args.rounds):
                    row["weir"].append(benchlib.run_weir(scene="dam", dam=SCENES[scene],
                                                         mode=mode, threads=threads,
                                                         warm=warm, steps=steps))
                    row["peer"].append(run_peer(args.peer_dir.resolve(), SCENES[scene], mode,
                                                threads, warm, steps, args.timeout))
                    print(f"# {scene} {mode} {threads} thr: Weir "
                          f"{row['weir'][-1]['s_per_step']:.4f}, SPlisHSPlasH "
                          f"{row['peer'][-1]['s_per_step']:.4f} s/step", file=sys.stderr,
                          flush=True)
                rows.append(row)
    table = summarize(rows)
    print_table(table)
    (args.out / "compare_peer.json").write_text(json.dumps(rows, indent=1))
    plot(table, args.out / "compare_peer.png")
    print(f"# wrote {args.out / 'compare_peer.png'}")


if __name__ == "__main__":
    main()
