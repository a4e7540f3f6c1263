"""Running nodes: one executor, a clean exit on Ctrl-C and SIGTERM, errors at start as exit 2.

Ctrl-C may come at any moment, also while a node is still being built (a mocap player
loads its take, an estimator its model): rclpy's signal handler then shuts the context
down under the constructor, which fails with KeyboardInterrupt or an RCLError "context is
invalid". Either is the user's stop, not an error: exit 0, no traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

N = TypeVar("N")


def spin(nodes, until: Callable[[], bool] | None = None, executor=None) -> int:
    """Spin ``nodes`` on one executor until Ctrl-C, SIGTERM or ``until()``; 0 when clean.

    rclpy raises ExternalShutdownException from spin on SIGTERM (ros-venv.md): caught.
    """
    executor = executor or SingleThreadedExecutor()
    try:
        for n in nodes:
            executor.add_node(n)
        if until is None:
            executor.spin()
        else:
            while rclpy.ok() and not until():
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as e:  # noqa: BLE001 - the signal shut the context under a wait
        if not _interrupted(e):     # ("context is not valid" from rcl): a stop, else raised
            raise
    finally:
        for n in nodes:
            try:
                n.destroy_node()
            except Exception:  # noqa: BLE001 - a context shut down by the signal
                pass
        executor.shutdown()
        rclpy.try_shutdown()
    return 0


def _interrupted(error: BaseException) -> bool:
    """Whether ``error`` is a stop (Ctrl-C, SIGTERM) rather than a failure: the signal
    shut the context down, so whatever rclpy call ran next failed."""
    if isinstance(error, (KeyboardInterrupt, ExternalShutdownException)):
        return True
    try:
        return not rclpy.ok()
    except Exception:  # noqa: BLE001 - rclpy itself unusable: the context is gone
        return True


def run_node(make: Callable[[], N], prog: str, argv: list[str] | None = None,
             until: Callable[[N], bool] | None = None,
             exit_code: Callable[[N], int] | None = None) -> int:
    """A node's ``main``: init with ``argv`` (ROS arguments), build (one node or a list of
    them, spun on one executor), spin; 2 with the reason
    on stderr when the node refuses its parameters or configuration; 0 when stopped at any
    moment. ``exit_code(node)``, if given, decides the status after a clean spin."""
    try:
        rclpy.init(args=argv if argv is not None else sys.argv)
        node = make()
    except (ValueError, FileNotFoundError) as e:
        if _interrupted(e):
            rclpy.try_shutdown()
            return 0
        print(f"{prog}: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    except BaseException as e:  # noqa: BLE001 - a stop during start-up, else re-raised
        if not _interrupted(e):
            raise
        rclpy.try_shutdown()
        return 0
    nodes = node if isinstance(node, list) else [node]     # one process, several nodes
    rc = spin(nodes, None if until is None else (lambda: until(node)))
    return rc if exit_code is None else exit_code(node)
