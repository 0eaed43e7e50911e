"""Scene files: TOML in SI units, Z up; loading and validation.

The loader is table-driven: every scene table is a frozen dataclass of
``weir.tables`` whose fields are the rows of the schema (``weir.schema``),
and ``TABLES`` lists the tables; the checks across keys are ``weir.checks``.

``[resolution.NAME]`` tables are not a ``TABLES`` entry: each is a named set
of ``[simulation]`` keys, validated like them and applied by
``load_scene(path, resolution=NAME)`` before any overrides.

Importing this module does not load the compiled core. What a bake makes
of a scene (its particles, solids and solver) is ``weir.assemble``.
Built-in shape names come from ``weir.shapes``, which imports numpy only.
"""
from __future__ import annotations

import dataclasses
import difflib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import schema
from .checks import SCENE_CHECKS, STEP_SLACK
from .schema import SceneError
from .schema import fail as _fail
from .schema import label as _label
from .schema import show as _show
from .tables import (REPLACED_KEYS, TABLES, Container, Emitter, EmitterKey, Fluid, FluidBox,
                     FluidMesh, Keyframe, Obstacle, Output, RigidBody, Simulation, Sink, Table,
                     fill_lattice, lattice_shape)
from .shapes import SHAPES

#: The top-level key of the ``[resolution.NAME]`` tables.
RESOLUTION = "resolution"


