"""``python -m weir``: the same command line as ``weir``."""
import sys

from .cli import main

sys.exit(main())
