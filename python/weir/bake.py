"""The bake loop: a scene becomes PLY frames and a manifest.

There is one bake path for every front end: the command line calls ``bake``
(and so will the Blender add-on). Each frame runs ``steps_per_frame`` solver
steps; after every step the bake checks for a blow-up and for a stop request
(Ctrl-C or ``cancel``). A finished frame is written to ``frame_NNNN.ply``
(and ``vdb/``, ``mesh/`` through ``weir.export``), then its line is
appended to ``frames.jsonl``, then a resume snapshot is saved (``weir.state``,
every ``[output] state_every`` frames), then ``manifest.json`` is rewritten
(``weir.manifest``), each atomically, so the output folder is
consistent whenever the bake stops, and ``bake(..., resume=True)`` can go on
from the last snapshot with the same frames an uninterrupted bake writes.

The set-up is ``weir.assemble``, the output folder's clearing ``weir.folder``,
the statistics ``weir.stats``, what it prints ``weir.progress``.
"""
from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from . import __version__, assemble, deform, folder, manifest, motion, solids, state, timestep
from .atomic import write_atomic
from .clock import duration, now
from .errors import SimulationError, WeirError
from .export import BODIES_DIR, FRAME_NAME, ExportSettings, export_arrays, mesh_name, vdb_name
from .flow import Flow
from .lock import folder_lock
from .ply import particle_vertices, write_ply
from .progress import Progress, SetupProgress, counted
from .scene import Scene
from .stats import FrameStats, finite, frame_stats

