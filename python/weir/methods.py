"""The solver's named choices: boundary models for solids (in the order of
the core's ``weir_method``), free-surface treatments and kernels.

One list for the scene schema, the command line, ``weir compare`` and the
Blender add-on (which holds this file as ``weir_liquid/methods.py``), so it
imports nothing. ``weir.core`` checks it against the names the core gives.
Adding a model: its C file under ``csrc/`` and one line here.
"""
from __future__ import annotations

from typing import NamedTuple


class Method(NamedTuple):
    """A boundary model: its scene name, report title, short label and tooltip."""

    name: str
    title: str
    label: str
    description: str


METHODS: tuple[Method, ...] = (
    Method("nie", "Nie et al. (paper)", "Paper (Nie et al.)",
           "Weighted boundary particles and a boundary force in the pressure loop"),
    Method("ihmsen", "Ihmsen et al. 2010 (baseline)", "Baseline (Ihmsen et al.)",
           "The paper's baseline: unweighted boundary particles and direct forcing"),
)
#: The scene names, in order; the first is the default.
NAMES: tuple[str, ...] = tuple(m.name for m in METHODS)
#: The paper's own method: compared against every other.
PAPER = "nie"

#: What keeps the free surface from pulling itself together, in the order of
#: the core's ``weir_free_surface``; the first is the default.
FREE_SURFACE: tuple[str, ...] = ("corrected_kernel", "clamp", "none")

#: The SPH kernel, in the order of the core's ``weir_kernel_type``.
KERNELS: tuple[str, ...] = ("cubic", "wendland")
