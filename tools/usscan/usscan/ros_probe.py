"""A short-lived observer node for ``usscan topics`` / ``usscan echo``: graph queries, message
types from their names, and a subscription QoS that matches the publishers found."""
from __future__ import annotations

import importlib
import time
from contextlib import contextmanager
from typing import Iterator

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo


def message_class(type_name: str) -> type:
    """The Python class of a message type given as ``pkg/msg/Type`` (as the graph reports it).

    Raises:
        ValueError: a malformed name, or a type that is not installed.
    """
    parts = type_name.split("/")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"message type {type_name!r}: expected pkg/msg/Type")
    package, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError):
        raise ValueError(f"message type {type_name} is not installed here") from None


@contextmanager
def observer(name: str) -> Iterator[tuple[Node, SingleThreadedExecutor]]:
    """A node in its own context (no rosout, no parameter services), shut down on exit."""
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(name, context=context, enable_rosout=False, start_parameter_services=False)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            yield node, executor
        finally:
            executor.shutdown()
            node.destroy_node()
    finally:
        context.try_shutdown()


def _others(node: Node, infos: list[TopicEndpointInfo]) -> list[TopicEndpointInfo]:
    return [i for i in infos if (i.node_name, i.node_namespace) != (node.get_name(), node.get_namespace())]


def publishers(node: Node, topic: str) -> list[TopicEndpointInfo]:
    """Publishers of ``topic``, other than ``node`` itself.

    Args:
        node: the observing node.
        topic: the topic.

    Returns:
        The publishers' endpoint infos.
    """
    return _others(node, node.get_publishers_info_by_topic(topic))


def subscribers(node: Node, topic: str) -> list[TopicEndpointInfo]:
    """Subscriptions to ``topic``, other than ``node``'s own.

    Args:
        node: the observing node.
        topic: the topic.

    Returns:
        The subscriptions' endpoint infos.
    """
    return _others(node, node.get_subscriptions_info_by_topic(topic))


def matching_qos(infos: list[TopicEndpointInfo], depth: int = 10) -> QoSProfile:
    """A subscription QoS compatible with every publisher given.

    Reliable only if all of them are, transient-local (latched messages too) only if all of them
    are.

    Args:
        infos: the publishers' endpoint infos.
        depth: the keep-last depth.

    Returns:
        The QoS profile.
    """
    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def spin_for(executor: SingleThreadedExecutor, seconds: float, step_s: float = 0.05) -> None:
    """Process callbacks for ``seconds`` of wall-clock time.

    Args:
        executor: the executor to spin.
        seconds: how long (s of wall time).
        step_s: the longest single spin (s).
    """
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        executor.spin_once(timeout_sec=min(step_s, left))


def type_names(node: Node) -> dict[str, list[str]]:
    """Topic name -> its type names, as the graph knows them now."""
    return {name: list(types) for name, types in node.get_topic_names_and_types()}

