"""Per-frame VDB and mesh export, and re-export of an existing particle cache.

The bake and ``weir export`` call the same function, ``export_arrays``, so
a frame exported later from its PLY file is made exactly as the bake made
it. ``export_cache`` reads the PLY frames of a cache and exports a range of
them in parallel over frames (one process per frame at a time, or one Dask
task per frame on a cluster's workers); a frame that
fails is reported with its path while the others complete, and the manifest
is updated (atomically) with what exists afterwards.

Layout of a cache folder::

    frame_NNNN.ply          particles (written by the bake only)
    vdb/frame_NNNN.vdb      grids: surface, vel, density, points
    mesh/frame_NNNN.ply     surface mesh (or .obj)
    state/state_NNNN.npz    resume snapshot (weir.state)
    manifest.json
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__, cluster, manifest
from .checks import voxel_grid_bytes, voxel_size_problem
from .errors import WeirError
from .extras import needs_extra
from .lock import folder_lock

FRAME_NAME = "frame_{:04d}.ply"
#: The rigid bodies' states per frame (weir.rigid), frame_NNNN.json.
BODIES_DIR = "bodies"
VDB_DIR = "vdb"
MESH_DIR = "mesh"
MESH_FORMATS = ("ply", "obj")
#: How the export processes start. Not "fork": a process that has run the
#: OpenVDB writer (a bake, the Blender add-on) holds TBB and OpenMP thread
#: pools that a forked child inherits in a broken state and can hang on.
START_METHOD = "spawn"


@dataclass(frozen=True)
class ExportSettings:
    """What to export per frame.

    Attributes
    ----------
    vdb, mesh : bool
        Write ``vdb/frame_NNNN.vdb`` and ``mesh/frame_NNNN.<mesh_format>``.
    mesh_format : str
        "ply" (binary, with per-vertex velocity) or "obj".
    particle_radius : float
        r in m.
    voxel_size : float
        m; 0 = ``weir.vdb.default_voxel_size(particle_radius)``.
    fps : float
        Frames per second, written into the VDB metadata.
    """

    vdb: bool = False
    mesh: bool = False
    mesh_format: str = "ply"
    particle_radius: float = 0.025
    voxel_size: float = 0.0
    fps: float = 24.0

    @property
    def any(self) -> bool:
        return self.vdb or self.mesh


def vdb_name(frame: int) -> str:
    """The VDB file of a frame, relative to the cache folder."""
    return f"{VDB_DIR}/frame_{frame:04d}.vdb"


def mesh_name(frame: int, mesh_format: str) -> str:
    """The mesh file of a frame, relative to the cache folder."""
    return f"{MESH_DIR}/frame_{frame:04d}.{mesh_format}"


def _vdb():
    try:
        from . import vdb
    except ImportError as e:
        raise WeirError(f"VDB and mesh export are not available ({e}); build the OpenVDB "
                        "unit with `python build.py`") from e
    if not getattr(vdb, "available", lambda: True)():
        raise WeirError("VDB and mesh export are not available: the OpenVDB unit is not "
                        "built (install libopenvdb-dev and libboost-dev, then run "
                        "`python build.py` or `pip install -e .`)")
    return vdb


def check_export() -> None:
    """Raise WeirError unless ``weir.vdb`` can write VDB files and meshes."""
    _vdb()


def _mkdir(folder: Path) -> None:
    try:
        folder.mkdir(exist_ok=True)
    except OSError as e:
        raise WeirError(f"cannot create the folder {folder}: {e.strerror or e}") from e


def export_arrays(out: Path, frame: int, positions: np.ndarray, velocities: np.ndarray,
                  density: np.ndarray, ids: np.ndarray,
                  settings: ExportSettings) -> dict[str, str]:
    """Write the VDB file and/or mesh of one frame.

    Parameters
    ----------
    out : Path
        The cache folder.
    frame : int
    positions, velocities : (n, 3) float32 arrays
        m and m/s.
    density : (n,) float32 array
        kg/m^3.
    ids : (n,) int32 array
    settings : ExportSettings

    Returns
    -------
    dict
        Output kind ("vdb", "mesh") -> file name relative to ``out``.

    Raises
    ------
    WeirError
        Naming the file that could not be written.
    """
    written: dict[str, str] = {}
    if not settings.any:
        return written
    vdb = _vdb()
    positions = np.ascontiguousarray(positions, np.float32)
    velocities = np.ascontiguousarray(velocities, np.float32)
    density = np.ascontiguousarray(density, np.float32)
    ids = np.ascontiguousarray(ids, np.int32)
    r = settings.particle_radius
    voxel = settings.voxel_size or vdb.default_voxel_size(r)
    vdb_path = mesh_path = None
    if settings.vdb:
        _mkdir(out / VDB_DIR)
        written["vdb"] = vdb_name(frame)
        vdb_path = out / written["vdb"]
    if settings.mesh:
        _mkdir(out / MESH_DIR)
        written["mesh"] = mesh_name(frame, settings.mesh_format)
        mesh_path = out / written["mesh"]
    metadata = {"creator": f"weir {__version__}", "frame": frame, "fps": settings.fps,
                "units": "meters", "up_axis": "Z"}
    # one call builds the surface once for both files (most of the export time)
    _guard(vdb_path or mesh_path, vdb.write_frame, vdb_path, mesh_path, positions, velocities,
           density, ids, r, voxel, metadata)
    return written


def _guard(path: Path, write, *args) -> None:
    """Call a writer; an OSError it lets through becomes a WeirError naming ``path``."""
    try:
        write(*args)
    except OSError as e:
        raise WeirError(f"cannot write {path}: {e.strerror or e}") from e


def export_frame(out: Path, frame: int, settings: ExportSettings) -> dict[str, str]:
    """Export one frame of a cache from its PLY file (``export_arrays``).

    Raises
    ------
    WeirError
        Naming the PLY file that cannot be read or the file that cannot be written.
    """
    from .ply import read_ply

    path = out / FRAME_NAME.format(frame)
    try:
        v = read_ply(path)
    except OSError as e:
        raise WeirError(f"cannot read {path}: {e.strerror or e}") from e
    try:
        positions = np.stack([v["x"], v["y"], v["z"]], axis=1)
        velocities = np.stack([v["vx"], v["vy"], v["vz"]], axis=1)
        density, ids = v["density"], v["id"]
    except KeyError as e:
        raise WeirError(f"{path}: not a Weir particle frame (no property {e})") from None
    return export_arrays(out, frame, positions, velocities, density, ids, settings)


def parse_frames(text: str | None, available: list[int]) -> list[int]:
    """The frames of ``available`` that ``text`` selects.

    ``text`` is ``A:B`` (A to B, both included), ``A:`` (from A), ``:B`` (up
    to B), ``N`` (one frame) or None (all).

    Raises
    ------
    WeirError
        For text of another form, a range with A > B, or a range holding no
        frame of the cache.
    """
    if text is None:
        return list(available)
    parts = text.split(":")
    try:
        if len(parts) == 1:
            lo = hi = int(parts[0])
        elif len(parts) == 2:
            lo = int(parts[0]) if parts[0].strip() else min(available, default=1)
            hi = int(parts[1]) if parts[1].strip() else max(available, default=0)
        else:
            raise ValueError
    except ValueError:
        raise WeirError(f"--frames {text!r}: expected A:B, A:, :B or N (frame numbers, "
                        "both ends included)") from None
    if lo > hi:
        raise WeirError(f"--frames {text!r}: the first frame {lo} is after the last {hi}")
    chosen = [f for f in available if lo <= f <= hi]
    if not chosen:
        span = f"{min(available)}..{max(available)}" if available else "none"
        raise WeirError(f"--frames {text!r}: the cache has no frame in that range "
                        f"(frames {span})")
    return chosen


@dataclass(frozen=True)
class ExportReport:
    """What ``export_cache`` did.

    Attributes
    ----------
    frames : tuple of int
        Frames exported without error.
    failures : tuple of (int, str)
        Frame and message of each frame that failed.
    seconds : float
    """

    frames: tuple[int, ...]
    failures: tuple[tuple[int, str], ...]
    seconds: float


def export_cache(cache: str | Path, vdb: bool = False, mesh: bool = False,
                 frames: str | None = None, voxel_size: float | None = None,
                 mesh_format: str | None = None, workers: int | None = None,
                 progress: bool = True, scheduler: str | None = None) -> ExportReport:
    """Build VDB files and/or meshes from the PLY frames of a cache.

    Parameters
    ----------
    cache : str or Path
        A bake's output folder (PLY frames and ``manifest.json``).
    vdb, mesh : bool
        What to build; at least one.
    frames : str, optional
        A range for ``parse_frames``; default all frames of the manifest.
    voxel_size : float, optional
        m; default the bake's ``[output] voxel_size`` (0 = from the radius).
    mesh_format : str, optional
        "ply" or "obj"; default the bake's ``[output] mesh_format``.
    workers : int, optional
        Processes, default ``os.cpu_count()``; 1 runs in this process.
    progress : bool
        Print "frame i/N" with the ETA on stderr.
    scheduler : str, optional
        Address of a Dask scheduler: the frames are spread over its workers
        (one task per frame; every worker must see ``cache``) instead of
        local processes.

    Raises
    ------
    WeirError
        For a bad cache folder or frame range; after the others complete, if
        any frame failed (the message lists each frame and path).
    """
    cache = Path(cache)
    if not (vdb or mesh):
        raise WeirError("nothing to export: give --vdb and/or --mesh")
    if scheduler is not None:
        with needs_extra("weir export --scheduler"):
            import distributed  # noqa: F401  (checked before the cache is read)
    with folder_lock(cache, "export", missing_ok=True):
        return _export_locked(cache, vdb, mesh, frames, voxel_size, mesh_format, workers,
                              progress, scheduler)


def _check_grid_memory(cache: Path, settings: "ExportSettings", particles: int,
                       workers: int) -> None:
    """Refuses, before any frame, an export whose grids cannot fit: each
    worker holds a frame's (``voxel_grid_bytes``)."""
    from .core import available_bytes

    if not (settings.vdb or settings.mesh) or particles <= 0:
        return
    r = settings.particle_radius
    voxel = settings.voxel_size or _vdb().default_voxel_size(r)
    need = workers * voxel_grid_bytes(voxel, r, particles)
    have = available_bytes()
    if need > have:
        raise WeirError(f"{cache}: {workers} worker(s) at voxel size {voxel:g} m need at least "
                        f"{need / 1e9:.3g} GB for {particles:,} particles a frame, but only "
                        f"{have / 1e9:.3g} GB is available; use a larger --voxel-size or fewer "
                        "--workers")


