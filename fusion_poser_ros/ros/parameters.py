"""Declared node parameters, checked: a wrong type or an unknown name refuses the start.

rclpy drops overrides of undeclared parameters silently, so a misspelt ``-p calibraton:=x``
would run with the default; here it is an error naming the key. The nodes read their
parameters once, at start-up, so they are declared read-only: ``ros2 param set`` on one is
refused instead of being accepted and silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node

from ..config import ConfigError

ALWAYS_ALLOWED = ("use_sim_time", "start_type_description_service")


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: Any
    description: str
    any_type: bool = False     # e.g. an id given as 7 or "7": the caller converts it
    read_only: bool = True     # read once at start-up (False: the node follows changes)


def declare_checked(node: Node, specs) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; their values by name. ConfigError (a ValueError)
    names a bad key."""
    names = {s.name for s in specs}
    # rclpy has no public accessor for the overrides a node was started with; its public
    # alternative (``automatically_declare_parameters_from_overrides=True``) would have
    # to be passed by every node's constructor. This is the one place that reads them.
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    unknown = sorted(k for k in overrides if k not in names and k not in ALWAYS_ALLOWED
                     and not k.startswith("qos_overrides."))
    if unknown:
        raise ConfigError(f"node {node.get_name()}: unknown parameter(s) {', '.join(unknown)} "
                          f"(known: {', '.join(sorted(names))})")
    values = {}
    for s in specs:
        try:
            param = node.declare_parameter(s.name, s.default, ParameterDescriptor(
                description=s.description, dynamic_typing=s.any_type,
                read_only=s.read_only))
        except InvalidParameterTypeException as e:
            raise ConfigError(f"node {node.get_name()}: parameter {s.name}: expected "
                              f"{type(s.default).__name__} ({s.description}): {e}") from None
        values[s.name] = param.value
    return values
