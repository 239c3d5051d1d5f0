"""The Jazzy ``main()`` pattern shared by every node, and a node's standby (``splatblox-launch``).

    python -m splatblox_ros.ros.main splatblox_ros.nodes.<node> [--ros-args ...]

is a node's *standby*: a process that has imported what the node imports but has not called
``rclpy.init`` (no DDS participant, nothing on the graph) and waits for one line on its stdin: ``go``
runs the node as ``python -m splatblox_ros.nodes.<node> [--ros-args ...]`` would, without the
seconds of imports (torch, scipy, numba); the end of its stdin (the launcher is gone) ends it.
``splatblox-launch`` keeps one per node and restarts a dead node from it (issue #20: back within 5 s).
"""

from __future__ import annotations

import gc
import importlib
import os
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from splatblox_ros.ros.params import ParameterError, check_unknown_parameters

#: A file that :func:`run_node` writes once the node is built: the modules it has imported, in import
#: order, one a line (``splatblox-launch`` sets it; a standby imports them ahead).
MODULES_ENV = "SPLATBLOX_MODULES_FILE"
#: A standby's ``/proc/<pid>/comm`` while it imports and once it is ready; the node's own name
#: comes back when it is told to start (``tools/soak.py``'s ``child_pids`` tells them apart by it).
STANDBY_LOADING, STANDBY_READY = "sbx-loading", "sbx-standby"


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
            _write_modules()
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


def _write_modules() -> None:
    """The imported modules, in import order, into the file named by ``$SPLATBLOX_MODULES_FILE`` (if set)."""
    path = os.environ.get(MODULES_ENV)
    if path:
        try:
            Path(path).write_text("".join(f"{m}\n" for m in list(sys.modules) if m != "__main__"))
        except OSError as exc:
            print(f"[standby] cannot write {path}: {exc}", file=sys.stderr)


def _set_comm(name: str, task: str = "self") -> None:
    """Name this process (``task="self"``: its main thread) or one of its threads (a thread id)."""
    path = "/proc/self/comm" if task == "self" else f"/proc/self/task/{task}/comm"
    try:
        Path(path).write_text(name[:15])
    except OSError:
        pass


def _preload(module_name: str) -> None:
    """Import ``module_name`` and then every module that ``$SPLATBLOX_MODULES_FILE`` lists, in that
    order (one that fails is skipped: the node imports it itself, and says so)."""
    importlib.import_module(module_name)
    path = os.environ.get(MODULES_ENV)
    try:
        names = Path(path).read_text().split() if path else []
    except OSError:
        names = []
    for name in names:
        if name not in sys.modules:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001, S112 - a module that cannot be imported alone is the node's to import
                continue


def standby(argv: list[str]) -> int:
    """Run as a node's standby (the module docstring); returns the node's exit code, or 0 when the
    launcher went away (end of stdin) or a signal ended the wait.

    The imports run in the main thread at the process's own priority, as a node's do: the thread
    pools that numpy, scipy and cv2 start on import are the node's (a lower priority for them would
    stay with the node). Threads started meanwhile get the standby's name; it is put back on ``go``.
    """
    if not argv or not argv[0].startswith("splatblox_ros.nodes."):
        print("usage: python -m splatblox_ros.ros.main splatblox_ros.nodes.<node> [--ros-args ...]", file=sys.stderr)
        return 2
    module_name, rest = argv[0], argv[1:]
    try:
        comm = Path("/proc/self/comm").read_text().strip()
    except OSError:
        comm = "python"
    _set_comm(STANDBY_LOADING)
    try:
        _preload(module_name)
        _set_comm(STANDBY_READY)
        line = sys.stdin.readline()
    except KeyboardInterrupt:
        return 0
    if line.strip() != "go":
        return 0
    for task in os.listdir("/proc/self/task"):
        try:
            if Path(f"/proc/self/task/{task}/comm").read_text().strip() in (STANDBY_LOADING, STANDBY_READY):
                _set_comm(comm, task)
        except OSError:
            continue
    module = sys.modules[module_name]
    sys.argv = [module.__file__, *rest]
    return module.main()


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


if __name__ == "__main__":
    sys.exit(standby(sys.argv[1:]))
