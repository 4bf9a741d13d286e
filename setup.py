"""Builds the cffi extension modules of the C core at install time (see python/tsgyro_rt/_build.py)."""
from setuptools import setup

setup(cffi_modules=[f"python/tsgyro_rt/_build.py:{f}"
                    for f in ("ffi_double", "ffi_float", "ffi_double_fastpow", "ffi_float_fastpow")])
