"""The package's layers: a module imports only from its own layer or a lower one.

    core  <  sim, datasets  <  convert, bag  <  ros  <  nodes, navbench  <  benchmarks  <  tools

- ``core``: the algorithms, numpy/torch only (ruff TID251 also bans ROS imports there).
- ``sim``, ``datasets``: ROS-free worlds and data readers built on the cores (``sim`` imports only
  ``core``; ``datasets`` reads KITTI / SemanticKITTI / RELLIS-3D files into core types).
- ``convert``, ``bag``: the message fields (``convert``; ``convert/sim.py`` turns the simulator's
  outputs into messages, so ``sim`` sits below it) and the bag files (``bag``; it imports nothing
  of the package but its own modules).
- ``ros``: rclpy helpers (QoS by role, parameters, tf, diagnostics, ``main``) and the node graph as
  child processes (``ros/graph.py``, which reads a bag's topics through ``bag``).
- ``nodes``, ``navbench``: the ROS nodes and the closed-loop benchmark (its ROS mode starts the
  graph from ``ros/graph.py``); neither imports the other.
- ``benchmarks``: the timing registry (times navbench's and the nodes' pipelines).
- ``tools``: console scripts only; nothing imports them (``tools/bench.py`` runs ``benchmarks``).

Imports are read with ``ast`` from every module of ``splatblox_ros``, at module level and inside
functions (a lazy import is still a dependency), relative ones resolved. Imports made from
strings (``importlib.import_module``: only ``benchmarks/__init__.py``, of its own modules) and
command lines (``python -m splatblox_ros.nodes.<node>`` in ``ros/graph.py``) are not imports.

``ALLOWED_UPWARD`` lists the upward imports that remain, each with its reason, to be emptied; the
test fails on a new upward import and on an entry that is no longer needed.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import subprocess
import sys
from collections import deque
from functools import cache
from pathlib import Path

from splatblox_ros.bag.model import BagError
from splatblox_ros.bag.reader import bag_info, read_bag
from test.conftest import REPO

PACKAGE = "splatblox_ros"
LAYERS: tuple[frozenset[str], ...] = (
    frozenset({"core"}),
    frozenset({"sim", "datasets"}),
    frozenset({"convert", "bag"}),
    frozenset({"ros"}),
    frozenset({"nodes", "navbench"}),
    frozenset({"benchmarks"}),
    frozenset({"tools"}),
)
RANK = {sub: i for i, layer in enumerate(LAYERS) for sub in layer}

#: (importer, imported) -> why it is still there. Empty: keep it so (move the library code down instead).
ALLOWED_UPWARD: dict[tuple[str, str], str] = {}

#: Modules that must not import ROS (rclpy, ament_index_python, any *_msgs), directly or through the package
#: modules they import: the cores and the simulator (lint-enforced too), the dataset readers, and the bag
#: package's reading side (reading or repairing a bag needs no ROS installation).
ROS_FREE = ("core", "sim", "datasets", "bag.model", "bag.reader", "bag.recovery", "bag.chunks")


def _is_ros(module: str) -> bool:
    top = module.split(".")[0]
    return top in ("rclpy", "ament_index_python") or top.endswith("_msgs")


@cache
def _modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    out = {}
    for f in sorted((REPO / PACKAGE).rglob("*.py")):
        parts = f.relative_to(REPO).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def imports_of(name: str, source: str, is_package: bool, known: set[str]) -> set[str]:
    """The modules that module ``name`` imports, anywhere in ``source``, as absolute dotted names.

    ``from pkg import x`` is ``pkg.x`` where that is a module of the package, else ``pkg``.
    """
    base = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base.split(".")[: len(base.split(".")) - (node.level - 1)]
                mod = ".".join(anchor + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                out.add(sub if sub in known else mod)
    return out


@cache
def _graph() -> dict[str, frozenset[str]]:
    known = set(_modules())
    return {
        name: frozenset(imports_of(name, f.read_text(), f.name == "__init__.py", known))
        for name, f in _modules().items()
    }


def _layer(module: str) -> str | None:
    """The layer (sub-package) of a package module; None for the package root and outside modules."""
    parts = module.split(".")
    return parts[1] if parts[0] == PACKAGE and len(parts) > 1 else None


def upward_imports(graph: dict[str, frozenset[str]]) -> set[tuple[str, str]]:
    """(importer, imported) pairs where the imported module sits in a higher layer."""
    bad = set()
    for name, targets in graph.items():
        for target in targets:
            here, there = _layer(name), _layer(target)
            if here is not None and there is not None and RANK[there] > RANK[here]:
                bad.add((name, target))
    return bad


def test_every_subpackage_has_a_layer():
    subs = {_layer(m) for m in _modules()} - {None}
    assert subs <= set(RANK), f"place {sorted(subs - set(RANK))} in LAYERS (and in this file's docstring)"


def test_no_module_imports_from_a_higher_layer():
    found = upward_imports(_graph())
    new = sorted(found - set(ALLOWED_UPWARD))
    assert not new, "imports that run up the layers (move the library code down instead):\n" + "\n".join(
        f"  {a} (layer {_layer(a)}) imports {b} (layer {_layer(b)})" for a, b in new
    )
    stale = sorted(set(ALLOWED_UPWARD) - found)
    assert not stale, f"no longer imported, remove from ALLOWED_UPWARD: {stale}"


def test_the_check_sees_function_level_and_relative_imports():
    """The parser finds lazy and relative imports, so a new upward import cannot hide in a function."""
    known = set(_modules())
    src = (
        "import numpy as np\n"
        "from . import grid\n"
        "from ..sim import world\n"
        "def f():\n"
        "    from splatblox_ros.tools import frame  # noqa: PLC0415\n"
        "    import splatblox_ros.nodes.sim  # noqa: PLC0415\n"
    )
    got = imports_of("splatblox_ros.core.costmap", src, False, known)
    assert got == {"numpy", "splatblox_ros.core.grid", "splatblox_ros.sim.world", "splatblox_ros.tools.frame",
                   "splatblox_ros.nodes.sim"}
    assert upward_imports({"splatblox_ros.core.costmap": frozenset(got)}) == {
        ("splatblox_ros.core.costmap", "splatblox_ros.sim.world"),
        ("splatblox_ros.core.costmap", "splatblox_ros.tools.frame"),
        ("splatblox_ros.core.costmap", "splatblox_ros.nodes.sim"),
    }


def _ros_path(start: str, graph: dict[str, frozenset[str]]) -> list[str] | None:
    """An import chain from ``start`` to a ROS module (through package modules and their parent packages)."""
    came: dict[str, str | None] = {start: None}
    todo = deque([start])
    while todo:
        m = todo.popleft()
        nexts = set(graph.get(m, ()))
        parts = m.split(".")
        nexts.update(".".join(parts[:i]) for i in range(1, len(parts)))  # importing a.b.c runs a and a.b first
        for t in sorted(nexts):
            if t in came:
                continue
            came[t] = m
            if _is_ros(t):
                chain = [t]
                while came[chain[-1]] is not None:
                    chain.append(came[chain[-1]])
                return chain[::-1]
            if t in graph:
                todo.append(t)
    return None


def test_ros_free_modules_import_no_ros_even_indirectly():
    graph = _graph()
    starts = [m for m in graph for p in ROS_FREE if m == f"{PACKAGE}.{p}" or m.startswith(f"{PACKAGE}.{p}.")]
    assert len(starts) > len(ROS_FREE)
    chains = [c for c in (_ros_path(m, graph) for m in starts) if c is not None]
    assert not chains, "ROS reached from a ROS-free module:\n" + "\n".join("  " + " -> ".join(c) for c in chains)


_READ_WITHOUT_ROS = """
import hashlib, importlib.abc, json, sys

