"""Build the ROS interface packages (msg_schemas/ -> seeme_msgs; msg_vendor/tf2_msgs when no tf2_msgs is importable)
into the active virtual environment.

The ROS 2 Jazzy wheels from PyPI were built in a manylinux image: their CMake export files name that image's Python
include directory and numpy include directory. This script rewrites those two paths to this interpreter's (once,
idempotently), then configures, builds and installs msg_schemas with plain CMake into the venv prefix, where the
generated Python package imports with no extra environment variables. ``tf2_msgs`` (TFMessage, for /tf in and out)
has no wheel on PyPI; a full ROS install brings its own, which is then used and not rebuilt.

Usage: .venv/bin/python tools/build_msgs.py [--build-dir build/msg_schemas] [--jobs 2]
"""

from __future__ import annotations

import argparse
import importlib.util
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

    packages = [("seeme_msgs", REPO / "msg_schemas")]
    tf2 = importlib.util.find_spec("tf2_msgs")
    if tf2 is None or Path(tf2.origin or "").resolve().is_relative_to(prefix.resolve()):
        packages.append(("tf2_msgs", REPO / "msg_vendor" / "tf2_msgs"))  # ours (again), not a system install's
    else:
        print(f"build_msgs: using the installed tf2_msgs ({Path(tf2.origin).parent})")
    for name, source in packages:
        out = Path(args.build_dir) if name == "seeme_msgs" else Path(args.build_dir).parent / name
        build(source, out, prefix, args.jobs)
        print(f"build_msgs: {name} installed into {prefix}")
    return 0


def build(source: Path, build_dir: Path, prefix: Path, jobs: int) -> None:
    """Configure, build and install one interface package with plain CMake into ``prefix``."""
    build_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), CMAKE_PREFIX_PATH=str(prefix))
    # The ROS wheels' bootstrapper re-executes python with LD_LIBRARY_PATH set; the generators run python from cmake.
    env["PATH"] = f"{prefix / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    configure = [
        "cmake", "-S", str(source), "-B", str(build_dir),
        f"-DCMAKE_PREFIX_PATH={prefix}", f"-DCMAKE_INSTALL_PREFIX={prefix}", "-DBUILD_TESTING=OFF",
        f"-DPython3_EXECUTABLE={sys.executable}", "-DCMAKE_BUILD_TYPE=Release",
    ]  # fmt: skip
    subprocess.run(configure, check=True, env=env, stdout=subprocess.DEVNULL)
    subprocess.run(["make", "-C", str(build_dir), f"-j{jobs}", "install"], check=True, env=env,
                   stdout=subprocess.DEVNULL)  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
