"""Builds the cffi extension modules of the C core at install time (see python/tsgyro_rt/_build.py)."""
from setuptools import setup

setup(cffi_modules=["python/tsgyro_rt/_build.py:ffi_double", "python/tsgyro_rt/_build.py:ffi_float"])
