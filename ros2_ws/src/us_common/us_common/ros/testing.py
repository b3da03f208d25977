"""Test helpers for nodes over real topics: a probe node on its own context, waits with deadlines.

Every wait is for a condition, bounded by a generous deadline so that a broken node fails the test
instead of hanging it (the deadline is not a timing check).
"""
from __future__ import annotations

import signal
import subprocess
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile

T = TypeVar("T")
WAIT_S = 180.0  # upper bound for discovery and a first answer, with margin for a 2-core machine 6x oversubscribed
POLL_S = 0.01


def stop_process(proc: subprocess.Popen, timeout_s: float = 15.0) -> None:
    """Stop a node process as Ctrl-C does (SIGINT); SIGKILL it if it has not exited within ``timeout_s``."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def wait_for(condition: Callable[[], T], what: str, timeout_s: float = WAIT_S,
             each: Callable[[], None] | None = None, step: Callable[[], None] | None = None) -> T:
    """Call ``condition`` until it returns something truthy; return that.

    Args:
        condition: what to wait for.
        what: named in the AssertionError when the deadline passes.
        timeout_s: the deadline (s of wall time).
        each: called before every check (e.g. to publish an input again).
        step: how to wait between checks; default a short sleep (an executor spinning elsewhere).

    Raises:
        AssertionError: the deadline passed.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        if each is not None:
            each()
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        if step is None:
            time.sleep(POLL_S)
        else:
            step()


class TopicProbe:
    """A test-side node on its own context that publishes inputs and records what the graph sends.

    Args:
        name: node name.
        background: spin on a thread of its own (callbacks run while the test waits or sleeps);
            else `wait_for` spins it in the calling thread.
        domain_id: ROS domain of the context; None: ``ROS_DOMAIN_ID`` or 0.
    """

    def __init__(self, name: str, background: bool = False, domain_id: int | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._latest: dict[str, Any] = {}
        self._logs: dict[str, list[Any]] = {}
        self._thread: threading.Thread | None = None
        if background:
            self._thread = threading.Thread(target=self.executor.spin, name=f"{name}_spin", daemon=True)
            self._thread.start()

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile | int):
        """A publisher on the probe node.

        Args:
            msg_type: the message class.
            topic: the topic.
            qos: the QoS profile or depth.

        Returns:
            The rclpy publisher.
        """
        return self.node.create_publisher(msg_type, topic, qos)

    def record(self, msg_type: type, topic: str, qos: QoSProfile | int, key: str | None = None,
               keep: bool = True) -> str:
        """Subscribe and keep the latest message (and, with ``keep``, all of them) under ``key``.

        Args:
            msg_type: the message class.
            topic: the topic.
            qos: the QoS profile or depth.
            key: the name to keep them under (default: the topic).
            keep: keep every message, not only the latest.

        Returns:
            The key.
        """
        key = key or topic
        self._logs[key] = []

        def store(msg: Any) -> None:
            with self.lock:
                self._latest[key] = msg
                if keep:
                    self._logs[key].append(msg)

        self.node.create_subscription(msg_type, topic, store, qos)
        return key

    def latest(self, key: str) -> Any:
        """The last message recorded under ``key`` (None before the first)."""
        with self.lock:
            return self._latest.get(key)

    def messages(self, key: str) -> list[Any]:
        """A copy of every message recorded under ``key``, oldest first."""
        with self.lock:
            return list(self._logs[key])

    def spin_once(self, timeout_s: float = 0.05) -> None:
        """Handle pending callbacks here (probes without a background thread)."""
        if self._thread is None:
            self.executor.spin_once(timeout_sec=timeout_s)
        else:
            time.sleep(timeout_s)

    def wait_for(self, condition: Callable[[], T], what: str, timeout_s: float = WAIT_S,
                 each: Callable[[], None] | None = None) -> T:
        """`wait_for`, spinning this probe meanwhile.

        Args:
            condition: what to wait for (until it returns something truthy).
            what: named in the AssertionError when the deadline passes.
            timeout_s: the deadline (s of wall time).
            each: called before every check (e.g. to publish an input again).

        Returns:
            The condition's truthy value.

        Raises:
            AssertionError: the deadline passed.
        """
        return wait_for(condition, what, timeout_s, each, step=lambda: self.spin_once(POLL_S))

    def call(self, client, request, timeout_s: float = WAIT_S):
        """Call a service and wait for its response.

        Args:
            client: the rclpy service client.
            request: the request.
            timeout_s: how long to wait for the service, then for the response (s of wall time).

        Returns:
            The response.

        Raises:
            AssertionError: the service is not available or does not answer in time.
        """
        assert client.wait_for_service(timeout_sec=timeout_s), f"service {client.srv_name} not available"
        future = client.call_async(request)
        self.wait_for(future.done, f"the response of {client.srv_name}", timeout_s)
        return future.result()

    def close(self) -> None:
        """Stop spinning, destroy the node, shut the context down.

        The spin thread is joined before the node goes: destroying it under a thread still in the
        executor's wait (a loaded machine is slow to wake it) raised in that thread.
        """
        self.executor.shutdown(timeout_sec=WAIT_S)
        if self._thread is not None:
            self._thread.join(timeout=WAIT_S)
        self.node.destroy_node()
        self.context.try_shutdown()

    def __enter__(self) -> "TopicProbe":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
