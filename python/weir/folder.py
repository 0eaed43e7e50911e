"""A bake's output folder: made when missing, and cleared for a new bake of
only what an earlier bake's record there says Weir wrote.

A file with a name Weir writes that no Weir record in the folder lists is the
user's: the bake refuses, naming it, and removes nothing (issue 15, bug 1).
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from . import manifest, state
from .errors import WeirError
from .export import BODIES_DIR, MESH_DIR, VDB_DIR
from .scene import Scene

# What a bake writes, relative to its folder: the names an earlier bake's
# manifest may list for removal, and those a new bake must not find there
# unless that manifest lists them. Temporary files are ``.NAME.tmp``
# (weir.atomic).
_OURS = re.compile(r"(?:(?:vdb|mesh)/)?\.?frame_\d{4,}\.(?:ply|vdb|obj)(?:\.tmp)?|"
                   r"bodies/\.?frame_\d{4,}\.json(?:\.tmp)?|"
                   r"\.?(?:manifest\.json|frames\.jsonl)(?:\.tmp)?|"
                   r"state/\.?state_\d{4,}\.npz(?:\.tmp)?")


_OUR_FOLDERS = (state.STATE_DIR, VDB_DIR, MESH_DIR, BODIES_DIR)


#: The longest name a bake writes inside its folder (``state/.state_NNNNNNN.npz.tmp``,
#: with room for a frame number of 8 digits), and the longest path Linux opens.
LONGEST_INSIDE = len("/state/.state_00000000.npz.tmp")
PATH_MAX = 4095


def make_folder(out: Path) -> None:
    """Create the output folder (and its parents) if missing; refuse, before
    creating anything, one whose files' paths would be too long to open."""
    if out.exists() and not out.is_dir():
        raise WeirError(f"{out}: exists and is not a folder")
    if len(os.fsencode(out.absolute())) + LONGEST_INSIDE > PATH_MAX:
        name = str(out)
        raise WeirError(f"...{name[-100:]}: the path is too long for the file system (the files "
                        f"Weir writes in it would be over {PATH_MAX + 1} bytes): choose a "
                        "shorter one")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise WeirError(f"cannot prepare the output folder {out}: {e.strerror or e}") from e


def prepare_output(out: Path, scene: Scene) -> Path:
    """Make ``out`` ready for a new bake of ``scene``.

    Only what an earlier bake's manifest there says Weir wrote is removed
    (its frames' files, the snapshots in state/, the manifest, temporary
    files; then state/, vdb/ and mesh/ if that left them empty). A file the
    new bake would write that no such manifest accounts for is the user's:
    the bake refuses, naming it, and removes nothing.
    """
    try:
        ours = _written_before(out)
        clash = sorted(set(_present(out, scene)) - ours)
        if clash:
            more = f" and {len(clash) - 1} more" if len(clash) > 1 else ""
            raise WeirError(f"cannot bake into {out}: it holds {clash[0]}{more}, which no Weir "
                            "manifest there lists as written by Weir; Weir replaces only what it "
                            "wrote: choose another --out, or move those files away")
        for name in sorted(ours):
            (out / name).unlink(missing_ok=True)
        for folder in _OUR_FOLDERS:
            if (out / folder).is_dir() and not any((out / folder).iterdir()):
                (out / folder).rmdir()
    except OSError as e:
        where = f" ({e.filename})" if e.filename and str(e.filename) != str(out) else ""
        raise WeirError(f"cannot prepare the output folder {out}{where}: "
                        f"{e.strerror or e}") from e
    return out


def _written_before(out: Path) -> set[str]:
    """What the manifest in ``out`` says an earlier bake (or export) wrote:
    the frames' listed files, the manifest, and, as the manifest's folder is
    Weir's, the snapshots and temporary files under Weir's own names. Empty
    without a manifest; a manifest Weir did not write is refused."""
    if not (out / manifest.NAME).exists():
        return set()
    try:
        record = manifest.read(out)
    except manifest.ManifestError as e:
        raise WeirError(f"cannot bake into {out}: {e}; choose another --out") from e
    listed = {manifest.NAME, manifest.FRAMES_NAME}
    for files in record["outputs"].values():
        listed.update(str(f) for f in (files or {}).values())
    listed.update(str(f) for f in record["files"])
    present = {name for name in _names(out) if _OURS.fullmatch(name)}
    scratch = {n for n in present if n.startswith((".", f"{state.STATE_DIR}/"))
               or "/." in n}
    return {n for n in listed if _OURS.fullmatch(n) and (out / n).is_file()} | scratch


def _present(out: Path, scene: Scene) -> list[str]:
    """The files in ``out`` with names a bake of ``scene`` writes."""
    o = scene.output
    return [n for n in _names(out) if _OURS.fullmatch(n)
            and (o.vdb or not n.startswith(f"{VDB_DIR}/"))
            and (o.mesh or not n.startswith(f"{MESH_DIR}/"))
            and (scene.rigid_bodies or not n.startswith(f"{BODIES_DIR}/"))]


def _names(out: Path) -> list[str]:
    """The files in ``out`` and in its state/, vdb/, mesh/ and bodies/, relative."""
    names = [p.name for p in out.iterdir() if p.is_file()]
    for folder in _OUR_FOLDERS:
        if (out / folder).is_dir():
            names += [f"{folder}/{p.name}" for p in (out / folder).iterdir() if p.is_file()]
    return names
