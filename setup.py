"""The C extension and the package list: everything else about the package is in pyproject.toml."""

from pathlib import Path

from setuptools import Extension, find_packages, setup

# Every package under testbench/ and plant/ is found (a hand-kept list once left testbench.viz out
# of the wheel); fmus/, the controllers' C sources, is not a Python package of the checkout and is
# mapped into the wheel as testbench.fmu_sources (package data: pyproject.toml).
# scenarios/ likewise, as testbench.shipped_scenarios: what `testbench examples DIR` writes out.
PACKAGES = [
    *find_packages(include=["testbench", "testbench.*", "plant", "plant.*"]),
    "testbench.fmu_sources",
    "testbench.shipped_scenarios",
]

# -ffp-contract=off: no fused multiply-add the source does not ask for (gcc fuses a * b + c by
# default where the machine has FMA, e.g. on aarch64), so that the C hot paths round as their
# Python twins do on every machine (as the FMUs are built: testbench/fmubuild.py CFLAGS).
# One extension module from the files of testbench/_speedups/ (one a domain, speedups.h and pytype.h shared),
# compiled as one translation unit (unity.c includes them: the calls across files inline as they
# did in one file); -fvisibility=hidden: only PyInit__speedups leaves the library; -Wall -Wextra:
# clean (tests/test_speedups.py compiles each file alone with -Werror too).
SPEEDUPS = Path("testbench/_speedups")
CFLAGS = ["-O2", "-Wall", "-Wextra", "-ffp-contract=off", "-fvisibility=hidden"]

setup(
    packages=PACKAGES,
    package_dir={"testbench.fmu_sources": "fmus", "testbench.shipped_scenarios": "scenarios"},
    ext_modules=[
        Extension(
            "testbench._speedups",
            [str(SPEEDUPS / "unity.c")],
            # (and the SHA-256 the ECU variants' C shares: fmus/common/hmac_sha256.h)
            depends=[
                *sorted(str(p) for p in SPEEDUPS.glob("*.[ch]") if p.name != "unity.c"),
                "fmus/common/hmac_sha256.h",
            ],
            extra_compile_args=CFLAGS,
        )
    ],
)
