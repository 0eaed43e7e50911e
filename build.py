"""Build Weir's cffi extensions (API mode, out-of-line).

Two extensions:

- ``weir._weir_core``: the C core, ``csrc/*.c``; ``cdef`` reads ``csrc/weir.h``
  between its cdef markers, the same text the C sources include.
- ``weir._weir_vdb``: the OpenVDB export, ``csrc/vdb/weir_vdb.cpp`` (C++17,
  linked with libopenvdb, TBB and Imath); ``cdef`` reads ``csrc/vdb/weir_vdb.h``.
  Built only when the OpenVDB headers are installed (Debian: libopenvdb-dev and
  libboost-dev); without them the core still builds and ``weir.vdb`` says what
  to install.

``python build.py`` compiles in place into ``python/weir/`` only what is missing
or older than its sources (``--force`` rebuilds all; the VDB unit alone takes
over a minute); ``pip install .`` runs both builders through setup.py's
``cffi_modules``.
"""
import os
import re
import sys
from pathlib import Path

from cffi import FFI

ROOT = Path(__file__).resolve().parent
CSRC = ROOT / "csrc"
HEADER = CSRC / "weir.h"
VDB_SRC = CSRC / "vdb"
VDB_HEADER = VDB_SRC / "weir_vdb.h"
PACKAGE = ROOT / "python" / "weir"

# -O3 with the x86-64-v2 level (SSE4.2, POPCNT), which every machine of this
# kind has (csrc/simd.c's functions are compiled for AVX2 and chosen at run
# time); OpenMP for the per-particle loops. -ffp-contract=off keeps a
# float expression rounded as written (no FMA contraction), so results do not
# depend on how the compiler fuses operations.
CFLAGS = ["-O3", "-std=gnu99", "-fopenmp", "-ffp-contract=off", "-fno-math-errno",
          "-Wall", "-Wextra", "-Wno-unused-parameter"]
if os.uname().machine == "x86_64":
    CFLAGS.append("-march=x86-64-v2")

# OpenVDB 10 (Debian 12): its headers include <Imath/half.h> and Boost; the
# library needs TBB and Imath at link time (blosc and zlib come with it).
VDB_INCLUDE = Path("/usr/include/openvdb/openvdb.h")
# -g0: no debug info (Python's default -g makes the module 57 MB of OpenVDB templates)
VDB_CXXFLAGS = ["-O2", "-g0", "-std=c++17", "-fno-math-errno", "-Wall", "-Wno-unused-parameter"]
VDB_LIBS = ["openvdb", "tbb", "Imath-3_1"]


def cdef_text(header: Path = HEADER) -> str:
    """The public declarations between the cdef markers of ``header``."""
    text = header.read_text()
    m = re.search(r"/\* cdef-begin \*/(.*?)/\* cdef-end \*/", text, re.S)
    if m is None:
        raise SystemExit(f"{header}: cdef markers not found")
    return m.group(1)


def vdb_available() -> bool:
    """Whether the OpenVDB development headers are installed."""
    return VDB_INCLUDE.exists()


def _path(p: Path, absolute: bool) -> str:
    # setuptools wants source paths relative to the project, cffi's in-place
    # compile (which changes directory) absolute ones.
    return str(p if absolute else p.relative_to(ROOT))


def make_builder(absolute: bool) -> FFI:
    """The cffi builder of the C core."""
    ffi = FFI()
    ffi.cdef(cdef_text())
    ffi.set_source(
        "weir._weir_core",
        '#include "weir.h"',
        sources=[_path(p, absolute) for p in sorted(CSRC.glob("*.c"))],
        include_dirs=[_path(CSRC, absolute)],
        extra_compile_args=CFLAGS,
        extra_link_args=["-fopenmp"],
    )
    return ffi


def make_vdb_builder(absolute: bool) -> FFI:
    """The cffi builder of the OpenVDB export (C++)."""
    ffi = FFI()
    ffi.cdef(cdef_text(VDB_HEADER))
    ffi.set_source(
        "weir._weir_vdb",
        '#include "weir_vdb.h"',
        source_extension=".cpp",
        sources=[_path(VDB_SRC / name, absolute) for name in ("weir_vdb.cpp", "surface.cpp")],
        include_dirs=[_path(VDB_SRC, absolute)],
        extra_compile_args=VDB_CXXFLAGS,
        libraries=VDB_LIBS,
        language="c++",
    )
    return ffi


ffibuilder = make_builder(absolute=False)
vdbbuilder = make_vdb_builder(absolute=False) if vdb_available() else None

# module name -> (builder factory, the sources whose mtimes decide staleness)
EXTENSIONS = {
    "_weir_core": (make_builder, lambda: [*CSRC.glob("*.c"), *CSRC.glob("*.h")]),
    "_weir_vdb": (make_vdb_builder, lambda: [*VDB_SRC.glob("*.cpp"), *VDB_SRC.glob("*.h")]),
}


def is_stale(module: str) -> bool:
    """True if ``python/weir/<module>*.so`` is missing or older than a source (or build.py)."""
    built = list(PACKAGE.glob(f"{module}*.so"))
    if not built:
        return True
    sources = [*EXTENSIONS[module][1](), Path(__file__).resolve()]
    return max(p.stat().st_mtime for p in sources) > min(p.stat().st_mtime for p in built)


def build_in_place(module: str, verbose: bool) -> None:
    make = EXTENSIONS[module][0]
    out = make(absolute=True).compile(tmpdir=str(ROOT / "build" / "cffi"), verbose=verbose)
    target = PACKAGE / Path(out).name
    for stale in PACKAGE.glob(f"{module}*.so"):
        stale.unlink()
    os.replace(out, target)
    print(f"built {target.relative_to(ROOT)}")


if __name__ == "__main__":
    force = "--force" in sys.argv
    for name in EXTENSIONS:
        if name == "_weir_vdb" and not vdb_available():
            print(f"skipped weir.{name}: OpenVDB headers not found ({VDB_INCLUDE}); "
                  "install libopenvdb-dev libboost-dev")
        elif force or is_stale(name):
            build_in_place(name, verbose="-v" in sys.argv)
        else:
            print(f"weir.{name} is up to date")
