"""Where Weir's Python environment is."""
import importlib.util
import os
import sys
from pathlib import Path

import bpy
from bpy.props import StringProperty

#: Environment variable that names Weir's Python, when the preference is empty.
PYTHON_ENV = "WEIR_PYTHON"


class WeirPreferences(bpy.types.AddonPreferences):
    """The add-on's preferences (Edit > Preferences > Add-ons > Weir Liquid)."""

    bl_idname = __package__

    python: StringProperty(
        name="Weir Python", subtype="FILE_PATH", default="",
        description="The python of Weir's environment (e.g. weir/.venv/bin/python); "
        "empty = this Blender's Python when it can import weir, else $WEIR_PYTHON")

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.prop(self, "python")
        try:
            layout.label(text=f"Using {weir_python(self.python)}", icon="CHECKMARK")
        except WeirSetupError as e:
            layout.label(text=str(e), icon="ERROR")


class WeirSetupError(Exception):
    """Weir's environment cannot be found; the message says where to set it."""


def weir_python(preference: str = "") -> str:
    """The interpreter that runs ``python -m weir``.

    The preference wins, then ``$WEIR_PYTHON``, then this process's own
    interpreter when it can import weir (Blender running inside Weir's
    environment, or bpy used as a module there).
    """
    for where, value in (("the add-on preference", preference),
                         (f"${PYTHON_ENV}", os.environ.get(PYTHON_ENV, ""))):
        if value:
            path = Path(value).expanduser()
            if not (path.is_file() and os.access(path, os.X_OK)):
                raise WeirSetupError(f"Weir Python {str(path)!r} from {where} is not an "
                                     "executable file; point it at weir/.venv/bin/python")
            return str(path)
    if importlib.util.find_spec("weir") is not None and Path(sys.executable).is_file():
        return sys.executable
    raise WeirSetupError("Weir's Python environment was not found: set 'Weir Python' in "
                         "Preferences > Add-ons > Weir Liquid to weir/.venv/bin/python")


def preferences(context: bpy.types.Context) -> "WeirPreferences | None":
    """This add-on's preferences, or None when it is not enabled as an add-on."""
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon else None


CLASSES = (WeirPreferences,)
