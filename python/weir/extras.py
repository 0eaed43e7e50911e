"""Optional dependencies: the extras of ``pip install 'weir[EXTRA]'`` and one
clear error when a command needs a package that is not installed.

``farm`` (dask, distributed, and bokeh and pandas for the Dask dashboard)
serves ``weir wedge`` and ``weir export --scheduler``; ``bodies`` (pybullet)
a scene's ``[[rigid_body]]`` tables; everything else needs only the base
install. ``pyproject.toml`` pins the versions.
"""
from __future__ import annotations

import contextlib
from typing import Iterator

from .errors import WeirError

#: Extra -> (the name of what it brings, its top-level modules).
EXTRAS = {"farm": ("Dask", ("dask", "distributed", "bokeh", "pandas")),
          "bodies": ("pybullet", ("pybullet", "pybullet_utils"))}


class MissingExtra(WeirError):
    """A package of an extra is not installed; the message names the extra."""


@contextlib.contextmanager
def needs_extra(feature: str, extra: str = "farm") -> Iterator[None]:
    """Turn an ImportError in the block into one line naming ``extra``.

    >>> with needs_extra("weir wedge"):
    ...     import distributed

    raises, without distributed, ``MissingExtra("weir wedge needs Dask: pip
    install 'weir[farm]'")``. A missing module that is not one of the extra's
    own (a broken install) is named after it.
    """
    what, modules = EXTRAS[extra]
    try:
        yield
    except ImportError as e:
        name = (e.name or "").partition(".")[0]
        detail = "" if not name or name in modules else f" (no module named {e.name!r})"
        raise MissingExtra(f"{feature} needs {what}: pip install 'weir[{extra}]'{detail}") from e
