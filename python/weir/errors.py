"""Weir's exception hierarchy, importable without the compiled core.

Every error meant for a user derives from ``WeirError``: the command line
prints its message on one line instead of a traceback.
"""


class WeirError(Exception):
    """An error with a message meant for the user."""


class SimulationError(WeirError):
    """The simulation cannot go on (it blew up, or the C core failed)."""