@dataclass(frozen=True)
class Scene:
    """A validated scene, SI units, Z up.

    Attributes
    ----------
    simulation, fluid, container, output
        The single tables.
    fluid_boxes : tuple of FluidBox
        They do not overlap and lie inside the container.
    obstacles : tuple of Obstacle
    rigid_bodies : tuple of RigidBody
        Solids moved by the liquid (``weir.rigid``), after the obstacles in
        ``solids``.
    fluid_meshes : tuple of FluidMesh
        Inside the container, overlapping neither each other nor a box; the
        boxes and meshes hold at least one particle.
    emitters, sinks : tuple of Emitter, tuple of Sink
        Where liquid enters and leaves during the bake (``weir.flow``).
    path : Path or None
        The scene file as given (None for a scene built from a dict).
    source : str
        The scene file's text.
    resolutions : dict
        Resolution name -> its ``[simulation]`` keys as written (validated).
    resolution : str or None
        The resolution that ``load_scene`` applied, None for the file's own values.
    """

    simulation: Simulation
    fluid: Fluid
    container: Container
    fluid_boxes: tuple[FluidBox, ...]
    obstacles: tuple[Obstacle, ...]
    output: Output
    fluid_meshes: tuple[FluidMesh, ...] = ()
    rigid_bodies: tuple[RigidBody, ...] = ()
    emitters: tuple[Emitter, ...] = ()
    sinks: tuple[Sink, ...] = ()
    path: Path | None = None
    source: str = ""
    resolutions: dict[str, dict[str, Any]] = field(default_factory=dict, hash=False)
    resolution: str | None = None

    @property
    def solids(self) -> tuple[Obstacle, ...]:
        """Every solid: the obstacles, then the rigid bodies."""
        return tuple(self.obstacles) + tuple(self.rigid_bodies)

    @property
    def spacing(self) -> float:
        """Rest spacing d = 2r in m."""
        return 2.0 * self.simulation.particle_radius

    @property
    def steps_per_frame(self) -> int:
        """The fewest steps of at most ``time_step`` that fill a frame (1 / fps)."""
        ratio = 1.0 / (self.simulation.fps * self.simulation.time_step)
        return max(1, math.ceil(ratio * (1.0 - STEP_SLACK)))

    @property
    def step_time(self) -> float:
        """The step the solver takes: ``time_step`` where it divides a frame,
        else the frame over ``steps_per_frame`` (a little shorter), so that
        every frame lands on its time k / fps and an animation never drifts."""
        dt, frame = self.simulation.time_step, 1.0 / self.simulation.fps
        n = self.steps_per_frame
        return dt if abs(n * dt - frame) <= STEP_SLACK * frame else frame / n

    @property
    def min_step(self) -> float:
        """With adaptive steps, the shortest step in s (``min_time_step``)."""
        sim = self.simulation
        return sim.min_time_step if sim.min_time_step is not None else _step_bounds(sim)[0]

    @property
    def max_step(self) -> float:
        """With adaptive steps, the longest step in s (``max_time_step``)."""
        sim = self.simulation
        return sim.max_time_step if sim.max_time_step is not None else _step_bounds(sim)[1]

    @property
    def frame_time(self) -> float:
        """Simulated seconds per frame: steps_per_frame * step_time = 1 / fps."""
        return self.steps_per_frame * self.step_time

    def box_counts(self) -> list[tuple[int, int, int]]:
        """Lattice size (nx, ny, nz) of each fluid box."""
        return [lattice_shape(b, self.spacing, self.container) for b in self.fluid_boxes]

    def input_files(self) -> list[str]:
        """The files the scene reads (fluid and obstacle meshes), resolved."""
        from .deform import sequence_files

        return sorted({str(m.mesh) for m in self.fluid_meshes}
                      | {str(o.mesh) for o in self.solids if o.mesh}
                      | {str(f.mesh) for f in (*self.emitters, *self.sinks) if f.mesh}
                      | {str(f) for o in self.solids if o.mesh_sequence
                         for f in sequence_files(o.mesh_sequence)})

    def mesh_fills(self) -> list[np.ndarray]:
        """Lattice indices (n_i, 3) of each fluid mesh's particles (``weir.fill``),
        on the lattice ``container.min + r + i * d``; cached per mesh file."""
        return [fill_lattice(self, m, i)[0] for i, m in enumerate(self.fluid_meshes, 1)]

    @property
    def particle_count(self) -> int:
        """Number of fluid particles; the boxes are counted without creating them."""
        return (sum(math.prod(s) for s in self.box_counts())
                + sum(len(f) for f in self.mesh_fills()))

    def boundary_spacing(self, obstacle: Obstacle | None = None) -> float:
        """Spacing of an obstacle's boundary particles in m: its ``spacing``,
        or the default 0.75 d = 1.5 r (also what ``obstacle=None`` gives).

        Denser than the fluid, so that no fluid particle finds a gap between
        samples; the masses of Nie et al. eqs. (5)-(6), scaled as
        ``docs/method.md`` says, follow whatever spacing is chosen.
        """
        return (obstacle.spacing if obstacle is not None else 0.0) or 0.75 * self.spacing

    def to_dict(self) -> dict[str, Any]:
        """All values after defaults, keyed like the TOML file.

        Keys whose value is None (an obstacle's unused ``mesh`` or ``shape``)
        are left out, as TOML has no null; the resolution tables are included.
        """
        out: dict[str, Any] = {}
        for name, table in TABLES.items():
            value = getattr(self, table.attr)
            if table.array:
                out[name] = [_asdict(v) for v in value]
            else:
                out[name] = _asdict(value)
        if self.resolutions:
            out[RESOLUTION] = {name: dict(keys) for name, keys in self.resolutions.items()}
        return out

    def with_overrides(self, overrides: dict[str, dict[str, Any]]) -> Scene:
        """A copy with some keys replaced, validated like the file.

        Parameters
        ----------
        overrides : dict
            Table name -> {key: value}, e.g. ``{"simulation": {"frames": 10}}``.
        """
        scene = parse_scene(_merge(self.to_dict(), overrides), self.path, self.source)
        return dataclasses.replace(scene, resolution=self.resolution)


