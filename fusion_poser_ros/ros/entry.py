"""Entry points of the ROS executables (setup.py console_scripts, the launchers CMake makes).

A launcher imports its module before it calls ``main``; for our nodes that takes seconds
(rclpy, numpy, scipy, onnxruntime), and a Ctrl-C then printed a KeyboardInterrupt
traceback. This module imports nothing heavy: the import happens inside ``_run``, where a
stop at any moment ends quietly with status 0, as a stop while spinning does.
"""

from __future__ import annotations

import importlib

# executable -> (module under fusion_poser_ros.ros, its main function)
EXECUTABLES = {"mocap_player": ("mocap_player_node", "main"),
               "estimator": ("estimator_node", "main"),
               "serial_driver": ("serial_driver_node", "main"),
               "bag_recorder": ("bags.commands", "record_main"),
               "teleop_targets": ("teleop_node", "main"),
               "vmc_sender": ("vmc_node", "main")}


def module_of(executable: str) -> str:
    return f"fusion_poser_ros.ros.{EXECUTABLES[executable][0]}"


def interrupted(exc: BaseException | None) -> bool:
    """Whether ``exc`` is, or was raised by, a Ctrl-C: one that lands inside a C
    extension's initialisation (rclpy's) surfaces as an ImportError caused by it."""
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _run(executable: str) -> int:
    try:
        main = getattr(importlib.import_module(module_of(executable)),
                       EXECUTABLES[executable][1])
        return int(main() or 0)
    except KeyboardInterrupt:
        return 0
    except ImportError as e:
        if interrupted(e):
            return 0
        raise


def mocap_player() -> int:
    return _run("mocap_player")


def estimator() -> int:
    return _run("estimator")


def serial_driver() -> int:
    return _run("serial_driver")


def bag_recorder() -> int:
    return _run("bag_recorder")


def teleop_targets() -> int:
    return _run("teleop_targets")


def vmc_sender() -> int:
    return _run("vmc_sender")
