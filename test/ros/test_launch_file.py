"""The ros2 launch file respawns every node like ``splatblox-launch`` (no launch_ros here: read by ast)."""

from __future__ import annotations

import ast

from splatblox_ros.ros.graph import DEFAULT_NODES, RespawnPolicy
from test.conftest import REPO


def test_every_node_is_respawned_with_the_launchers_delay():
    tree = ast.parse((REPO / "launch" / "splatblox.launch.py").read_text())
    consts = {t.id: ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name)}
    assert consts["NODES"] == DEFAULT_NODES
    assert consts["RESPAWN_DELAY_S"] == RespawnPolicy.delay_s and consts["RESPAWN_MAX"] == RespawnPolicy.max_restarts
    nodes = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, "id", "") == "Node"]
    assert len(nodes) == 1
    kw = {k.arg: k.value for k in nodes[0].keywords}
    assert isinstance(kw["respawn"], ast.Constant) and kw["respawn"].value is True
    assert kw["respawn_delay"].id == "RESPAWN_DELAY_S" and kw["respawn_max_retries"].id == "RESPAWN_MAX"
    replay = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, "id", "") == "ExecuteProcess"]
    assert replay and all("respawn" not in {k.arg for k in c.keywords} for c in replay)  # the bag ends: not respawned