def _export_locked(cache: Path, vdb: bool, mesh: bool, frames: str | None,
                   voxel_size: float | None, mesh_format: str | None, workers: int | None,
                   progress: bool, scheduler: str | None) -> ExportReport:
    """``export_cache`` while it holds the cache folder's lock."""
    record = manifest.read(cache)
    params = record.get("parameters") or {}
    sim, output = params.get("simulation", {}), params.get("output", {})
    if "particle_radius" not in sim:
        raise WeirError(f"{cache / manifest.NAME}: no [simulation] particle_radius")
    settings = ExportSettings(
        vdb=vdb, mesh=mesh, mesh_format=mesh_format or output.get("mesh_format", "ply"),
        particle_radius=sim["particle_radius"],
        voxel_size=output.get("voxel_size", 0.0) if voxel_size is None else voxel_size,
        fps=sim.get("fps", 24.0))
    if settings.mesh_format not in MESH_FORMATS:
        raise WeirError(f"mesh format {settings.mesh_format!r}: expected one of "
                        f"{', '.join(MESH_FORMATS)}")
    if settings.voxel_size < 0:
        raise WeirError(f"voxel size {settings.voxel_size:g}: must be >= 0")
    particles = int(record.get("particles") or 0)
    problem = voxel_size_problem(settings.voxel_size, settings.particle_radius, particles)
    if problem:  # once, here, not once per frame
        raise WeirError(f"{cache}: {problem}")
    chosen = parse_frames(frames, sorted(int(f) for f in record["frames"]))
    workers = min(workers or os.cpu_count() or 1, len(chosen))
    _check_grid_memory(cache, settings, particles, workers)
    missing = [f for f in chosen if not (cache / FRAME_NAME.format(f)).is_file()]
    if len(missing) == len(chosen):
        raise WeirError(f"{cache}: none of the chosen frames has its particle file "
                        f"({FRAME_NAME.format(chosen[0])} ...)")
    check_export()  # fail once, here, rather than once per frame
    start = time.perf_counter()
    done, failures = _run(cache, chosen, settings, workers, progress, start, scheduler)
    records = manifest.frame_records(record)
    for r in records:
        r["outputs"].update(done.get(r["frame"], {}))
    record["export"] = {"status": "failed" if failures else "complete",
                        "frames": sorted(done), "failures": [
                            {"frame": f, "message": m} for f, m in failures]}
    manifest.write_frames(cache, records)
    manifest.write(cache, record)
    report = ExportReport(tuple(sorted(done)), tuple(failures), time.perf_counter() - start)
    if failures:
        lines = "; ".join(f"frame {f}: {m}" for f, m in failures)
        raise WeirError(f"{len(failures)} of {len(chosen)} frames failed to export ({lines}); "
                        f"the other {len(done)} were written")
    return report


