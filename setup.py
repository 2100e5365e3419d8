"""Wheels: a tree where ``python -m master.builder.kernels --in-place`` ran carries the compiled kernels.

Those are platform binaries (``<package>/_compiled.<EXT_SUFFIX>``), so such a wheel is tagged
for this platform and Python; without them the wheel is pure Python. Everything else is in
pyproject.toml.
"""
from pathlib import Path

from setuptools import setup
from setuptools.dist import Distribution

HERE = Path(__file__).resolve().parent


class KernelsDistribution(Distribution):
    def has_ext_modules(self):
        return any(HERE.glob("*/_compiled.*"))


setup(distclass=KernelsDistribution)
