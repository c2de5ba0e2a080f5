"""Packaging: package.xml is a valid format-3 ament_python manifest naming every runtime dependency, and every
console script declared in setup.py resolves to a callable and is installed in the venv."""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parent.parent
ROS_RUNTIME_DEPS = {"rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "visualization_msgs", "diagnostic_msgs",
                    "seeme_msgs"}


def declared_console_scripts() -> list[tuple[str, str]]:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "entry_points":
            entry_points = ast.literal_eval(node.value)
            return [tuple(part.strip() for part in line.split("=", 1)) for line in entry_points["console_scripts"]]
    raise AssertionError("setup.py declares no entry_points")


def test_package_xml_is_valid_and_names_runtime_dependencies():
    pkg = parse_package(str(REPO / "package.xml"))
    pkg.validate()
    assert pkg.package_format == 3
    assert pkg.name == "seeme_ros"
    assert pkg.get_build_type() == "ament_python"
    exec_deps = {d.name for d in pkg.exec_depends}
    assert ROS_RUNTIME_DEPS <= exec_deps, ROS_RUNTIME_DEPS - exec_deps


def test_ros_message_packages_imported_by_the_code_are_declared():
    """Every ROS message package that seeme_ros imports is a <depend> of package.xml."""
    pkg = parse_package(str(REPO / "package.xml"))
    deps = {d.name for d in pkg.exec_depends}
    imported = set()
    for path in (REPO / "seeme_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                top = name.split(".")[0]
                if top.endswith("_msgs") or top == "rclpy":
                    imported.add(top)
    # (tf2_msgs: a full ROS install's, or built into the venv by `make setup` from msg_vendor/tf2_msgs)
    assert imported <= deps, imported - deps


def test_interface_package_manifest():
    pkg = parse_package(str(REPO / "msg_schemas" / "package.xml"))
    pkg.validate()
    assert pkg.name == "seeme_msgs" and pkg.get_build_type() == "ament_cmake"
    assert "rosidl_interface_packages" in {g.name for g in pkg.member_of_groups}


def test_console_scripts_exist_and_are_installed():
    scripts = declared_console_scripts()
    assert scripts, "setup.py declares no console scripts"
    bindir = Path(sys.executable).parent
    for name, target in scripts:
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), target
        assert (bindir / name).exists(), f"{name} is declared in setup.py but not installed in {bindir} (make setup)"


def test_vendored_tf2_msgs_manifest():
    """msg_vendor/tf2_msgs (TFMessage only, built where no tf2_msgs is importable) keeps upstream's name and licence."""
    pkg = parse_package(str(REPO / "msg_vendor" / "tf2_msgs" / "package.xml"))
    pkg.validate()
    assert pkg.name == "tf2_msgs" and pkg.get_build_type() == "ament_cmake" and pkg.licenses == ["BSD"]
    assert (REPO / "msg_vendor" / "tf2_msgs" / "LICENSE").read_text().startswith("BSD 3-Clause License")
    assert (REPO / "msg_vendor" / "COLCON_IGNORE").is_file()  # a colcon workspace uses the system tf2_msgs
    msg = (REPO / "msg_vendor" / "tf2_msgs" / "msg" / "TFMessage.msg").read_text().split()
    assert msg == ["geometry_msgs/TransformStamped[]", "transforms"]
