"""Build the ROS interface package (msg_schemas/ -> seeme_msgs) into the active virtual environment.

The ROS 2 Jazzy wheels from PyPI were built in a manylinux image: their CMake export files name that image's Python
include directory and numpy include directory. This script rewrites those two paths to this interpreter's (once,
idempotently), then configures, builds and installs msg_schemas with plain CMake into the venv prefix, where the
generated Python package imports with no extra environment variables.

Usage: .venv/bin/python tools/build_msgs.py [--build-dir build/msg_schemas] [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy

WHEEL_PYTHON_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
WHEEL_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
REPO = Path(__file__).resolve().parent.parent


def fix_cmake_exports(prefix: Path) -> int:
    """Rewrite the wheel-build include paths in the venv's CMake export files. Returns the number of files changed."""
    replacements = {
        WHEEL_PYTHON_INCLUDE: sysconfig.get_paths()["include"],
        WHEEL_NUMPY_INCLUDE: numpy.get_include(),
    }
    changed = 0
    for path in (prefix / "share").rglob("*.cmake"):
        text = path.read_text(errors="surrogateescape")
        new = text
        for old, repl in replacements.items():
            new = new.replace(old, repl)
        if new != text:
            path.write_text(new, errors="surrogateescape")
            changed += 1
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-dir", default=str(REPO / "build" / "msg_schemas"))
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    args = parser.parse_args(argv)

    prefix = Path(sys.prefix)
    if prefix == Path(sys.base_prefix):
        print("build_msgs.py must run inside the project's virtual environment (.venv/bin/python).", file=sys.stderr)
        return 2
    for tool in ("cmake", "make"):
        if shutil.which(tool) is None:
            print(f"'{tool}' is not installed; on Debian: apt-get install -y cmake build-essential", file=sys.stderr)
            return 2

    n = fix_cmake_exports(prefix)
    print(f"build_msgs: rewrote wheel include paths in {n} CMake export file(s)")

    build = Path(args.build_dir)
    build.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), CMAKE_PREFIX_PATH=str(prefix))
    # The ROS wheels' bootstrapper re-executes python with LD_LIBRARY_PATH set; the generators run python from cmake.
    env["PATH"] = f"{prefix / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    configure = [
        "cmake", "-S", str(REPO / "msg_schemas"), "-B", str(build),
        f"-DCMAKE_PREFIX_PATH={prefix}", f"-DCMAKE_INSTALL_PREFIX={prefix}", "-DBUILD_TESTING=OFF",
        f"-DPython3_EXECUTABLE={sys.executable}", "-DCMAKE_BUILD_TYPE=Release",
    ]
    subprocess.run(configure, check=True, env=env, stdout=subprocess.DEVNULL)
    subprocess.run(["make", "-C", str(build), f"-j{args.jobs}", "install"], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    print(f"build_msgs: seeme_msgs installed into {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