#: A blow-up this early, after a first step compressed more than this, comes
#: from how the fluid was placed, not from the time step.
STARTING_STEPS = 5
STARTING_COMPRESSION = 0.1
#: The most of the spacing 2r that liquid may close on a wall, a solid or
#: other liquid in one step and still be stopped by the pressure solve (its
#: speed times time_step over 2r): a cube dropped flat on the floor landed
#: at every step tried up to 0.096 and blew up at some from 0.098 on (which
#: ones depends on where its bottom layer is when it meets the floor); on a
#: sampled box it blew up at 0.117 (bench/impact.py). The advice keeps to this.
IMPACT_SPACING = 0.08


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
    signal : int
        The signal that interrupted it (SIGINT, SIGTERM), 0 if none did.
    """

    out_dir: Path
    status: str
    particles: int
    frames: tuple[int, ...]
    stats: tuple[FrameStats, ...]
    message: str
    signal: int = 0


def bake(scene: Scene, out_dir: str | Path, frames: int | None = None,
         threads: int | None = None, progress: bool = True,
         cancel: threading.Event | None = None, resume: bool = False) -> BakeResult:
    """Bake ``scene`` into ``out_dir``: ``frame_0001.ply`` ... and ``manifest.json``.

    Nothing is written before the scene (with the overrides) has validated
    and fits in memory. Without ``resume``, what an earlier bake's manifest
    in ``out_dir`` says Weir wrote is replaced, and nothing else
    (``_prepare_output``).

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
    resume : bool
        Continue the interrupted bake in ``out_dir`` from its last resume
        snapshot; the scene (with the overrides) must simulate the same
        thing. ``[output]`` and ``threads`` may differ (a step's result does
        not depend on the thread count), and ``frames`` may grow. A complete
        bake is left as it is.

    Returns
    -------
    BakeResult
        Status "complete", or "interrupted" after Ctrl-C, SIGTERM or ``cancel``.

    Raises
    ------
    SceneError
        For invalid overrides or a scene larger than free memory.
    SimulationError
        When the simulation blows up; the manifest then says "failed" and
        the frames before stay.
    WeirError
        When a file cannot be written (the message names it; the manifest
        says "failed" if it can still be written, and the bake can be
        resumed), or ``resume`` finds nothing to resume or a different scene.
    """
    overrides = {k: v for k, v in (("frames", frames), ("threads", threads)) if v is not None}
    if overrides:
        scene = scene.with_overrides({"simulation": overrides})
    estimate = assemble.check(scene)
    out = Path(out_dir)
    shown = Progress(enabled=progress)
    setting_up = SetupProgress(shown)
    setting_up(f"weir: setting up {estimate}")
    if not resume:
        with setting_up:
            setup, snapshot, old = assemble.start(scene, setting_up), None, None
        folder.make_folder(out)
    # one process writes into a folder at a time (weir.lock); one that does not
    # exist has nothing to resume, which _resume_point says
    with folder_lock(out, "bake", missing_ok=True):
        if resume:
            snapshot, old = _resume_point(scene, out)
            if snapshot.frame >= scene.simulation.frames and old.get("status") == "complete":
                message = (f"the bake in {out} is already complete ({snapshot.frame} frames): "
                           "nothing to resume")
                return BakeResult(out, "complete", int(old.get("particles", 0)),
                                  tuple(old.get("frames", [])), (), message)
            with setting_up:
                setup = assemble.restore(scene, snapshot, setting_up)
        else:
            folder.prepare_output(out, scene)
        job = _Bake(scene, setup.solver, out, shown, cancel or threading.Event(),
                    setup.solids, estimate)
        if snapshot is not None:
            job.restore(snapshot, old)
        with _signals_stop(job.stop) as caught:
            result = job.run()
        return replace(result, signal=caught[0]) if caught else result


def _resume_point(scene: Scene, out: Path) -> tuple[state.Snapshot, dict[str, Any]]:
    """The snapshot and manifest to resume from, after checking that they
    belong to a bake of the same scene."""
    if not (out / manifest.NAME).is_file():
        raise WeirError(f"cannot resume: {out} holds no bake (no {manifest.NAME}); "
                        "bake without --resume to start one")
    record = manifest.read(out)
    snapshot, broken = state.newest(out)
    if snapshot is None and broken:
        path, why = broken[0]
        raise WeirError(f"cannot resume: the snapshot {path} is damaged ({why}) and no older "
                        "one is kept; bake again without --resume")
    if snapshot is None:
        raise WeirError(f"cannot resume: {out / state.STATE_DIR} holds no resume state "
                        "(the bake stopped before its first snapshot, or it was made "
                        "without one); bake again without --resume")
    if broken:
        warnings.warn(f"the snapshot {broken[0][0]} is damaged ({broken[0][1]}): resuming "
                      f"from the one of frame {snapshot.frame}")
    params, inputs = scene.to_dict(), state.input_digests(scene.input_files())
    if snapshot.scene_hash != state.scene_hash(params, inputs):
        changed = state.differences(record.get("parameters") or {}, params)
        if "inputs" in record:
            changed += [f"the content of {path}" for path in
                        state.changed_inputs(record["inputs"], inputs)]
        elif inputs:
            changed.append("it was baked by a Weir that did not record the content of the "
                           "mesh files it reads")
        what = ", ".join(changed) if changed else "its parameters"
        fix = "bake again without --resume, or restore the scene"
        baked = (record.get("parameters") or {}).get("simulation") or {}
        if "[simulation] adaptive" in changed and not baked.get("adaptive"):
            brought = {"cfl", "min_time_step", "max_time_step"} - set(baked)  # with adaptive
            changed = [c for c in changed if c.removeprefix("[simulation] ") not in brought]
            what = ", ".join(changed)
            fix = ("it took fixed steps; adaptive steps are the default now, so to go on with "
                   "fixed ones add adaptive = false to [simulation], or " + fix)
        raise WeirError(f"cannot resume the bake in {out}: the scene differs from the one "
                        f"it was baked with ({what}); {fix}")
    return snapshot, record


#: Signals that stop a bake after its current step, as Ctrl-C does: SIGTERM
#: is what timeout, Slurm and Kubernetes send first.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _signals_stop(stop: threading.Event) -> Iterator[list[int]]:
    """While active, the first SIGINT or SIGTERM sets ``stop`` and is
    appended to the yielded list. A second Ctrl-C acts as before (the user
    insists); further SIGTERMs change nothing, as one event may send several:
    a bake's PR_SET_PDEATHSIG (the add-on's) fires once per thread of the
    parent it is handed to as that parent's threads die. Signals ignored on
    entry stay ignored."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return
    previous = {}
    for sig in STOP_SIGNALS:
        old = signal.getsignal(sig)
        if old != signal.SIG_IGN:
            previous[sig] = signal.default_int_handler if old is None else old

    def handler(signum, frame):
        stop.set()
        caught.append(signum)
        if signum == signal.SIGINT:
            signal.signal(signum, previous[signum])

    for sig in previous:
        signal.signal(sig, handler)
    try:
        yield caught
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class _Bake:
    """The state of one bake: the solver, the frames written, the statistics."""

    def __init__(self, scene: Scene, solver, out: Path, progress: Progress,
                 stop: threading.Event, obstacles: solids.Solids | None = None,
                 estimate: assemble.Estimate | None = None):
        self.scene, self.solver, self.out = scene, solver, out
        self.estimate = estimate
        self.progress, self.stop = progress, stop
        p = solver.params
        self.sizes = timestep.Steps(scene, p)
        self.limit = self.sizes.limit(p.time_step)  # a fixed step's, for the manifest
        self.time = 0.0  # s, where the last step ended
        self.retries = 0  # steps taken again at half the size (adaptive)
        self.frames: list[int] = []
        self.stats: list[FrameStats] = []
        self.outputs: dict[str, dict[str, str]] = {}
        self.steps = 0
        self.first_compression = 0.0
        self.first_near = (0.0, 0.0)  # step 1: mean error next to obstacles, mean compression
        self.last_speed = 0.0  # the fastest particle after the step before
        self.first = 1
        self.resumed_steps = 0
        self.resumed: list[dict[str, Any]] = []
        self.inputs = state.input_digests(scene.input_files())
        self.hash = state.scene_hash(scene.to_dict(), self.inputs)
        o = scene.output
        self.export = ExportSettings(vdb=o.vdb, mesh=o.mesh, mesh_format=o.mesh_format,
                                     particle_radius=scene.simulation.particle_radius,
                                     voxel_size=o.voxel_size, fps=scene.simulation.fps)
        self.inside = obstacles.inside if obstacles is not None else None
        self.motions = obstacles.motions if obstacles is not None else []
        self.deforming = obstacles.deforming if obstacles is not None else []
        self.world = None  # Bullet's, for the rigid bodies (weir.rigid)
        self.forces: list[np.ndarray] = []  # the fluid's on them, every step
        #: With adaptive steps, Bullet's every step as (step, dt, end): a
        #: step taken again is listed again, and a resume replays them all.
        self.attempts: list[tuple[float, float, float]] = []
        if scene.rigid_bodies:
            from .rigid import World

            p = scene.simulation
            self.world = World(obstacles.rigid, obstacles.statics,
                               (scene.container.min, scene.container.max), p.gravity,
                               scene.step_time, p.particle_radius, obstacles.kinematic)
            self.obstacles = obstacles
        self.carved = obstacles.carved if obstacles is not None else 0
        self.flow = Flow(scene, solver.n)  # ids 0 .. n-1 at the start
        self.threads_used: int | None = None
        self.log = manifest.FrameLog(out)
        self.clock = time.perf_counter()
        self.started = now()

    @property
    def total(self) -> int:
        return self.scene.simulation.frames

    def restore(self, snapshot: state.Snapshot, record: dict[str, Any]) -> None:
        """Continue after ``snapshot``: its frames and steps, and the files
        and statistics ``record`` (``manifest.read``) lists for those frames.
        ``run`` drops the frame lines after the snapshot's frame, as those
        frames are baked again."""
        self.first = snapshot.frame + 1
        self.steps = snapshot.steps
        self.resumed_steps = snapshot.steps
        if self.sizes.adaptive:
            self.time, self.sizes.proposal, self.sizes.last = snapshot.clock
        else:
            self.time = snapshot.steps * self.scene.step_time
        self.flow.next_id = (snapshot.next_id if snapshot.next_id >= 0
                             else int(snapshot.ids.max(initial=-1)) + 1)
        if snapshot.held is not None:
            self.flow.held = snapshot.held
        if self.world is not None:  # Bullet again from its start, with the same forces
            if snapshot.body_forces is None or len(snapshot.body_forces) != snapshot.steps:
                raise WeirError(f"cannot resume: the state in {self.out} does not hold the "
                                "fluid's forces on the rigid bodies; bake again without --resume")
            self.forces = list(snapshot.body_forces)
            self._replay_bodies(snapshot)
        kept = [r for r in manifest.frame_records(record) if r["frame"] <= snapshot.frame]
        if [r["frame"] for r in kept] != list(range(1, snapshot.frame + 1)) or any(
                r["stats"] is None for r in kept):
            raise WeirError(f"cannot resume: {self.out / manifest.FRAMES_NAME} does not list "
                            f"frames 1 to {snapshot.frame} of the snapshot; bake again "
                            "without --resume")
        self.stats = [FrameStats(**r["stats"]) for r in kept]
        self.frames = [r["frame"] for r in kept]
        self.outputs = {str(r["frame"]): r["outputs"] or self._files_of(r["frame"])
                        for r in kept}
        self.threads_used = record.get("threads_used")
        self.started = record.get("started", self.started)
        self.resumed = list(record.get("resumed", [])) + [
            {"at": now(), "from_frame": snapshot.frame}]

    def _impulse(self, last: float, dt: float, forces: np.ndarray | None = None) -> np.ndarray:
        """The force Bullet applies over a step of ``dt``: the fluid's of the
        step before (``forces``, else the last kept), scaled so that the body
        gets the impulse the fluid took over that step of ``last`` s."""
        if forces is None:
            forces = self.forces[-1] if self.forces else np.zeros((len(self.world.ids), 6))
        return forces if last == dt else forces * (last / dt)

    def _replay_bodies(self, snapshot: state.Snapshot) -> None:
        """Bullet through the snapshot's steps again, each with the fluid's
        force of the step before, as the bake stepped it."""
        zero = np.zeros((len(self.world.ids), 6))
        if not self.sizes.adaptive:
            dt = self.scene.step_time
            for k in range(self.steps):
                self.world.step(self.forces[k - 1] if k else zero, (k + 1) * dt, dt)
            return
        tried = snapshot.body_steps
        if tried is None or (self.steps and (not len(tried) or int(tried[-1, 0]) != self.steps)):
            raise WeirError(f"cannot resume: the state in {self.out} does not hold the sizes "
                            "of the rigid bodies' steps; bake again without --resume")
        self.attempts = [tuple(float(v) for v in a) for a in tried]
        last = self.scene.step_time  # the size of the step before, as Steps.last
        for i, (step, dt, end) in enumerate(self.attempts):
            k = int(step)
            if i == 0 or self.attempts[i - 1][0] != step:
                self.world.mark()
            self.world.step(self._impulse(last, dt, self.forces[k - 2] if k > 1 else zero),
                            end, dt)
            if i + 1 < len(self.attempts) and self.attempts[i + 1][0] == step:
                self.world.rewind()
            else:
                last = dt

    def _records(self) -> Iterator[dict[str, Any]]:
        """The frame lines of the frames done."""
        for frame, stats in zip(self.frames, self.stats):
            yield {"frame": frame, "outputs": self.outputs.get(str(frame), {}),
                   "stats": stats.to_json()}

    def _files_of(self, frame: int) -> dict[str, str]:
        """The output files of ``frame`` that exist in the folder."""
        o = self.scene.output
        names = {"particles": FRAME_NAME.format(frame), "vdb": vdb_name(frame),
                 "mesh": mesh_name(frame, o.mesh_format)}
        return {kind: name for kind, name in names.items() if (self.out / name).is_file()}

    def _shortened(self) -> str:
        """Says so when the step is shorter than time_step (Scene.step_time)."""
        sim, step = self.scene.simulation, self.scene.step_time
        if step == sim.time_step:
            return ""
        return (f" of {step * 1e3:.4g} ms (time_step {sim.time_step:g} s does not divide a "
                f"frame at {sim.fps:g} fps)")

    def run(self) -> BakeResult:
        verb = f"resuming at frame {self.first}:" if self.first > 1 else "baking"
        carved = (f" ({self.carved:,} inside or against obstacles left out)"
                  if self.carved and self.first == 1 else "")
        if self.flow.emitters or self.flow.meshes:
            carved += (f" (the emitters add up to {self.estimate.emitted:,})"
                       if self.estimate and self.estimate.emitted else "")
        steps = (f"adaptive steps of {self.sizes.lo:.3g} to {self.sizes.hi:.3g} s"
                 if self.sizes.adaptive else
                 f"{counted(self.scene.steps_per_frame, 'step')}{self._shortened()}")
        self.progress.line(f"weir: {verb} {counted(self.solver.n, 'particle')}{carved}, "
                           f"{counted(self.total, 'frame')} of {steps} -> {self.out}")
        self._write_manifest("running")
        manifest.write_frames(self.out, self._records())  # none, or those a resume keeps
        try:
            if self.first == 1 and not self.resumed:
                self._save_state(0)  # so that a bake failing in frame 1 can resume too
            for frame in range(self.first, self.total + 1):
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
            self.log.close()
        return self._finish("complete", self.total)

    def _bake_frame(self, frame: int) -> bool:
        """Step through one frame and write it; False if stopped before its end."""
        start = time.perf_counter()
        records, sizes = [], []
        self.frame_impulse, self.frame_span = 0.0, 0.0  # on the rigid bodies, N s; s
        crossed = None
        if self.inside:
            crossed = np.zeros(0, dtype=np.int64)  # ids
            before = self._positions_by_id()
        emitted, removed, retries = self.flow.added, self.flow.removed, self.retries
        end = self.sizes.frame_end(frame)  # fixed steps end on it too, to the bit
        while self.time < end:
            if self.stop.is_set():
                return False
            t0 = self.time
            records.append(self._step(frame))
            sizes.append(self.time - t0)
            if crossed is not None:
                after = self._positions_by_id()
                both, a, b = np.intersect1d(before[0], after[0], assume_unique=True,
                                            return_indices=True)
                hit = self.inside.crossed(before[1][a], after[1][b], t0, self.time)
                crossed = np.union1d(crossed, both[hit])
                before = after
        leaks = (len(np.union1d(crossed, before[0][self.inside.contains(before[1],
                                                                          self.time)]))
                 if self.inside else 0)
        stats = replace(frame_stats(frame, records, time.perf_counter() - start, leaks),
                        particles=self.solver.n, emitted=self.flow.added - emitted,
                        removed=self.flow.removed - removed, time_step_min=min(sizes),
                        time_step_mean=sum(sizes) / len(sizes), time_step_max=max(sizes),
                        retries=self.retries - retries)
        written = time.perf_counter()
        self.outputs[str(frame)] = self._write_frame(frame)
        exported = time.perf_counter() - written
        self.frames.append(frame)
        self.stats.append(replace(stats, write_time=exported))
        # the frame's line before its snapshot: a snapshot's frames are all listed
        self.log.append({"frame": frame, "outputs": self.outputs[str(frame)],
                         "stats": self.stats[-1].to_json()})
        if frame % self.scene.output.state_every == 0 or frame == self.total:
            self._save_state(frame)
        self._write_manifest("running")
        # the ETA by the simulated time left (the same as by steps with fixed ones)
        span = self.sizes.frame_end(self.total) - self.sizes.frame_end(self.first - 1)
        self.progress.frame(stats, self.total, self.steps - self.resumed_steps,
                            time.perf_counter() - self.clock,
                            (self.time - self.sizes.frame_end(self.first - 1)) / span,
                            exported, count=self.flow.any, adaptive=self.sizes.adaptive)
        return True

    def _save_state(self, frame: int) -> None:
        s = self.solver
        forces = np.array(self.forces) if self.world is not None else None
        state.save(self.out, state.Snapshot(
            frame=frame, steps=self.steps, pos=s.pos, vel=s.vel, density=s.density,
            pressure=s.pressure, ids=s.ids, scene_hash=self.hash,
            threads=self.scene.simulation.threads, body_forces=forces,
            body_steps=(np.array(self.attempts, dtype=np.float64).reshape(-1, 3)
                        if self.world is not None and self.sizes.adaptive else None),
            next_id=self.flow.next_id, held=self.flow.held if self.flow.held.size else None,
            clock=((self.time, self.sizes.proposal, self.sizes.last) if self.sizes.adaptive
                   else None)))

    def _positions_by_id(self) -> tuple[np.ndarray, np.ndarray]:
        """The ids (n,), increasing, and the positions (n, 3) in their order."""
        s = self.solver
        if not self.flow.any:  # ids 0 .. n-1
            out = np.empty((s.n, 3))
            out[s.ids] = s.positions()
            return np.arange(s.n), out
        order = np.argsort(s.ids)
        return s.ids[order].astype(np.int64), s.positions()[order]

    def _step(self, frame: int):
        """One step, taken again at half the size while it fails (adaptive
        steps, ``weir.timestep``)."""
        self.steps += 1
        start = self.time
        dt, end = self.sizes.size(self.steps, start, frame)
        retried = False
        try:
            # what falls due since the last step's start: the same whatever this one's size
            self.flow.before(self.solver, start, self.sizes.last)
            bodies = self.sizes.adaptive and self.world is not None
            if self.sizes.adaptive:
                self.solver.save()
            if bodies:
                self.world.mark()
            while True:
                if self.sizes.adaptive:
                    self.solver.set_time_step(dt)
                if self.motions or self.world is not None:
                    self._move_bodies(start, end, dt)
                if bodies:
                    self.attempts.append((self.steps, dt, end))
                st = self.solver.step()
                if self.steps == 1:
                    self.first_compression = st.max_density_error
                    self.first_near = (st.near_boundary_error, st.avg_density_error)
                if not self.sizes.adaptive or not self.sizes.failed(st, dt):
                    break
                half = self.sizes.retry(dt)
                if half is None:
                    raise SimulationError(self._blow_up_message(frame, st, dt, end))
                dt, end = half, start + half
                self.solver.restore()
                if bodies:
                    self.world.rewind()
                self.retries += 1
                retried = True
            self.flow.hold(self.solver, end)
            self.flow.after(self.solver)
            if self.world is not None:
                self.forces.append(self.solver.body_forces()[len(self.motions):])
                self.frame_impulse = self.frame_impulse + self.forces[-1] * dt
                self.frame_span += dt
        except SimulationError:
            raise
        except WeirError as e:
            raise SimulationError(f"the solver failed at frame {frame} (step {self.steps}): "
                                  f"{e}") from e
        self.threads_used = st.threads
        if not math.isfinite(st.max_speed) or st.max_speed > self.sizes.limit(dt):
            raise SimulationError(self._blow_up_message(frame, st, dt, end))
        self.time = end
        self.sizes.done(st, dt, retried)
        self.last_speed = st.max_speed
        return st

    def _move_bodies(self, start: float, end: float, dt: float) -> None:
        """The moving solids where this step of ``dt`` ends and where it
        starts (s): the animated obstacles from their keyframes
        (weir.motion), then the rigid bodies, which Bullet moves by the
        fluid's force of the step before (weir.rigid)."""
        pose, prev = motion.poses(self.motions, end), motion.poses(self.motions, start)
        deform.shape_solver(self.solver, self.deforming, end, dt)
        if self.world is not None:
            before = self.world.pose
            self.world.step(self._impulse(self.sizes.last, dt), end, dt)
            after = self.world.pose
            self.obstacles.record_rigid(start, end, before, after)
            pose, prev = np.concatenate([pose, after]), np.concatenate([prev, before])
        self.solver.move_bodies(pose, prev)

    def _blow_up_message(self, frame: int, st, dt: float, end: float) -> str:
        """The blow-up of a step of ``dt`` s ending at ``end`` and the advice
        that fits its cause: fluid that starts compressed is pushed apart
        within a step, the faster the shorter the step, so a lower time step
        makes that worse."""
        p, speed = self.solver.params, st.max_speed
        floor = (f"; halving it would pass min_time_step = {self.sizes.lo:.3g} s"
                 if self.sizes.adaptive else "")
        if math.isfinite(speed) and speed <= self.sizes.limit(dt):  # adaptive: did not converge
            return (f"the pressure solve did not converge at frame {frame} (step {self.steps} "
                    f"of {dt:.3g} s, t = {end:.4g} s{floor}): {100 * st.avg_density_error:.3g} % "
                    f"mean and {100 * st.p99_density_error:.3g} % 99th-percentile compression "
                    f"after max_iterations = {p.max_iterations}, above density_error = "
                    f"{p.density_error:g} or density_error_p99 = {p.density_error_p99:g}; raise "
                    "those thresholds or max_iterations, or lower min_time_step")
        what = (f"simulation blew up at frame {frame} (step {self.steps}, "
                f"t = {end:.4g} s{floor}): max speed {speed:.4g} m/s exceeds "
                f"{self.sizes.limit(dt):.4g} m/s allowed by steps of {dt:.4g} s (half the "
                f"support radius {p.support_radius:g} m per step)")
        near, avg = self.first_near
        if (self.steps <= STARTING_STEPS and near > STARTING_COMPRESSION
                and near > 5.0 * avg):
            even = all(o.sampling == "even" for o in self.scene.solids)
            if p.method == "ihmsen":
                fix = ('method = "nie" (the baseline cannot relieve fluid shut in against its '
                       'solids, one layer under a slab: its boundary force acts outside the '
                       'pressure loop)' if even else 'sampling = "even" or method = "nie" (the '
                       'baseline\'s masses follow an irregular sampling)')
            else:
                fix = ("a larger obstacle spacing" if even
                       else 'sampling = "even" or a larger obstacle spacing')
            return (f"{what}; the fluid next to the obstacles starts compressed "
                    f"({100 * near:.3g} % on average in the first step): their boundary "
                    f"particles stand for too much fluid there; use {fix}")
        if self.steps <= STARTING_STEPS and self.first_compression > STARTING_COMPRESSION:
            return (f"{what}; the fluid starts compressed ({100 * self.first_compression:.3g} % "
                    "in the first step): particles were placed closer than 2 particle_radius "
                    "to each other (a lower time_step makes this worse); space them 2 "
                    "particle_radius apart, or set them in from the walls")
        if self.sizes.adaptive:
            return f"{what}; lower min_time_step, or check the initial velocities"
        moved = self.last_speed * dt / p.spacing
        if moved > IMPACT_SPACING:
            return (f"{what}; the liquid was moving at up to {self.last_speed:.3g} m/s, "
                    f"{moved:.2g} of the spacing 2 particle_radius per step, more than the "
                    f"pressure solve stops against a wall or other liquid in one step "
                    f"({IMPACT_SPACING:g}): set adaptive = true in [simulation] (a step "
                    "that fails is taken again at half the size), or lower time_step to "
                    f"{_round_down(IMPACT_SPACING * p.spacing / self.last_speed)} s or less")
        return f"{what}; lower time_step, or check the initial velocities"

    def _write_frame(self, frame: int) -> dict[str, str]:
        """Write the frame's particles, VDB and mesh; return what was written."""
        s = self.solver
        written: dict[str, str] = {}
        if self.scene.output.particles:
            name = FRAME_NAME.format(frame)
            path = self.out / name
            time_s = frame * self.scene.frame_time
            comments = [f"weir {__version__}", f"frame {frame} time {time_s:g} s"]
            try:
                write_ply(path, particle_vertices(s.pos, s.vel, s.density, s.pressure, s.ids),
                          comments)
            except OSError as e:
                raise WeirError(f"cannot write {path}: {e.strerror or e}") from e
            written["particles"] = name
        if self.export.any:
            written.update(export_arrays(self.out, frame, s.positions(), s.velocities(),
                                         s.density, s.ids, self.export))
        if self.world is not None:
            name = f"{BODIES_DIR}/{FRAME_NAME.format(frame).replace('.ply', '.json')}"
            bodies = self.world.state([b.name for b in self.scene.rigid_bodies],
                                      self.frame_impulse / self.frame_span,
                                      self.forces[-1] * self.sizes.last)
            try:
                (self.out / BODIES_DIR).mkdir(exist_ok=True)
                write_atomic(self.out / name, json.dumps({"bodies": bodies}, indent=1).encode())
            except OSError as e:
                raise WeirError(f"cannot write {self.out / name}: {e.strerror or e}") from e
            written["bodies"] = name
        return written

    def _finish(self, status: str, frame: int) -> BakeResult:
        elapsed = duration(time.perf_counter() - self.clock)
        if status == "complete" and self.first > 1:
            message = (f"resumed and baked frames {self.first} to {self.total} to {self.out} "
                       f"in {elapsed}; the bake is complete")
        elif status == "complete":
            message = f"baked {len(self.frames)} frames to {self.out} in {elapsed}"
        else:
            message = (f"interrupted at frame {frame} after step {self.steps}; "
                       f"{len(self.frames)} complete frames are in {self.out}")
        self._write_manifest(status, message)
        return BakeResult(self.out, status, self.solver.n, tuple(self.frames),
                          tuple(self.stats), message)

    def _write_manifest(self, status: str, message: str | None = None) -> None:
        manifest.write(self.out, self._manifest(status, message))

    def _manifest(self, status: str, message: str | None) -> dict[str, Any]:
        scene, p = self.scene, self.solver.params
        return {
            "weir_version": __version__,
            "status": status,
            "message": message,
            "started": self.started,
            "updated": now(),
            "scene": {"path": str(scene.path.resolve()) if scene.path else None,
                      "text": scene.source},
            "parameters": finite(scene.to_dict()),
            "derived": {"spacing": p.spacing, "support_radius": p.support_radius,
                        "particle_mass": p.particle_mass, "frame_time": scene.frame_time,
                        "step_time": scene.step_time,
                        # adaptive: each step's own, 0.5 h / dt (in "adaptive")
                        "max_speed_allowed": None if self.sizes.adaptive else self.limit},
            **({} if not self.sizes.adaptive else {
                "adaptive": {"cfl": scene.simulation.cfl, "min_time_step": self.sizes.lo,
                             "max_time_step": self.sizes.hi,
                             "max_speed_allowed": [self.sizes.limit(self.sizes.hi),
                                                   self.sizes.limit(self.sizes.lo)],
                             "viscous_time_step": (None if math.isinf(self.sizes.viscous)
                                                   else self.sizes.viscous),
                             "steps": self.steps,
                             "retried": sum(st.retries for st in self.stats)}}),
            "particles": self.solver.n,
            "particles_carved": self.carved,
            **({} if not self.flow.any else {
                "particles_emitted": sum(st.emitted for st in self.stats),
                "particles_removed": sum(st.removed for st in self.stats)}),
            "estimate": (None if self.estimate is None else
                         {"particles": self.estimate.particles,
                          "memory_bytes": self.estimate.memory}),
            "boundary_particles": int(self.solver.boundary_mass.size),
            "steps_per_frame": None if self.sizes.adaptive else scene.steps_per_frame,
            "threads_used": self.threads_used,
            "frames_requested": self.total,
            "frames_done": len(self.frames),
            "scene_hash": self.hash,
            "inputs": self.inputs,
            "threads": scene.simulation.threads,
            "state_every": scene.output.state_every,
            "resumed": self.resumed,
            **({} if self.world is None else {"rigid_bodies": self.world.summary(
                [b.name for b in scene.rigid_bodies])}),
        }




def _round_down(value: float) -> str:
    """``value`` rounded down to two significant digits, as text."""
    digits = 1 - math.floor(math.log10(value))
    return f"{math.floor(value * 10 ** digits) / 10 ** digits:.{max(digits, 0)}f}"
