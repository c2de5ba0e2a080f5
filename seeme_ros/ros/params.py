"""The node's ROS parameters, derived from the one settings schema (``seeme_ros.live.settings``).

Owns: declaring every setting as a ROS parameter with a ParameterDescriptor (description, integer / floating-point
range, read-only flag for settings that cannot change while running), reading them back as ``LiveSettings``, and
validating a set-parameters request (the reason goes back to the caller). No defaults or ranges are written here.
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from seeme_ros.live import settings


def descriptor(name: str) -> ParameterDescriptor:
    meta = settings.spec(name)
    text = meta["description"]
    if meta["choices"]:
        text += f" One of: {', '.join(meta['choices'])}."
    if not meta["runtime"]:
        text += " Read at start-up."
    d = ParameterDescriptor(description=text)
    if meta["int_range"] is not None:
        d.integer_range = [IntegerRange(from_value=meta["int_range"][0], to_value=meta["int_range"][1], step=1)]
    if meta["float_range"] is not None:
        lo, hi = meta["float_range"]
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    # The type is checked by settings.validate_value, with a message that names the expected type, instead of rclpy
    # (which raises at declaration); it also lets an integer stand for a float (guidance_scale:=3).
    d.dynamic_typing = True
    return d


def declare(node: Node) -> list[str]:
    """Declare every setting on ``node``; returns the reasons the initial values (from a params file or overrides)
    are invalid (empty when all are valid). A value rclpy itself refuses (out of the descriptor's range) is reported
    the same way and replaced by the default."""
    reasons = []
    for name in settings.names():
        try:
            node.declare_parameter(name, settings.default(name), descriptor(name))
        except (InvalidParameterValueException, InvalidParameterTypeException):
            node.declare_parameter(name, settings.default(name), descriptor(name), ignore_override=True)
            reasons.append(settings.validate_value(name, _override(node, name)) or f"{name}: invalid value")
            continue
        if reason := settings.validate_value(name, node.get_parameter(name).value):
            reasons.append(reason)
    return reasons


def _override(node: Node, name: str):
    prm = node._parameter_overrides.get(name)  # what the params file / --ros-args -p gave
    return None if prm is None else prm.value


def params_files(argv: list[str]) -> list[str]:
    """The ``--params-file`` arguments on a ROS command line (to name them in an error)."""
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def read(node: Node, changes: dict | None = None) -> settings.LiveSettings:
    """The node's current parameters (with ``changes`` applied) as ``LiveSettings``."""
    values = {name: node.get_parameter(name).value for name in settings.names()}
    values.update(changes or {})
    return settings.LiveSettings(**values)


def check_request(params: list[Parameter], configured: bool, lifecycle: bool) -> SetParametersResult:
    """Accept or refuse a set-parameters request: a bad value, or a start-up setting after start, is refused."""
    for prm in params:
        if prm.name not in settings.names():
            continue  # e.g. use_sim_time
        reason = settings.validate_value(prm.name, prm.value)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        if not settings.spec(prm.name)["runtime"] and configured:
            how = "cleanup and configure again" if lifecycle else "restart the node"
            return SetParametersResult(successful=False, reason=f"{prm.name} is read at start-up; {how}")
    return SetParametersResult(successful=True)


def runtime_names() -> list[str]:
    return [n for n in settings.names() if settings.spec(n)["runtime"]]
