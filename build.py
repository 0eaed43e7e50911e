"""Build Weir's C core with cffi (API mode, out-of-line).

``python build.py`` compiles ``csrc/*.c`` into ``python/weir/_weir_core*.so``
in place; ``pip install .`` runs the same builder through setup.py's
``cffi_modules``. The declarations handed to ``cdef`` are read from
``csrc/weir.h`` between its cdef markers, the same text the C sources include.
"""
import os
import re
import sys
from pathlib import Path

from cffi import FFI

ROOT = Path(__file__).resolve().parent
CSRC = ROOT / "csrc"
HEADER = CSRC / "weir.h"

# -O3 with the x86-64-v2 level (SSE4.2, POPCNT), which every machine of this
# kind has; OpenMP for the per-particle loops. -ffp-contract=off keeps a
# float expression rounded as written (no FMA contraction), so results do not
# depend on how the compiler fuses operations.
CFLAGS = ["-O3", "-std=gnu99", "-fopenmp", "-ffp-contract=off", "-fno-math-errno",
          "-Wall", "-Wextra", "-Wno-unused-parameter"]
if os.uname().machine == "x86_64":
    CFLAGS.append("-march=x86-64-v2")


def cdef_text() -> str:
    """The public declarations between the cdef markers of weir.h."""
    text = HEADER.read_text()
    m = re.search(r"/\* cdef-begin \*/(.*?)/\* cdef-end \*/", text, re.S)
    if m is None:
        raise SystemExit(f"{HEADER}: cdef markers not found")
    return m.group(1)


def make_builder(absolute: bool) -> FFI:
    """The cffi builder; setuptools wants source paths relative to the
    project, cffi's in-place compile (which changes directory) absolute ones."""
    def path(p: Path) -> str:
        return str(p if absolute else p.relative_to(ROOT))

    ffi = FFI()
    ffi.cdef(cdef_text())
    ffi.set_source(
        "weir._weir_core",
        '#include "weir.h"',
        sources=[path(p) for p in sorted(CSRC.glob("*.c"))],
        include_dirs=[path(CSRC)],
        extra_compile_args=CFLAGS,
        extra_link_args=["-fopenmp"],
    )
    return ffi


ffibuilder = make_builder(absolute=False)

if __name__ == "__main__":
    out = make_builder(absolute=True).compile(tmpdir=str(ROOT / "build" / "cffi"),
                                              verbose="-v" in sys.argv)
    target = ROOT / "python" / "weir" / Path(out).name
    for stale in target.parent.glob("_weir_core*.so"):
        stale.unlink()
    os.replace(out, target)
    print(f"built {target.relative_to(ROOT)}")
