"""The bake loop: a scene becomes PLY frames and a manifest.

There is one bake path for every front end: the command line calls ``bake``
(and so will the Blender add-on). Each frame runs ``steps_per_frame`` solver
steps; after every step the bake checks for a blow-up and for a stop request
(Ctrl-C or ``cancel``). A finished frame is written to ``frame_NNNN.ply`` and
``manifest.json`` is rewritten, both atomically, so the output folder is
consistent whenever the bake stops.
"""
from __future__ import annotations

import contextlib
import json
import math
import re
import shutil
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator, TextIO

from . import __version__
from .atomic import write_atomic
from .errors import SimulationError, WeirError
from .ply import particle_vertices, write_ply
from .scene import Scene

MANIFEST_NAME = "manifest.json"
FRAME_NAME = "frame_{:04d}.ply"
PHASES = ("sort", "neighbors", "forces", "solve", "integrate")
#: A particle may cross at most this fraction of the kernel support per step.
MAX_SUPPORT_FRACTION = 0.5
# Files of an earlier bake in the output folder, replaced by a new bake.
_OLD_OUTPUT = re.compile(r"frame_\d{4,}\.ply|\.frame_\d{4,}\.ply\.tmp|"
                         r"manifest\.json|\.manifest\.json\.tmp")


@dataclass(frozen=True)
class FrameStats:
    """Solver statistics of one frame.

    Attributes
    ----------
    frame : int
        1-based frame number.
    steps : int
        Solver steps in the frame.
    iterations_mean, iterations_max : float, int
        PCISPH corrections per step.
    density_error_avg : float
        Mean over the steps of the per-step average density error (fraction).
    density_error_max : float
        Largest per-step maximum density error (fraction).
    max_speed : float
        Largest particle speed in m/s.
    wall_time : float
        Seconds the frame took, writing excluded.
    times : dict
        Phase name -> seconds summed over the steps.
    kinetic_energy : float
        J, at the end of the frame.
    flying : int
        Isolated fluid particles (fewer than 5 neighbours) faster than
        0.5 m/s at the end of the frame.
    near_boundary_error : float
        Mean over the steps of the mean |rho - rho0| / rho0 of the fluid
        particles with boundary neighbours.
    leaks : int
        Fluid particles inside a solid obstacle at the end of the frame.
    """

    frame: int
    steps: int
    iterations_mean: float
    iterations_max: int
    density_error_avg: float
    density_error_max: float
    max_speed: float
    wall_time: float
    times: dict[str, float]
    kinetic_energy: float = 0.0
    flying: int = 0
    near_boundary_error: float = 0.0
    leaks: int = 0

    def to_json(self) -> dict[str, Any]:
        """A JSON-safe dict (non-finite numbers become None)."""
        return _finite(asdict(self))


@dataclass(frozen=True)
class BakeResult:
    """What ``bake`` returns when it did not fail.

    Attributes
    ----------
    out_dir : Path
    status : str
        "complete" or "interrupted".
    particles : int
    frames : tuple of int
        Frame numbers baked, in order (their PLY files exist unless
        ``[output] particles = false``).
    stats : tuple of FrameStats
    message : str
        One line for the user.
    """

    out_dir: Path
    status: str
    particles: int
    frames: tuple[int, ...]
    stats: tuple[FrameStats, ...]
    message: str


