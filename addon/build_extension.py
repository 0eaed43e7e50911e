"""Build the installable extension zip: ``addon/weir_liquid`` plus Weir's ``presets/``.

    python addon/build_extension.py [--out DIR]

writes ``DIR/weir_liquid-VERSION.zip`` (default DIR: ``dist/``), which
Blender installs with Edit > Preferences > Get Extensions > Install from Disk.
"""
from __future__ import annotations

import argparse
import tomllib
import zipfile
from pathlib import Path

ADDON = Path(__file__).resolve().parent / "weir_liquid"
PRESETS = Path(__file__).resolve().parents[1] / "presets"


def build(out_dir: str | Path) -> Path:
    """Write the zip into ``out_dir``; returns its path."""
    manifest = tomllib.loads((ADDON / "blender_manifest.toml").read_text(encoding="utf-8"))
    out = Path(out_dir) / f"{manifest['id']}-{manifest['version']}.zip"
    out.parent.mkdir(parents=True, exist_ok=True)
    temporary = out.with_name(f".{out.name}.tmp")
    with zipfile.ZipFile(temporary, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(ADDON.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts:
                archive.write(path, path.relative_to(ADDON).as_posix())
        for path in sorted(PRESETS.rglob("*.toml")):
            archive.write(path, "presets/" + path.relative_to(PRESETS).as_posix())
    temporary.replace(out)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "dist"))
    print(build(parser.parse_args().out))
