"""A client node for commands that drive a running graph (``usscan record``): service calls,
parameter sets and topic watches with deadlines, on its own context with a background executor.

Every wait is bounded: a node that died, a service that never appears or never answers is a
`GraphError` naming it, so a command fails with a message instead of hanging.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_srvs.srv import Trigger
from us_common.ros.node_main import executor_for

T = TypeVar("T")
POLL_S = 0.02
RESEND_S = 5.0  # a repeatable request (parameters, a mode) unanswered this long is sent again (`GraphClient.call`)


class GraphError(RuntimeError):
    """The graph did not do what was asked in time (or a node of it died)."""


class GraphClient:
    """A node in its own context spinning on a thread; use as a context manager.

    Args:
        name: node name.
        check: called at every poll of a wait (e.g. `orchestrator.Graph.check`, which raises when
            a node died).
        executor: what it spins on, a name of `us_common.ros.node_main.EXECUTORS`: ``single``
            (default: the only one that hands a callback the message info, ``watch(..., raw=True)``
            with an info argument) or ``events`` (about a quarter of the CPU per message, for a
            client that watches fast topics).
    """

    def __init__(self, name: str, check: Callable[[], None] | None = None, executor: str = "single") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context, enable_rosout=False)
        self.executor = executor_for(executor)(context=self.context)
        self.executor.add_node(self.node)
        self._check = check or (lambda: None)
        self._clients: dict[tuple[type, str], Any] = {}
        self._publishers: dict[tuple[type, str], Any] = {}
        self._thread = threading.Thread(target=self._spin, name=f"{name}_spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - shutting down
                if not self.context.ok():
                    return
                raise

    def wait(self, condition: Callable[[], T], what: str, timeout_s: float) -> T:
        """Poll ``condition`` until truthy (returned), checking the graph meanwhile.

        Args:
            condition: what to wait for.
            what: named in the error when the deadline passes.
            timeout_s: the deadline (s of wall time).

        Returns:
            The condition's truthy value.

        Raises:
            GraphError: the deadline passed.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            self._check()
            value = condition()
            if value:
                return value
            if time.monotonic() > deadline:
                raise GraphError(f"gave up after {timeout_s:g} s waiting for {what}")
            time.sleep(POLL_S)

    def client(self, srv_type: type, name: str) -> Any:
        """The (cached) client of a service.

        Args:
            srv_type: the service type.
            name: the service name.

        Returns:
            The rclpy client.
        """
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def call(self, srv_type: type, name: str, request: Any, timeout_s: float, resend_s: float | None = None) -> Any:
        """Call a service (waiting for it to appear first).

        Args:
            srv_type: the service type.
            name: the service name.
            request: the request.
            timeout_s: the deadline of each wait, for the service then for the answer (s of wall time).
            resend_s: for a request that may be repeated (reading or setting parameters, a mode): send it
                again after this long without an answer; the first answer counts. A node that was just
                restarted can look ready while only its dead predecessor is known, and lose the first
                request.

        Returns:
            The response.

        Raises:
            GraphError: the service did not appear or answer in time.
        """
        client = self.client(srv_type, name)
        self.wait(client.service_is_ready, f"the service {name}", timeout_s)
        deadline = time.monotonic() + timeout_s
        futures = [client.call_async(request)]
        while True:
            step_s = max(0.0, min(resend_s or timeout_s, deadline - time.monotonic()))
            try:
                answered = self.wait(lambda: next((f for f in futures if f.done()), None), f"the answer of {name}",
                                     step_s)
                return answered.result()
            except GraphError:
                if resend_s is None or time.monotonic() >= deadline:
                    raise GraphError(f"gave up after {timeout_s:g} s waiting for the answer of {name}") from None
                futures.append(client.call_async(request))

    def trigger(self, name: str, timeout_s: float, resend_s: float | None = None) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service.

        Args:
            name: the service name.
            timeout_s: as for `call`.
            resend_s: as for `call` (only for a trigger that may come twice).

        Returns:
            (success, message).
        """
        response = self.call(Trigger, name, Trigger.Request(), timeout_s, resend_s)
        return bool(response.success), str(response.message)

    def set_parameters(self, node: str, values: Mapping[str, Any], timeout_s: float) -> None:
        """Set parameters of node ``node`` (e.g. ``/sim``).

        Args:
            node: the node's name.
            values: {parameter name: value}.
            timeout_s: as for `call`.

        Raises:
            GraphError: the node refused one (its reason is in the message).
        """
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        response = self.call(SetParameters, f"{node}/set_parameters", request, timeout_s, RESEND_S)
        for (key, _), result in zip(values.items(), response.results):
            if not result.successful:
                raise GraphError(f"{node} refused {key}: {result.reason}")

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile) -> Any:
        """A publisher on ``topic`` (one per type and topic, made on first use)."""
        key = (msg_type, topic)
        if key not in self._publishers:
            self._publishers[key] = self.node.create_publisher(msg_type, topic, qos)
        return self._publishers[key]

    def watch(self, msg_type: type, topic: str, qos: QoSProfile, on_message: Callable[..., None],
              raw: bool = False) -> None:
        """Subscribe ``on_message`` (it runs on the spinning thread).

        Args:
            msg_type: the message class.
            topic: the topic.
            qos: the QoS profile.
            on_message: called with each message; one that takes two arguments also gets rclpy's
                message info (a dict: ``source_timestamp``, ``received_timestamp``, ... in ns).
            raw: hand over the serialized bytes instead of the message.
        """
        self.node.create_subscription(msg_type, topic, on_message, qos, raw=raw)

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self.context.try_shutdown()
        self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()

    def __enter__(self) -> GraphClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
