"""Resume snapshots: the solver's state after a frame, saved atomically.

A snapshot ``state/state_NNNN.npz`` holds what the next step reads: the
particle arrays in their current order (the C core's stable z-order sort
depends on it, and the next step's non-pressure forces read the previous
step's pressure), the frame number, the step count and the hash of the
scene (the frames' statistics are in ``frames.jsonl``, ``weir.manifest``). It is written into memory first, then with
``weir.atomic.write_atomic``; the previous snapshot is deleted only once the
new one is in place, so a crash at any moment leaves a complete one.
"""
from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import write_atomic
from .errors import WeirError

STATE_DIR = "state"
STATE_NAME = "state_{:04d}.npz"
_STATE_FILE = re.compile(r"state_(\d{4,})\.npz")
_ARRAYS = ("pos", "vel", "density", "pressure", "ids")
_OPTIONAL = ("body_forces", "held", "body_steps")
#: Scene keys that may differ between an interrupted bake and its resume:
#: what is written, not what is simulated; frames may grow; threads are
#: checked apart so that the message can say so; the [resolution.NAME]
#: tables (the one applied is in [simulation] already).
_FREE_KEYS = {"output": None, "resolution": None, "simulation": ("frames", "threads")}
# Tables added to the scene format later: left out when empty, so that bakes
# made before them still resume.
_LATER_TABLES = ("fluid_mesh", "rigid_body", "emitter", "sink")


@dataclass(frozen=True)
class Snapshot:
    """A saved solver state.

    Attributes
    ----------
    frame : int
        The last frame simulated before the snapshot (1-based; 0 for the
        initial state, saved when a bake starts).
    steps : int
        Solver steps done so far.
    pos, vel : (3, n) float32 arrays
        m and m/s, in the solver's order.
    density, pressure : (n,) float32 arrays
        kg/m^3 and Pa.
    ids : (n,) int32 array
    scene_hash : str
    threads : int
        ``[simulation] threads`` of the bake.
    body_forces : (steps, nrigid, 6) float64 array, optional
        The fluid's force and moment on each rigid body in every step so far
        (``weir.rigid``: a resume replays them through Bullet).
    body_steps : (attempts, 3) float64 array, optional
        With adaptive steps and rigid bodies: Bullet's every step so far as
        (step number, size in s, end time in s), a step taken again at half
        the size listed once per try (``weir.bake``).
    next_id : int
        The id the next emitted particle gets (``weir.flow``); -1: one past
        the largest id (a bake without emitters).
    held : (m, 9) float64 array, optional
        The particles the emitters hold (``weir.flow.Flow.held``), float64.
    clock : (time, proposal, last) floats, optional
        With adaptive steps (``weir.timestep``): the time reached in s, the
        next step's proposed size and the last step's size.
    """

    frame: int
    steps: int
    pos: np.ndarray
    vel: np.ndarray
    density: np.ndarray
    pressure: np.ndarray
    ids: np.ndarray
    scene_hash: str
    threads: int
    body_forces: np.ndarray | None = None
    next_id: int = -1
    held: np.ndarray | None = None
    clock: tuple[float, float, float] | None = None
    body_steps: np.ndarray | None = None


def simulated_parameters(parameters: dict[str, Any]) -> dict[str, Any]:
    """``Scene.to_dict()`` without the keys that a resume may change, and
    without ``adaptive = false``, so that fixed-step bakes made before
    adaptive steps hash as they did."""
    out = {}
    for table, value in parameters.items():
        free = _FREE_KEYS.get(table, ())
        if free is None or (table in _LATER_TABLES and not value):
            continue
        out[table] = ({k: v for k, v in value.items() if k not in free}
                      if isinstance(value, dict) else value)
    if out.get("simulation", {}).get("adaptive") is False:
        del out["simulation"]["adaptive"]
    return out


