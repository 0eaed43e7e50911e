"""Start, poll and cancel a domain's bake; the modal operator, the tests and
headless bakes all go through ``start`` and ``poll``."""
from __future__ import annotations

import bpy

from . import playback
from .job import BakeJob, JobState
from .preferences import WeirSetupError, preferences, weir_python
from .scene_export import ExportError, cache_dir, export_scene

#: Running bakes by domain object name.
JOBS: dict[str, BakeJob] = {}


class BakeError(Exception):
    """A bake that cannot start; the message says what to fix."""


def find_domain(context: bpy.types.Context) -> bpy.types.Object:
    """The active object if it is a domain, else the scene's only domain."""
    active = context.active_object
    if active is not None and active.weir.role == "DOMAIN":
        return active
    domains = [o for o in context.scene.objects if o.weir.role == "DOMAIN"]
    if len(domains) == 1:
        return domains[0]
    if not domains:
        raise BakeError("no Domain object: mark a box as Domain in the Weir Liquid panel "
                        "(Physics tab)")
    raise BakeError(f"{len(domains)} Domain objects: select the one to bake")


def command(python: str, scene_file: str, out: str, resume: bool) -> list[str]:
    """The ``weir bake`` command line the add-on runs."""
    return [python, "-m", "weir", "bake", scene_file, "--out", out, *(["--resume"] * resume)]


def start(context: bpy.types.Context, domain: bpy.types.Object, resume: bool = False) -> BakeJob:
    """Write the scene into the cache folder and start ``weir bake`` on it.

    Raises
    ------
    BakeError
        A bake of this domain is running, Weir's Python is not found, or the
        scene cannot be written (the message says which and what to do).
    """
    if domain.name in JOBS:
        raise BakeError(f"{domain.name!r} is already baking: wait or Cancel it")
    prefs = preferences(context)
    try:
        python = weir_python(prefs.python if prefs else "")
        scene_file = export_scene(context.scene, domain)
        out = cache_dir(domain)
    except (WeirSetupError, ExportError, OSError) as e:
        raise BakeError(str(e)) from e
    try:
        job = BakeJob(command(python, str(scene_file), str(out), resume), cwd=str(out))
    except OSError as e:
        raise BakeError(f"cannot run Weir's Python {python}: {e.strerror}") from e
    JOBS[domain.name] = job
    s = domain.weir
    s.bake_status, s.bake_progress, s.bake_frame, s.bake_eta = "running", 0.0, 0, ""
    s.bake_frames = s.frame_end - s.frame_start + 1
    s.bake_message = "resuming" if resume else "starting"
    return job


def poll(context: bpy.types.Context, domain: bpy.types.Object) -> JobState | None:
    """Copy the running bake's progress into the domain's settings.

    Returns the state (``state.finished`` once the bake has ended; then the
    current frame is reloaded), or None when the domain has no bake running.
    """
    job = JOBS.get(domain.name)
    if job is None:
        return None
    state = job.poll()
    s = domain.weir
    s.bake_frame, s.bake_progress, s.bake_eta = state.frame, state.progress, state.eta
    if state.frames:
        s.bake_frames = state.frames
    s.bake_status = state.status
    s.bake_message = (f"frame {state.frame}/{state.frames}, ETA {state.eta}"
                      if state.status == "running" and state.frames else state.message)
    if state.finished:
        del JOBS[domain.name]
        playback.load_frame(context.scene, domain)
    return state


def cancel(domain: bpy.types.Object) -> bool:
    """Ask the domain's bake to stop; False when none is running."""
    job = JOBS.get(domain.name)
    if job is None:
        return False
    job.cancel()
    return True


def kill_all() -> None:
    """End every bake subprocess (the add-on is being disabled)."""
    for job in JOBS.values():
        job.kill()
    JOBS.clear()