class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top == "rclpy" or top.endswith("_msgs"):
            raise ImportError(f"{name} is blocked: this process has no ROS")

sys.meta_path.insert(0, NoRos())
from splatblox_ros.bag.model import BagError
from splatblox_ros.bag.reader import bag_info, read_bag

bag, cut = sys.argv[1], sys.argv[2]
info = bag_info(bag)
out = {"count": info.message_count, "topics": {t.name: [t.type_name, t.count] for t in info.topics.values()}}
out["odom"] = [[m.stamp_ns, hashlib.sha256(m.data).hexdigest()] for m in read_bag(bag, ["/lio_sam/mapping/odometry"])]
salvaged = []
try:
    for m in read_bag(cut):
        salvaged.append([m.topic, m.stamp_ns, hashlib.sha256(m.data).hexdigest()])
except BagError as err:
    out["fault"] = [err.offset, err.index]
out["salvaged"] = salvaged
out["ros_loaded"] = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy" or m.split(".")[0].endswith("_msgs"))
print(json.dumps(out))
"""


def test_bags_read_and_recover_without_ros(tmp_path: Path):
    """bag.reader and bag.recovery work in a process where rclpy and every *_msgs package fail to import,
    and give what they give with ROS available (the bundled bag, and a copy of its MCAP cut short)."""
    bag = REPO / "bags" / "sim_s3_seed0"
    mcap = next(bag.glob("*.mcap"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: 3 * 1024 * 1024])  # a recording killed after 3 MiB
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.run([sys.executable, "-c", _READ_WITHOUT_ROS, str(bag), str(cut)], capture_output=True, text=True,
                       env=env, cwd=REPO, timeout=120)
    assert p.returncode == 0, p.stderr
    child = json.loads(p.stdout)
    assert child["ros_loaded"] == []

    info = bag_info(bag)
    assert child["count"] == info.message_count == 490
    assert child["topics"] == {t.name: [t.type_name, t.count] for t in info.topics.values()}
    odom = [[m.stamp_ns, hashlib.sha256(m.data).hexdigest()] for m in read_bag(bag, ["/lio_sam/mapping/odometry"])]
    assert child["odom"] == odom and len(odom) == 81
    salvaged, fault = [], None
    try:
        for m in read_bag(cut):
            salvaged.append([m.topic, m.stamp_ns, hashlib.sha256(m.data).hexdigest()])
    except BagError as err:
        fault = [err.offset, err.index]
    assert child["salvaged"] == salvaged and 0 < len(salvaged) < 490
    assert child["fault"] == fault and fault[1] == len(salvaged)