def bake(scene: Scene, out_dir: str | Path, frames: int | None = None,
         threads: int | None = None, progress: bool = True,
         cancel: threading.Event | None = None) -> BakeResult:
    """Bake ``scene`` into ``out_dir``: ``frame_0001.ply`` ... and ``manifest.json``.

    Nothing is written before the scene (with the overrides) has validated
    and fits in memory. Files of an earlier bake in ``out_dir`` are replaced.

    Parameters
    ----------
    scene : Scene
    out_dir : str or Path
        Created if missing.
    frames, threads : int, optional
        Override ``[simulation] frames`` and ``threads``.
    progress : bool
        Show a progress line on stderr.
    cancel : threading.Event, optional
        Set it (from another thread) to stop after the current step, like
        Ctrl-C does in the main thread.

    Returns
    -------
    BakeResult
        Status "complete", or "interrupted" after Ctrl-C or ``cancel``.

    Raises
    ------
    SceneError
        For invalid overrides or a scene larger than free memory.
    SimulationError
        When the simulation blows up; the manifest then says "failed" and
        the frames before stay.
    """
    overrides = {k: v for k, v in (("frames", frames), ("threads", threads)) if v is not None}
    if overrides:
        scene = scene.with_overrides({"simulation": overrides})
    core = _import_core()
    scene.check_memory()
    solver = _new_solver(core, scene)
    job = _Bake(scene, solver, _prepare_output(Path(out_dir)), core.WeirError,
                Progress(enabled=progress), cancel or threading.Event())
    with _sigint_sets(job.stop):
        return job.run()


def _import_core():
    try:
        from . import core
    except ImportError as e:
        raise WeirError(f"the compiled core is not available ({e}); build it with "
                        "`python build.py` or `pip install -e .`") from e
    return core


def _new_solver(core, scene: Scene):
    positions, velocities = scene.fluid_particles()
    boundary = _boundary(scene) if scene.obstacles else None
    try:
        return core.Solver(scene.solver_params(), positions, velocities, boundary=boundary)
    except core.WeirError as e:
        raise SimulationError(f"cannot create the solver: {e}") from e


def _boundary(scene: Scene):
    """Boundary particles of the scene's obstacles (cached per mesh and
    spacing), without those the fluid can never touch: farther than one
    support radius outside the container, or facing a container wall across
    a gap narrower than a particle (2r): a solid standing on the floor has
    its bottom there, and those particles, with normals into the floor, made
    the baseline's direct forcing push fluid into the floor and blow up on
    the CBD scene."""
    import numpy as np

    from .boundary import boundary_particles

    points, normals = boundary_particles(scene.obstacles, _scene_dir(scene),
                                         scene.boundary_spacing(None))
    r = scene.simulation.particle_radius
    lo, hi = np.asarray(scene.container.min), np.asarray(scene.container.max)
    keep = np.all((points >= lo - 4 * r) & (points <= hi + 4 * r), axis=1)
    against_min = (points - lo < 2 * r) & (normals < -0.5)
    against_max = (hi - points < 2 * r) & (normals > 0.5)
    keep &= ~np.any(against_min | against_max, axis=1)
    return points[keep], normals[keep]


def _scene_dir(scene: Scene) -> Path:
    return scene.path.resolve().parent if scene.path else Path.cwd()


def _inside_test(scene: Scene):
    """The leak metric's inside test, or None for a scene without obstacles."""
    if not scene.obstacles:
        return None
    from .boundary import Inside, load_mesh

    return Inside([load_mesh(o, _scene_dir(scene)) for o in scene.obstacles])


def _prepare_output(out: Path) -> Path:
    if out.exists() and not out.is_dir():
        raise WeirError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for old in out.iterdir():
            if _OLD_OUTPUT.fullmatch(old.name):
                old.unlink()
    except OSError as e:
        raise WeirError(f"cannot prepare the output folder {out}: {e.strerror}") from e
    return out


