"""Real rclpy over loopback DDS for node tests: an isolated context, an executor thread, probes."""

from __future__ import annotations

import threading
import time
from collections import defaultdict

import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter


class RosHarness:
    """One rclpy context (domain from ROS_DOMAIN_ID, set per test process in conftest) with its own
    executor spinning in a background thread. Nodes are built with ``context=harness.context``."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        self._nodes: list[Node] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        self.received: dict[str, list] = defaultdict(list)
        self._probe = self.add(Node("test_probe", context=self.context))

    def _spin(self) -> None:
        while self.context.ok() and not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races end the loop; real errors surface in asserts
                if not self.context.ok():
                    return
                raise

    def add(self, node: Node) -> Node:
        self._nodes.append(node)
        self.executor.add_node(node)
        return node

    def make(self, node_cls, params: dict | None = None, **kwargs):
        """Build a node class with parameter overrides in this context and spin it."""
        overrides = [Parameter(k, value=v) for k, v in (params or {}).items()]
        return self.add(node_cls(context=self.context, parameter_overrides=overrides, **kwargs))

    @property
    def probe(self) -> Node:
        return self._probe

    def publisher(self, msg_type, topic: str, qos):
        return self._probe.create_publisher(msg_type, topic, qos)

    def subscribe(self, msg_type, topic: str, qos, raw: bool = False) -> list:
        """Collect messages on ``topic`` into ``self.received[topic]`` (with receive times)."""
        box = self.received[topic]
        self._probe.create_subscription(msg_type, topic, lambda m: box.append((time.monotonic(), m)), qos, raw=raw)
        return box

    def wait_for(self, predicate, timeout: float = 10.0, period: float = 0.02) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(period)
        return predicate()

    def wait_for_subscribers(self, pub, count: int = 1, timeout: float = 10.0) -> bool:
        return self.wait_for(lambda: pub.get_subscription_count() >= count, timeout)

    def close(self) -> None:
        # stop spinning before destroying: a callback running on a destroyed node raises in the thread
        self._stop.set()
        self._thread.join(timeout=5.0)
        for n in self._nodes:
            self.executor.remove_node(n)
            n.destroy_node()
        self.executor.shutdown(timeout_sec=2.0)
        rclpy.try_shutdown(context=self.context)
