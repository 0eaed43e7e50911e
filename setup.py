"""setuptools entry that builds the cffi extension; metadata lives in pyproject.toml."""
from setuptools import setup

setup(cffi_modules=["build.py:ffibuilder"])