def _run(cache: Path, chosen: list[int], settings: ExportSettings, workers: int,
         progress: bool, start: float, scheduler: str | None = None
         ) -> tuple[dict[int, dict[str, str]], list[tuple[int, str]]]:
    done: dict[int, dict[str, str]] = {}
    failures: list[tuple[int, str]] = []

    def record(frame: int, result=None, error: BaseException | None = None) -> None:
        if error is None:
            done[frame] = result
        else:
            message = (str(error) if isinstance(error, WeirError)
                       else f"{type(error).__name__}: {error}")
            failures.append((frame, message))
        _progress(progress, len(done) + len(failures), len(chosen), frame, start)

    if scheduler is not None:
        _run_dask(scheduler, cache, chosen, settings, record)
        return done, sorted(failures)
    if workers == 1:
        for frame in chosen:
            try:
                record(frame, export_frame(cache, frame, settings))
            except Exception as e:  # reported with its frame; the others go on
                record(frame, error=e)
        return done, sorted(failures)
    context = multiprocessing.get_context(START_METHOD)
    with concurrent.futures.ProcessPoolExecutor(max_workers=min(workers, len(chosen)),
                                                mp_context=context, initializer=_die_with,
                                                initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(export_frame, cache, f, settings): f for f in chosen}
        for future in concurrent.futures.as_completed(futures):
            frame = futures[future]
            error = future.exception()
            record(frame, None if error else future.result(), error)
    return done, sorted(failures)


