"""The C extension and the package list: everything else about the package is in pyproject.toml."""
from pathlib import Path

from setuptools import Extension, find_packages, setup

# Every package under testbench/ and plant/ is found (a hand-kept list once left testbench.viz out
# of the wheel); fmus/, the controllers' C sources, is not a Python package of the checkout and is
# mapped into the wheel as testbench.fmu_sources (package data: pyproject.toml).
PACKAGES = find_packages(include=["testbench", "testbench.*", "plant", "plant.*"]) + ["testbench.fmu_sources"]

# -ffp-contract=off: no fused multiply-add the source does not ask for (gcc fuses a * b + c by
# default where the machine has FMA, e.g. on aarch64), so that the C hot paths round as their
# Python twins do on every machine (as the FMUs are built: testbench/fmubuild.py CFLAGS).
# One extension module from the files of testbench/_speedups/ (one per domain, speedups.h shared);
# -fvisibility=hidden: only PyInit__speedups leaves the library (the files' shared functions stay
# inside it); -Wall -Wextra: clean (tests/test_speedups.py builds it with -Werror too).
SPEEDUPS = sorted(str(p) for p in Path("testbench/_speedups").glob("*.c"))
CFLAGS = ["-O2", "-Wall", "-Wextra", "-ffp-contract=off", "-fvisibility=hidden"]

setup(packages=PACKAGES, package_dir={"testbench.fmu_sources": "fmus"},
      ext_modules=[Extension("testbench._speedups", SPEEDUPS, depends=["testbench/_speedups/speedups.h"],
                             extra_compile_args=CFLAGS)])
