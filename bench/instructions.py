"""Instructions per step, this checkout's core against another's, by callgrind.

    .venv/bin/python bench/instructions.py OTHER_CHECKOUT [--steps 3]

The cases of bench/against.py (the 50K peer dam and the CBD preview at 10
fixed PCISPH iterations, the CBD at 1 %), on one thread under valgrind's
callgrind. Each case runs twice per checkout, for 3 and for 3 + ``steps``
steps, in fresh processes; the difference of the instruction counts over
``steps`` is the cost of a step without the set-up. Instruction counts do
not move with the host's load, which on a shared machine moves s/step by
20-40 % between runs, so a change of a few percent in the step's cost shows;
they do not see memory stalls, which bench/against.py's times do. Needs
``valgrind`` (apt); about 10 minutes on 2 cores.
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from benchlib import CHECKOUT_CASES

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import sys
sys.path.insert(0, {bench!r})
from benchlib import checkout_case
sim = checkout_case({case!r}, {root!r}, 1)
for _ in range({steps}):
    sim.step()
"""

CASES = CHECKOUT_CASES
WARM = 3


def instructions(checkout: Path, case: str, steps: int) -> int:
    """Instructions callgrind counts for the set-up and ``steps`` steps."""
    code = CHILD.format(bench=str(ROOT / "bench"), case=case, steps=steps, root=str(checkout))
    env = {**os.environ, "PYTHONPATH": str(checkout / "python"), "OMP_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(["valgrind", "--tool=callgrind",
                              f"--callgrind-out-file={tmp}/cg.out", sys.executable, "-c", code],
                             env=env, capture_output=True, text=True, cwd=checkout)
    found = re.search(r"Collected : (\d+)", out.stderr)
    if out.returncode != 0 or not found:
        raise SystemExit(f"{case} in {checkout} failed:\n{out.stderr[-2000:]}")
    return int(found.group(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", type=Path)
    ap.add_argument("--steps", type=int, default=3)
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        raise SystemExit("bench/instructions.py needs valgrind (apt install valgrind)")
    sides = {"this": ROOT, "other": args.other.resolve()}
    jobs = [(case, side, n) for case in CASES for side in sides
            for n in (WARM, WARM + args.steps)]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        counts = dict(zip(jobs, pool.map(
            lambda job: instructions(sides[job[1]], job[0], job[2]), jobs)))
    print("| case | this, instructions/step | other | this / other |\n|---|---|---|---|")
    for case in CASES:
        per = {side: (counts[(case, side, WARM + args.steps)] - counts[(case, side, WARM)])
               / args.steps for side in sides}
        print(f"| {case} | {per['this'] / 1e6:.1f} M | {per['other'] / 1e6:.1f} M | "
              f"{per['this'] / per['other']:.3f} |")


if __name__ == "__main__":
    main()
