"""Only the C extension: everything else about the package is in pyproject.toml."""
from setuptools import Extension, setup

# -ffp-contract=off: no fused multiply-add the source does not ask for (gcc fuses a * b + c by
# default where the machine has FMA, e.g. on aarch64), so that the C hot paths round as their
# Python twins do on every machine (as the FMUs are built: testbench/fmus.py CFLAGS).
setup(ext_modules=[Extension("testbench._speedups", ["testbench/_speedups.c"],
                             extra_compile_args=["-O2", "-Wall", "-ffp-contract=off"])])