@contextlib.contextmanager
def _sigint_sets(stop: threading.Event) -> Iterator[None]:
    """While active, the first Ctrl-C sets ``stop``; a second one acts as before."""
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or previous == signal.SIG_IGN:
        yield
        return
    previous = signal.default_int_handler if previous is None else previous

    def handler(signum, frame):
        stop.set()
        signal.signal(signal.SIGINT, previous)

    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _Bake:
    """The state of one bake: the solver, the frames written, the statistics."""

    def __init__(self, scene: Scene, solver, out: Path, core_error: type,
                 progress: Progress, stop: threading.Event):
        self.scene, self.solver, self.out = scene, solver, out
        self.core_error, self.progress, self.stop = core_error, progress, stop
        p = solver.params
        self.limit = MAX_SUPPORT_FRACTION * p.support_radius / p.time_step
        self.frames: list[int] = []
        self.stats: list[FrameStats] = []
        self.steps = 0
        self.inside = _inside_test(scene)
        self.threads_used: int | None = None
        self.clock = time.perf_counter()
        self.started = _now()

    @property
    def total(self) -> int:
        return self.scene.simulation.frames

    def run(self) -> BakeResult:
        self.progress.line(f"weir: baking {self.solver.n:,} particles, {self.total} frames of "
                           f"{self.scene.steps_per_frame} steps -> {self.out}")
        self._write_manifest("running")
        try:
            for frame in range(1, self.total + 1):
                if not self._bake_frame(frame):
                    return self._finish("interrupted", frame)
        except WeirError as e:
            with contextlib.suppress(WeirError):
                self._write_manifest("failed", str(e))
            raise
        except KeyboardInterrupt:
            return self._finish("interrupted", len(self.frames) + 1)
        finally:
            self.progress.close()
        return self._finish("complete", self.total)

    def _bake_frame(self, frame: int) -> bool:
        """Step through one frame and write it; False if stopped before its end."""
        start = time.perf_counter()
        records = []
        for _ in range(self.scene.steps_per_frame):
            if self.stop.is_set():
                return False
            records.append(self._step(frame))
        leaks = int(self.inside.contains(self.solver.positions()).sum()) if self.inside else 0
        stats = _frame_stats(frame, records, time.perf_counter() - start, leaks)
        self._write_frame(frame)
        self.frames.append(frame)
        self.stats.append(stats)
        self._write_manifest("running")
        self.progress.frame(stats, self.total, self.steps,
                            self.total * self.scene.steps_per_frame,
                            time.perf_counter() - self.clock)
        return True

    def _step(self, frame: int):
        self.steps += 1
        try:
            st = self.solver.step()
        except self.core_error as e:
            raise SimulationError(f"the solver failed at frame {frame} (step {self.steps}): "
                                  f"{e}") from e
        self.threads_used = st.threads
        if not math.isfinite(st.max_speed) or st.max_speed > self.limit:
            raise SimulationError(self._blow_up_message(frame, st.max_speed))
        return st

    def _blow_up_message(self, frame: int, speed: float) -> str:
        p = self.solver.params
        return (f"simulation blew up at frame {frame} (step {self.steps}, "
                f"t = {self.steps * p.time_step:.4g} s): max speed {speed:.4g} m/s exceeds "
                f"{self.limit:.4g} m/s allowed by time_step {p.time_step:g} s (half the "
                f"support radius {p.support_radius:g} m per step); lower time_step, or check "
                "the initial velocities and viscosity")

    def _write_frame(self, frame: int) -> None:
        if not self.scene.output.particles:
            return
        s = self.solver
        path = self.out / FRAME_NAME.format(frame)
        time_s = frame * self.scene.frame_time
        comments = [f"weir {__version__}", f"frame {frame} time {time_s:g} s"]
        try:
            write_ply(path, particle_vertices(s.pos, s.vel, s.density, s.pressure, s.ids), comments)
        except OSError as e:
            raise WeirError(f"cannot write {path}: {e.strerror}") from e

    def _finish(self, status: str, frame: int) -> BakeResult:
        elapsed = _duration(time.perf_counter() - self.clock)
        if status == "complete":
            message = f"baked {len(self.frames)} frames to {self.out} in {elapsed}"
        else:
            message = (f"interrupted at frame {frame} after step {self.steps}; "
                       f"{len(self.frames)} complete frames are in {self.out}")
        self._write_manifest(status, message)
        return BakeResult(self.out, status, self.solver.n, tuple(self.frames),
                          tuple(self.stats), message)

    def _write_manifest(self, status: str, message: str | None = None) -> None:
        path = self.out / MANIFEST_NAME
        text = json.dumps(self._manifest(status, message), indent=2, allow_nan=False)
        try:
            write_atomic(path, (text + "\n").encode("utf-8"))
        except OSError as e:
            raise WeirError(f"cannot write {path}: {e.strerror}") from e

    def _manifest(self, status: str, message: str | None) -> dict[str, Any]:
        scene, p = self.scene, self.solver.params
        return {
            "weir_version": __version__,
            "status": status,
            "message": message,
            "started": self.started,
            "updated": _now(),
            "scene": {"path": str(scene.path.resolve()) if scene.path else None,
                      "text": scene.source},
            "parameters": _finite(scene.to_dict()),
            "derived": {"spacing": p.spacing, "support_radius": p.support_radius,
                        "particle_mass": p.particle_mass, "frame_time": scene.frame_time,
                        "max_speed_allowed": self.limit},
            "particles": self.solver.n,
            "boundary_particles": int(self.solver.boundary_mass.size),
            "steps_per_frame": scene.steps_per_frame,
            "threads_used": self.threads_used,
            "frames_requested": self.total,
            "frames": list(self.frames),
            "files": [FRAME_NAME.format(f) for f in self.frames] if scene.output.particles else [],
            "frame_stats": [s.to_json() for s in self.stats],
        }


