"""Time this checkout's core against another's, interleaved in one run.

    .venv/bin/python bench/against.py OTHER_CHECKOUT [--rounds N] [--steps N]

OTHER_CHECKOUT is another clone of Weir with its core built (``python
build.py`` there). Each round runs every case once per checkout, each in a
fresh process, alternating, so both see the same machine. The cases are the
50K peer dam and the paper's CBD scene at its preview resolution (16.7K
fluid, the letters sampled evenly), at 10 fixed PCISPH iterations (the same
work per step on both sides) on 2 threads, and the CBD at the 1 % threshold.
Prints the median s/step per case and checkout, and their ratio; then the
same for the fastest round (on a shared host the median moves by 20 %
between runs, the fastest round much less).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from benchlib import CHECKOUT_CASES

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
sys.path.insert(0, {bench!r})
from benchlib import checkout_case
sim = checkout_case({case!r}, {root!r}, 2)
for _ in range(100):
    sim.step()
its = 0
t = time.perf_counter()
for _ in range({steps}):
    its += sim.step().iterations
print(json.dumps({{"s_per_step": (time.perf_counter() - t) / {steps}, "iterations": its / {steps}}}))
"""

CASES = CHECKOUT_CASES


def run(checkout: Path, case: str, steps: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout / "python")}
    code = CHILD.format(bench=str(ROOT / "bench"), case=case, steps=steps, root=str(checkout))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, cwd=checkout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", type=Path)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=60)
    args = ap.parse_args()
    sides = {"this": ROOT, "other": args.other.resolve()}
    times = {(c, s): [] for c in CASES for s in sides}
    its = {}
    for _ in range(args.rounds):
        for case in CASES:
            for side, path in sides.items():
                r = run(path, case, args.steps)
                times[(case, side)].append(r["s_per_step"])
                its[(case, side)] = r["iterations"]
    for name, pick in (("median", statistics.median), ("fastest", min)):
        print(f"| case ({name}) | this s/step | other s/step | this / other | "
              f"iterations this / other |")
        print("|---|---|---|---|---|")
        for case in CASES:
            a = pick(times[(case, "this")])
            b = pick(times[(case, "other")])
            print(f"| {case} | {a:.4f} | {b:.4f} | {a / b:.3f} | "
                  f"{its[(case, 'this')]:.2f} / {its[(case, 'other')]:.2f} |")


if __name__ == "__main__":
    main()
