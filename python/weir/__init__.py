"""Weir: a particle liquid simulator (PCISPH with a C core).

Kept light on purpose: importing ``weir`` does not load the compiled core;
``weir.core`` does, and only the bake path imports it.
"""

__version__ = "0.1.0"