def _frame_stats(frame: int, records: list, wall_time: float, leaks: int = 0) -> FrameStats:
    iterations = [r.iterations for r in records]
    last = records[-1]
    return FrameStats(
        frame=frame, steps=len(records),
        iterations_mean=sum(iterations) / len(records),
        iterations_max=max(iterations),
        density_error_avg=sum(r.avg_density_error for r in records) / len(records),
        density_error_max=max(r.max_density_error for r in records),
        max_speed=max(r.max_speed for r in records),
        wall_time=wall_time,
        times={ph: sum(r.times.get(ph, 0.0) for r in records) for ph in PHASES},
        kinetic_energy=last.kinetic_energy, flying=last.flying,
        near_boundary_error=sum(r.near_boundary_error for r in records) / len(records),
        leaks=leaks)


class Progress:
    """The progress line on stderr: redrawn in place on a terminal, else one line per frame.

    It shows the frame, solver steps per second, the mean PCISPH iterations
    per step, the density error (average and maximum, percent) and the ETA.

    Parameters
    ----------
    stream : text stream, optional
        Default ``sys.stderr``.
    enabled : bool
        False prints nothing.
    """

    def __init__(self, stream: TextIO | None = None, enabled: bool = True):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self._open = 0  # length of the line being redrawn, 0 if none

    def line(self, text: str) -> None:
        """Print a line that stays."""
        if self.enabled:
            self.close()
            self.stream.write(text + "\n")
            self.stream.flush()

    def frame(self, stats: FrameStats, frames: int, steps_done: int, steps_total: int,
              elapsed: float) -> None:
        """Report a finished frame."""
        if not self.enabled:
            return
        rate = steps_done / elapsed if elapsed > 0 else float("inf")
        eta = (steps_total - steps_done) / rate if rate > 0 else 0.0
        text = (f"frame {stats.frame}/{frames} | {rate:.1f} steps/s | "
                f"iter {stats.iterations_mean:.1f} | err {100 * stats.density_error_avg:.2f}% avg "
                f"{100 * stats.density_error_max:.2f}% max | ETA {_clock(eta)}")
        if self.tty:
            text = text[: shutil.get_terminal_size().columns - 1]
            self.stream.write("\r" + text.ljust(self._open))
            self._open = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End a line being redrawn."""
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = 0


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _duration(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds < 60 else _clock(seconds)


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value
