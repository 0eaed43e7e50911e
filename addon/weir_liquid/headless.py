"""Bake a .blend file's Weir domain without the UI, for render farms::

    blender -b scene.blend --python-expr \
        "import bl_ext.user_default.weir_liquid.headless as h; h.main()"

(``user_default`` is the extension repository it was installed into.) The
progress goes to stdout, one line per frame; the exit status is 0 when the
bake completes and 1 when it fails, with the error on stderr.
"""
from __future__ import annotations

import sys
import time

import bpy

from . import bake_control
from .job import JobState


def bake(domain_name: str | None = None, resume: bool = False, interval: float = 0.5,
         out=sys.stdout) -> JobState:
    """Bake the domain (by name, or the scene's only one) through the add-on's
    own start and poll; returns the final state."""
    context = bpy.context
    if domain_name is not None:
        domain = bpy.data.objects.get(domain_name)
        if domain is None or domain.weir.role != "DOMAIN":
            raise bake_control.BakeError(f"no Weir domain named {domain_name!r}")
    else:
        domain = bake_control.find_domain(context)
    bake_control.start(context, domain, resume=resume)
    shown = -1
    while True:
        state = bake_control.poll(context, domain)
        if state.frame != shown and state.frames:
            shown = state.frame
            print(f"weir: {domain.name}: frame {state.frame}/{state.frames}, ETA {state.eta}",
                  file=out, flush=True)
        if state.finished:
            return state
        time.sleep(interval)


def main(argv: list[str] | None = None) -> None:
    """Bake the domain and exit with 0 (complete), 1 (failed) or 2 (cannot start)."""
    try:
        state = bake(resume="--resume" in (argv or sys.argv))
    except bake_control.BakeError as e:
        print(f"weir: error: {e}", file=sys.stderr)
        sys.exit(2)
    if state.status != "complete":
        print(f"weir: error: {state.message}", file=sys.stderr)
        sys.exit(1)
    print(f"weir: {state.message}")
    sys.exit(0)