def scene_hash(parameters: dict[str, Any], inputs: dict[str, str] | None = None) -> str:
    """SHA-256 of the simulated parameters (``Scene.to_dict()``) and of the
    contents of the files the scene reads (``input_digests``), as hex. A
    scene that reads no file hashes as it did before files counted."""
    simulated: Any = simulated_parameters(parameters)
    if inputs:
        simulated = {"parameters": simulated, "inputs": inputs}
    text = json.dumps(simulated, sort_keys=True, default=list)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def input_digests(paths: list[str]) -> dict[str, str]:
    """SHA-256 of each file's content, by path: a mesh moved or rescaled in
    its file is another scene (resuming with it would go on with another
    solid from the snapshot on)."""
    digests = {}
    for path in paths:
        h = hashlib.sha256()
        try:
            with open(path, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
        except OSError as e:
            raise WeirError(f"cannot read {path}: {e.strerror}") from e
        digests[path] = h.hexdigest()
    return digests


def changed_inputs(old: dict[str, str], new: dict[str, str]) -> list[str]:
    """The files whose content (or presence) differs between two digests."""
    return sorted(p for p in set(old) | set(new) if old.get(p) != new.get(p))


def differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """``[table] key`` names whose simulated values differ between two ``to_dict()``s."""
    a, b = simulated_parameters(old), simulated_parameters(new)
    # JSON round trip: tuples and lists compare equal.
    a, b = json.loads(json.dumps(a, default=list)), json.loads(json.dumps(b, default=list))
    names = []
    for table in sorted(set(a) | set(b)):
        x, y = a.get(table), b.get(table)
        if isinstance(x, dict) and isinstance(y, dict):
            names += [f"[{table}] {k}" for k in sorted(set(x) | set(y)) if x.get(k) != y.get(k)]
        elif x != y:
            names.append(f"[{table}]")
    return names


def save(out: Path, snapshot: Snapshot) -> Path:
    """Write ``snapshot`` to ``out/state/state_NNNN.npz`` atomically, then
    delete the older snapshots. Returns the path.

    Raises
    ------
    WeirError
        Naming the file, if it cannot be written.
    """
    folder = out / STATE_DIR
    path = folder / STATE_NAME.format(snapshot.frame)
    buffer = io.BytesIO()
    meta = {"frame": snapshot.frame, "steps": snapshot.steps,
            "scene_hash": snapshot.scene_hash, "threads": snapshot.threads,
            "next_id": snapshot.next_id,
            **({} if snapshot.clock is None else {"clock": list(snapshot.clock)})}
    text = json.dumps(meta, allow_nan=False).encode("utf-8")
    extra = {name: getattr(snapshot, name) for name in _OPTIONAL
             if getattr(snapshot, name) is not None}
    np.savez(buffer, meta=np.frombuffer(text, np.uint8),
             **{name: getattr(snapshot, name) for name in _ARRAYS}, **extra)
    try:
        folder.mkdir(exist_ok=True)
        write_atomic(path, buffer.getvalue())
    except OSError as e:
        raise WeirError(f"cannot write {path}: {e.strerror or e}") from e
    for frame, old in _snapshots(folder):
        if frame != snapshot.frame:
            old.unlink(missing_ok=True)
    return path


def latest(out: Path) -> Snapshot | None:
    """The newest readable snapshot in ``out/state``, or None if there is none."""
    return newest(out)[0]


def newest(out: Path) -> tuple[Snapshot | None, list[tuple[Path, str]]]:
    """The newest readable snapshot in ``out/state`` (None if there is none),
    and the newer ones that cannot be read (cut short by a full disk,
    overwritten), newest first, with why."""
    damaged = []
    for _, path in reversed(_snapshots(out / STATE_DIR)):
        try:
            return load(path), damaged
        except WeirError as e:
            damaged.append((path, str(e.__cause__ or e)))
    return None, damaged


def load(path: Path) -> Snapshot:
    """Read a snapshot written by ``save``.

    Raises
    ------
    WeirError
        If the file is missing or damaged.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(data["meta"].tobytes().decode("utf-8"))
            arrays = {name: np.ascontiguousarray(data[name]) for name in _ARRAYS}
            for name in _OPTIONAL:
                if name in data.files:
                    arrays[name] = np.ascontiguousarray(data[name])
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
        raise WeirError(f"cannot read the resume state {path}: {e}") from e
    return Snapshot(frame=meta["frame"], steps=meta["steps"],
                    scene_hash=meta["scene_hash"], threads=meta["threads"],
                    next_id=meta.get("next_id", -1),
                    clock=tuple(meta["clock"]) if "clock" in meta else None, **arrays)


def _snapshots(folder: Path) -> list[tuple[int, Path]]:
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir()
             if (m := _STATE_FILE.fullmatch(p.name))]
    return sorted(found)