def _asdict(table: Any) -> dict[str, Any]:
    out = {k: v for k, v in dataclasses.asdict(table).items() if v is not None}
    if isinstance(table, Simulation) and not table.adaptive:
        for key in _ADAPTIVE[1:]:  # what fixed steps do not use
            out.pop(key, None)
    elif isinstance(table, Simulation):  # a bound given as its default is the default
        for key, default in zip(("min_time_step", "max_time_step"), _step_bounds(table)):
            if out.get(key) == default:
                del out[key]
    if isinstance(table, Container) and not table.open:
        del out["open"]  # as scenes before open faces hash
    if isinstance(table, Emitter) and not table.keyframe:
        del out["keyframe"]
    if isinstance(table, (Emitter, Sink)) and not table.mesh:
        for key in _PLACED:
            del out[key]
    if isinstance(table, RigidBody):
        del out["keyframe"]
    elif isinstance(table, Obstacle):  # an animated one's place is its keyframes'
        if table.keyframe:
            del out["translation"], out["rotation"]
        else:
            del out["keyframe"]
    return out


def load_scene(path: str | Path, overrides: dict[str, dict[str, Any]] | None = None,
               resolution: str | None = None) -> Scene:
    """Read and validate a scene file.

    Parameters
    ----------
    path : str or Path
        The TOML file.
    overrides : dict, optional
        Table name -> {key: value} replacing values of the file (validated),
        applied after the resolution.
    resolution : str, optional
        Apply the file's ``[resolution.NAME]`` table to ``[simulation]``.

    Raises
    ------
    SceneError
        For a missing or unreadable file, a TOML error, an invalid scene or
        a resolution the file does not define.

    Notes
    -----
    Whether the scene fits in memory needs the compiled core; ``bake`` checks
    it with ``weir.assemble.check`` before allocating anything.
    """
    path = Path(path)
    text = _read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        _fail(path, f"not a valid TOML file: {e}")
    if resolution is not None:
        data = _merge(data, {"simulation": _pick_resolution(data, resolution, path)})
    scene = parse_scene(_merge(data, overrides or {}), path, text)
    return dataclasses.replace(scene, resolution=resolution)


def parse_scene(data: dict[str, Any], path: Path | None = None, source: str = "") -> Scene:
    """Validate a scene given as a dict of tables (as ``tomllib`` returns it).

    ``path`` names the file in messages; relative mesh paths are relative to it.
    ``[resolution.NAME]`` tables are validated and kept in ``Scene.resolutions``,
    not applied (``load_scene`` applies one).
    """
    _check_top_level(data, path)
    sections = {t.attr: _parse_section(name, t, data.get(name), path)
                for name, t in TABLES.items()}
    resolutions = _parse_resolutions(data.get(RESOLUTION), path)
    scene = Scene(**sections, path=path, source=source, resolutions=resolutions)
    scene = dataclasses.replace(scene, obstacles=_resolve_meshes(scene.obstacles, path),
                                rigid_bodies=_resolve_meshes(scene.rigid_bodies, path,
                                                             "rigid_body"),
                                fluid_meshes=_resolve_fluid_meshes(scene.fluid_meshes, path),
                                emitters=tuple(_emitter(e, _label("emitter", i), path)
                                               for i, e in enumerate(scene.emitters, 1)),
                                sinks=tuple(_sink(k, _label("sink", i), path)
                                            for i, k in enumerate(scene.sinks, 1)))
    for check in SCENE_CHECKS:
        check(scene)
    return scene


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        _fail(path, "scene file not found")
    except IsADirectoryError:
        _fail(path, "is a folder, not a scene file")
    except OSError as e:
        _fail(path, f"cannot read the scene file: {e.strerror}")
    try:
        # a byte-order mark (some Windows editors write one) is not TOML: drop it
        return raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError:
        _fail(path, "not a TOML file (it is not UTF-8 text)")


def _merge(data: dict[str, Any], overrides: dict[str, dict[str, Any]]) -> dict[str, Any]:
    merged = dict(data)
    for name, values in overrides.items():
        if name not in TABLES or TABLES[name].array:
            raise SceneError(f"cannot override [{name}]: only single tables can be overridden")
        base = merged.get(name, {})
        merged[name] = {**base, **values} if isinstance(base, dict) else base
    return merged


