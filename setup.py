"""Only the C extension: everything else about the package is in pyproject.toml."""
from setuptools import Extension, setup

setup(ext_modules=[Extension("testbench._speedups", ["testbench/_speedups.c"], extra_compile_args=["-O2", "-Wall"])])
