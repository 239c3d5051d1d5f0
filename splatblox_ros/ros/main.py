"""The Jazzy ``main()`` pattern shared by every node."""

from __future__ import annotations

import gc
import signal
import sys
import threading
from contextlib import contextmanager

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from splatblox_ros.ros.params import ParameterError, check_unknown_parameters


def run_node(node_cls, args=None, **kwargs) -> int:
    """Init rclpy, build ``node_cls(**kwargs)``, spin until Ctrl-C or shutdown; returns the exit code.

    A start-up error (bad parameter, unknown parameter, missing model folder, bad robot preset) is
    printed plainly and gives exit code 2 instead of a traceback.
    """
    rclpy.init(args=args)
    node = None
    try:
        try:
            with _no_cyclic_gc():
                node = node_cls(**kwargs)
            check_unknown_parameters(node)
        except (ParameterError, FileNotFoundError, ValueError) as exc:
            name = getattr(node_cls, "NODE_NAME", node_cls.__name__)
            print(f"[{name}] start-up failed: {exc}", file=sys.stderr)
            return 2
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


@contextmanager
def _no_cyclic_gc():
    """The cyclic garbage collector off while a node is built, as it was before afterwards.

    A node's construction imports its cores (``gsplat_mapper``: torch, numba, scipy) and builds
    hundreds of thousands of long-lived objects; each gen-2 collection meanwhile walks all of them
    again (0.4 s of the mapper's 3 s of start-up CPU, issue #20's "back within 5 s"). Garbage made
    meanwhile is collected by the first collection after it.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


@contextmanager
def signal_stop(program: str, ros_args: list[str]):
    """rclpy initialised for a command-line tool whose Ctrl-C / SIGTERM set the yielded Event
    (so the tool can stop cleanly, e.g. flush a bag) instead of raising; restored on exit."""
    stop = threading.Event()
    rclpy.init(args=[program, *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        rclpy.try_shutdown()