def _check_top_level(data: dict[str, Any], path: Path | None) -> None:
    for name, value in data.items():
        if name in TABLES or name == RESOLUTION:
            continue
        if not isinstance(value, (dict, list)):
            homes = [t for t, spec in TABLES.items() if name in schema.fields(spec.cls)]
            hint = f" (did you mean [{homes[0]}] {name}?)" if homes else ""
            _fail(path, f"unknown top-level key '{name}': keys belong in a table{hint}")
        _fail(path, f"unknown table [{name}]"
              + schema.suggest(name, [*TABLES, RESOLUTION], spell_table))


def spell_table(name: str) -> str:
    """How a table is written in TOML: ``[name]``, ``[[name]]`` or ``[resolution.NAME]``."""
    if name == RESOLUTION:
        return f"[{RESOLUTION}.NAME]"
    return f"[[{name}]]" if TABLES[name].array else f"[{name}]"


def _parse_resolutions(value: Any, path: Path | None) -> dict[str, dict[str, Any]]:
    """Check ``[resolution.NAME]`` tables key by key, like ``[simulation]``."""
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
        _fail(path, f"[{RESOLUTION}] must hold named tables of [simulation] keys: write "
              f"[{RESOLUTION}.NAME], e.g. [{RESOLUTION}.paper] with particle_radius = 0.0125")
    fields = schema.fields(Simulation)
    for name, table in value.items():
        label = f"[{RESOLUTION}.{name}]"
        for key, raw in table.items():
            if key not in fields:
                homes = [t for t, spec in TABLES.items() if key in schema.fields(spec.cls)]
                hint = (f" (only [simulation] keys can change with the resolution; "
                        f"'{key}' belongs in [{homes[0]}])" if homes
                        else schema.suggest(key, list(fields)))
                _fail(path, f"{label} unknown key '{key}'" + hint)
            schema.parse_value(raw, fields[key], f"{label} {key}", path)
    return {name: dict(table) for name, table in value.items()}


