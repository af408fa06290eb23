"""Build and run the C++ unit tests (doctest) in tests/cpp/ as one pytest test.

The C++ tests need doctest's headers (Debian: doctest-dev). Without them the test is skipped,
unless TELEHAPTIC_REQUIRE_CPP_TESTS=1 (as CI sets), where a missing framework is a failure.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BUILD_DIR = ROOT / "build" / "cpp-tests"


def _cmake() -> str:
    cmake = shutil.which("cmake")
    if cmake is None:
        pytest.fail("cmake not found (it is in the 'test' extra)")
    return cmake


def test_cpp_unit_tests() -> None:
    import pybind11

    configure = subprocess.run(
        [
            _cmake(), "-S", str(ROOT), "-B", str(BUILD_DIR),
            "-DTELEHAPTIC_BUILD_CPP_TESTS=ON", "-DCMAKE_BUILD_TYPE=RelWithDebInfo",
            f"-DPython_EXECUTABLE={sys.executable}", f"-Dpybind11_DIR={pybind11.get_cmake_dir()}",
        ],
        capture_output=True, text=True, check=False,
    )
    if configure.returncode != 0:
        missing_doctest = "doctest" in configure.stderr and "find_package" in configure.stderr
        if missing_doctest and os.environ.get("TELEHAPTIC_REQUIRE_CPP_TESTS") != "1":
            pytest.skip("doctest not installed (apt-get install doctest-dev)")
        pytest.fail(f"cmake configure failed:\n{configure.stdout}\n{configure.stderr}")
    jobs = str(os.cpu_count() or 2)
    build = subprocess.run(
        [_cmake(), "--build", str(BUILD_DIR), "--target", "telehaptic_cpp_tests", "-j", jobs],
        capture_output=True, text=True, check=False,
    )
    assert build.returncode == 0, f"C++ test build failed:\n{build.stdout[-4000:]}\n{build.stderr}"
    binary = BUILD_DIR / "telehaptic_cpp_tests"
    run = subprocess.run([str(binary)], capture_output=True, text=True, check=False, timeout=600)
    print(run.stdout)
    assert run.returncode == 0, f"C++ unit tests failed:\n{run.stdout}\n{run.stderr}"