def _die_with(parent: int) -> None:
    """In an export worker: end when the process that started it ends, however
    (kill -9 of `weir export` left its workers writing VDB files 45 s later).
    Linux: the kernel sends SIGKILL when the parent dies (prctl
    PR_SET_PDEATHSIG); elsewhere a thread polls the parent's pid."""
    import ctypes
    import signal
    import threading

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # it died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _run_dask(scheduler: str, cache: Path, chosen: list[int], settings: ExportSettings,
              record) -> None:
    """One Dask task per frame on the cluster at ``scheduler``."""
    from distributed import as_completed

    with cluster.connect(scheduler) as client:
        futures = {client.submit(export_frame, cache.resolve(), f, settings, pure=False,
                                 key=f"export-{cache.name}-{f:04d}-{os.getpid()}"): f
                   for f in chosen}
        for future in as_completed(futures):
            frame = futures[future]
            error = future.exception() if future.status == "error" else None
            record(frame, None if error else future.result(), error)


def _progress(enabled: bool, i: int, n: int, frame: int, start: float) -> None:
    if not enabled:
        return
    elapsed = time.perf_counter() - start
    eta = elapsed / i * (n - i) if i else float("nan")
    s = int(round(eta)) if eta == eta else None
    clock = "?" if s is None else f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    print(f"export frame {i}/{n} (frame {frame}) | {elapsed:.1f} s | ETA {clock}",
          file=sys.stderr, flush=True)


__all__ = ["ExportSettings", "ExportReport", "export_arrays", "export_frame", "export_cache",
           "parse_frames", "vdb_name", "mesh_name"]