def _pick_resolution(data: dict[str, Any], name: str, path: Path | None) -> dict[str, Any]:
    resolutions = _parse_resolutions(data.get(RESOLUTION), path)
    if name in resolutions:
        return resolutions[name]
    if not resolutions:
        _fail(path, f"no resolution {name!r}: the scene has no [{RESOLUTION}.NAME] tables")
    close = difflib.get_close_matches(name, list(resolutions), n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    _fail(path, f"no resolution {name!r}: the scene has no [{RESOLUTION}.{name}] table "
          f"({hint}available: {', '.join(repr(n) for n in resolutions)})")


def _parse_section(name: str, table: Table, value: Any, path: Path | None):
    if value is None or value == []:
        if table.missing:
            _fail(path, table.missing)
        return () if table.array else table.cls()
    if table.array:
        if not isinstance(value, list):
            _fail(path, f"[{name}] must be an array of tables: write [[{name}]] "
                  "(double brackets), once per entry")
        return tuple(schema.parse_table(v, table.cls, _label(name, i + 1), path,
                                        REPLACED_KEYS)
                     for i, v in enumerate(value))
    if not isinstance(value, dict):
        _fail(path, f"[{name}] is a single table: write [{name}], not [[{name}]]")
    return schema.parse_table(value, table.cls, _label(name), path, REPLACED_KEYS)


def _resolve_meshes(obstacles: tuple[Obstacle, ...], path: Path | None,
                    table: str = "obstacle") -> tuple[Obstacle, ...]:
    base = path.parent if path is not None else Path.cwd()
    resolved = []
    for i, obstacle in enumerate(obstacles, 1):
        label = _label(table, i)
        if isinstance(obstacle, RigidBody):
            obstacle = _rigid(obstacle, label, path, i)
        given = [f"{k} = {_show(getattr(obstacle, k))}" for k in ("mesh", "shape", "mesh_sequence")
                 if getattr(obstacle, k) is not None]
        if len(given) > 1:
            _fail(path, f"{label} has {'both ' if len(given) == 2 else ''}"
                  f"{' and '.join(given)}: give one of them")
        obstacle = _keyframes(obstacle, label, path)
        if obstacle.mesh_sequence is not None:
            resolved.append(_sequence(obstacle, label, path, base))
            continue
        if obstacle.shape is not None:
            resolved.append(obstacle)
            continue
        if obstacle.mesh is None:
            _fail(path, f"{label} needs a mesh file (mesh = \"solid.obj\") or a built-in shape "
                  f"(shape = one of {', '.join(json.dumps(s) for s in SHAPES)})")
        mesh = _mesh_file(path, label, base, obstacle.mesh)
        resolved.append(dataclasses.replace(obstacle, mesh=str(mesh)))
    return tuple(resolved)


def _rigid(body: RigidBody, label: str, path: Path | None, index: int) -> RigidBody:
    """A rigid body with one of density and mass, no keyframes, and a name."""
    if body.keyframe:
        _fail(path, f"{label} has keyframes: a rigid body moves as the liquid and its "
              "contacts push it; animate an [[obstacle]] instead")
    if (body.density > 0.0) == (body.mass > 0.0):
        _fail(path, f"{label} needs one of density (kg/m^3) and mass (kg), "
              f"got {'both' if body.density > 0.0 else 'neither'}")
    return body if body.name else dataclasses.replace(body, name=f"rigid_body_{index}")


def _sequence(obstacle: Obstacle, label: str, path: Path | None, base: Path) -> Obstacle:
    """A deforming obstacle, its files found (``weir.deform``)."""
    from .deform import SequenceError, sequence_files

    if isinstance(obstacle, RigidBody):
        _fail(path, f"{label} has a mesh_sequence: a rigid body keeps its shape; make it an "
              "[[obstacle]]")
    if obstacle.keyframe:
        _fail(path, f"{label} has both a mesh_sequence and keyframes: the sequence's meshes "
              "hold its motion; drop the keyframes")
    pattern = str((base / obstacle.mesh_sequence).expanduser().resolve())
    try:
        sequence_files(pattern)
    except SequenceError as e:
        _fail(path, f"{label} {e}")
    return dataclasses.replace(obstacle, mesh_sequence=pattern)


def _parse_keys(raw: tuple, cls: type, label: str, path: Path | None, one: str) -> tuple:
    """The keyframe tables ``raw`` of ``label`` as ``cls``, two or more, by
    increasing time; ``one`` ends the message for a single key."""
    keys = tuple(schema.parse_table(k, cls, f"{label} keyframe #{i}", path)
                 for i, k in enumerate(raw, 1))
    if len(keys) < 2:
        _fail(path, f"{label} has one {one}")
    for i in range(1, len(keys)):
        if not keys[i].time > keys[i - 1].time:
            _fail(path, f"{label} keyframe #{i + 1} time = {keys[i].time:g} s is not after "
                  f"keyframe #{i}'s {keys[i - 1].time:g} s: list the keys in time order")
    return keys


def _keyframes(obstacle: Obstacle, label: str, path: Path | None) -> Obstacle:
    """An animated obstacle with its keyframes checked (two or more, times
    increasing) and its translation and rotation set to its pose at t = 0."""
    if not obstacle.keyframe:
        return obstacle
    keys = _parse_keys(obstacle.keyframe, Keyframe, label, path,
                       "[[obstacle.keyframe]]: give two or more (time, translation, rotation), "
                       "or none and a static translation and rotation")
    if obstacle.translation != (0.0, 0.0, 0.0) or obstacle.rotation != (0.0, 0.0, 0.0):
        _fail(path, f"{label} has both keyframes and a static translation or rotation: give "
              "its place in the keyframes only (scale stays in [[obstacle]])")
    from .motion import Motion

    translation, rotation = Motion(keys).start()
    return dataclasses.replace(obstacle, keyframe=keys, translation=translation,
                               rotation=rotation)


#: The [simulation] keys of adaptive steps, left out of a fixed-step scene.
_ADAPTIVE = ("adaptive", "cfl", "min_time_step", "max_time_step")


def _step_bounds(sim: Simulation) -> tuple[float, float]:
    """The default min_time_step and max_time_step of adaptive steps, s:
    time_step / 64 and a frame."""
    return sim.time_step / 64.0, 1.0 / sim.fps

_PLACED = {"scale": (1.0, 1.0, 1.0), "rotation": (0.0, 0.0, 0.0),
           "translation": (0.0, 0.0, 0.0)}


def _placed_keys(table: Any) -> list[str]:
    """The placement keys of ``table`` set to other than their defaults."""
    return [k for k, v in _PLACED.items() if tuple(getattr(table, k)) != v]


def _emitter(emitter: Emitter, label: str, path: Path | None) -> Emitter:
    """A mesh emitter with its file found, or a disc or rectangle with its
    keyframes checked (two or more, times increasing)."""
    if emitter.mesh is not None:
        given = [k for k in ("center", "radius", "size", "speed", "keyframe")
                 if getattr(emitter, k) not in (None, 0.0, (0.0, 0.0), ())]
        if given:
            _fail(path, f"{label} has a mesh and {', '.join(given)}: a mesh emitter keeps its "
                  "inside full of liquid moving at velocity = [...] (m/s), placed by scale, "
                  "rotation and translation")
        base = path.parent if path is not None else Path.cwd()
        return dataclasses.replace(emitter, mesh=str(_mesh_file(path, label, base, emitter.mesh)))
    placed = _placed_keys(emitter)
    if placed or emitter.velocity != (0.0, 0.0, 0.0):
        _fail(path, f"{label} has {', '.join(placed or ['velocity'])}, which a mesh emitter "
              "takes: a disc or rectangle is placed by center and normal, at speed (m/s)")
    if emitter.speed is None:
        _fail(path, f"{label} is missing the key 'speed' (m/s along its normal)")
    if not emitter.keyframe:
        if emitter.center is None:
            _fail(path, f"{label} is missing the key 'center' (m)")
        return emitter
    keys = _parse_keys(emitter.keyframe, EmitterKey, label, path,
                       "[[emitter.keyframe]]: give two or more (time, center), or none and a "
                       "center")
    if emitter.center is not None and tuple(emitter.center) != tuple(keys[0].center):
        _fail(path, f"{label} has both keyframes and a center {_show(emitter.center)} that is "
              "not the first key's: give its place in the keyframes only")
    return dataclasses.replace(emitter, keyframe=keys, center=keys[0].center)


def _sink(sink: Sink, label: str, path: Path | None) -> Sink:
    """A sink that is a box (min and max) or a mesh, its file found."""
    box = sink.min is not None or sink.max is not None
    if box == (sink.mesh is not None) or (box and (sink.min is None or sink.max is None)):
        _fail(path, f"{label} needs min and max (m) of a box, or a closed mesh = \"...\", "
              "not both")
    if box:
        if _placed_keys(sink):
            _fail(path, f"{label} is a box: its min and max place it (scale, rotation and "
                  "translation place a mesh)")
        return sink
    base = path.parent if path is not None else Path.cwd()
    return dataclasses.replace(sink, mesh=str(_mesh_file(path, label, base, sink.mesh)))


def _resolve_fluid_meshes(meshes: tuple[FluidMesh, ...],
                          path: Path | None) -> tuple[FluidMesh, ...]:
    base = path.parent if path is not None else Path.cwd()
    resolved = []
    for i, fluid in enumerate(meshes, 1):
        mesh = _mesh_file(path, _label('fluid_mesh', i), base, fluid.mesh)
        resolved.append(dataclasses.replace(fluid, mesh=str(mesh)))
    return tuple(resolved)


def _mesh_file(path: Path | None, label: str, base: Path, name: str) -> Path:
    """The mesh file ``name`` of the table ``label``, relative to ``base``."""
    mesh = (base / name).expanduser().resolve()
    if mesh.is_dir():
        _fail(path, f"{label} mesh {_show(name)}: {mesh} is a folder, not a mesh file; "
              "name the mesh file in it")
    if not mesh.is_file():
        _fail(path, f"{label} mesh {_show(name)}: file not found (looked for {mesh})")
    return mesh
