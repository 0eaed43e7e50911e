"""setuptools entry that builds the cffi extensions; metadata lives in pyproject.toml.

The OpenVDB export is listed only when build.py finds the OpenVDB headers, so
a machine without libopenvdb-dev still installs Weir (without weir.vdb).
"""
import importlib.util
from pathlib import Path

from setuptools import setup

_spec = importlib.util.spec_from_file_location("weir_build", Path(__file__).with_name("build.py"))
_build = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_build)

modules = ["build.py:ffibuilder"]
if _build.vdb_available():
    modules.append("build.py:vdbbuilder")

setup(cffi_modules=modules)
