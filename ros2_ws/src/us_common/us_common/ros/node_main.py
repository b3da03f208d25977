"""The one node ``main``: init, spin, and a clean stop on SIGINT, SIGTERM or a context shutdown.

SIGINT and SIGTERM shut the context down. A callback or a node thread that is running at that
moment may then hit rclpy calls on a dying context: ``RCLError`` ("publisher's context is
invalid"), ``InvalidHandle``, ``ExternalShutdownException``, or pybind11 conversion errors half
way through the shutdown, while ``context.ok()`` still says True. So `run_node` handles the two
signals itself (in place of rclpy's handlers): the handler first marks the context as stopping,
then shuts it down from another thread (never from inside the interrupted code, which may hold
rclpy's locks). `quiet_shutdown`, the callback guard and the spin loop swallow errors only once the
context is stopping or down; while it runs they stay errors. So a stop logs nothing alarming and
exits 0, and a callback that fails in a running node is logged (throttled) without stopping the
node: `run_node` wraps each subscription, timer and service callback in a guard before spinning
(the executor would log every failure unthrottled, with a traceback, before re-raising it).

Exit codes of `run_node`: 0 after a stop, 2 when the node refuses to start (an invalid
parameter, a missing file: the message goes to stderr).

The executor is rclpy's `EventsExecutor` (``rclpy.experimental``): it dispatches each message from
the middleware's event queue in C++, where the `SingleThreadedExecutor` rebuilds a wait set in Python
for every callback. A received message costs about 110 us of CPU against 440 us, and the scan graph
moves about a thousand state-rate messages per sim second. ``US_SCAN_EXECUTOR=single`` picks the
`SingleThreadedExecutor` instead (a fallback, should the experimental executor misbehave). A node
whose callbacks take rclpy's message info (the recorder: serialized messages with their receive
times) needs the `SingleThreadedExecutor` and says so (``node_main(..., executor="single")``): rclpy
7.1.6's EventsExecutor does not hand the message info over (it calls the callback with the message
alone, or fails inside for a raw subscription).
"""
from __future__ import annotations

import functools
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
try:
    from rclpy.experimental import EventsExecutor
except ImportError:  # an rclpy without it (older than Jazzy's 7.1.x): the SingleThreadedExecutor
    EventsExecutor = None
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

#: what rclpy raises when it is used after its context shut down
SHUTDOWN_ERRORS: tuple[type[BaseException], ...] = (ExternalShutdownException, _rclpy.RCLError, InvalidHandle)
SPIN_TIMEOUT_S = 0.1
ERROR_THROTTLE_S = 1.0
EXIT_STOPPED = 0
EXIT_REFUSED = 2
EXECUTOR_ENV = "US_SCAN_EXECUTOR"
EXECUTORS: dict[str, Callable[..., Executor]] = {"single": SingleThreadedExecutor} | (
    {"events": EventsExecutor} if EventsExecutor is not None else {})
DEFAULT_EXECUTOR = "events" if "events" in EXECUTORS else "single"


@contextmanager
def quiet_shutdown(context: Context) -> Iterator[None]:
    """Swallow `SHUTDOWN_ERRORS` (and KeyboardInterrupt) raised inside once ``context`` is down.

    For code on a node's own threads (a stepping loop, a worker publishing results): wrap the rclpy
    calls; while the context is up the errors propagate as usual.
    """
    try:
        yield
    except (*SHUTDOWN_ERRORS, KeyboardInterrupt):
        if running(context):
            raise


_STOPPING: set[int] = set()  # id() of the contexts whose stop has begun (a signal arrived)


def running(context: Context) -> bool:
    """True while ``context`` is up and no stop has begun."""
    return context.ok() and id(context) not in _STOPPING


def _handle_stop_signals(context: Context) -> Callable[[], None]:
    """Install the SIGINT / SIGTERM handlers that stop ``context``; returns what restores the old ones.

    Only the main thread may handle signals: elsewhere nothing is installed (the caller stops the
    context itself).
    """
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(_signum: int, _frame: object) -> None:
        _STOPPING.add(id(context))
        threading.Thread(target=context.try_shutdown, name="node-stop", daemon=True).start()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _STOPPING.discard(id(context))

    return restore


def run_node(make_node: Callable[..., Node], args: list[str] | None = None, *,
             context: Context | None = None, name: str | None = None, executor: str | None = None) -> int:
    """Run one node until its context shuts down; returns the exit code.

    Args:
        make_node: builds the node; called with ``context=``. It may raise ValueError (e.g.
            ParameterError) or OSError to refuse to start.
        args: command-line arguments (``--ros-args ...``); None: ``sys.argv``.
        context: the context to init and spin on; None: rclpy's default context.
        name: the executable's name for messages; None: from ``sys.argv[0]``.
        executor: the `EXECUTORS` key the node needs (it wins over ``$US_SCAN_EXECUTOR``); None:
            ``$US_SCAN_EXECUTOR``, else `DEFAULT_EXECUTOR`.

    The node's ``destroy_node`` is called on the way out (nodes with threads stop them there).
    A callback that raises while the context is up is logged and the node keeps spinning.
    """
    label = name or Path(sys.argv[0]).name
    context = context if context is not None else rclpy.get_default_context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    restore_signals = _handle_stop_signals(context)
    try:
        return _run(make_node, context, label, executor)
    finally:
        restore_signals()


def _run(make_node: Callable[..., Node], context: Context, label: str, executor: str | None) -> int:
    try:
        executor_class = executor_for(executor or os.environ.get(EXECUTOR_ENV))
        node = make_node(context=context)
    except (ValueError, OSError) as exc:
        if not running(context):  # stopped while starting
            return EXIT_STOPPED
        print(f"{label}: refusing to start: {exc}", file=sys.stderr)
        context.try_shutdown()
        return EXIT_REFUSED
    except (*SHUTDOWN_ERRORS, KeyboardInterrupt):
        if running(context):
            raise
        return EXIT_STOPPED
    guard_callbacks(node)
    executor = executor_class(context=context)
    executor.add_node(node)
    try:
        _spin(node, executor, context)
    finally:
        _destroy(node)
        executor.shutdown(timeout_sec=1.0)
        context.try_shutdown()
    return EXIT_STOPPED


def guard_callbacks(node: Node) -> None:
    """Wrap every subscription, timer and service callback ``node`` has now in `guarded`.

    A failing service callback answers with the default response (std_srvs/Trigger: success false).
    """
    for entity in (*node.subscriptions, *node.timers):
        entity.callback = guarded(node, entity.callback)
    for service in node.services:
        service.callback = guarded(node, service.callback, fallback=lambda _request, response: response)


def guarded(node: Node, callback: Callable[..., Any],
            fallback: Callable[..., Any] | None = None) -> Callable[..., Any]:
    """``callback``, with what it raises handled: logged (throttled to one line per `ERROR_THROTTLE_S`)
    while the context runs, swallowed once the stop has begun; then ``fallback(*args)`` (or None) is
    returned. KeyboardInterrupt passes.
    """

    @functools.wraps(callback)
    def call(*args: Any) -> Any:
        try:
            return callback(*args)
        except Exception as exc:  # noqa: BLE001 - a failing callback must not stop the node
            if running(node.context):
                node.get_logger().error(f"callback failed: {exc!r}", throttle_duration_sec=ERROR_THROTTLE_S)
            return fallback(*args) if fallback is not None else None

    return call


def executor_for(choice: str | None) -> Callable[..., Executor]:
    """The executor class a node spins on: `EXECUTORS` [``choice``]; `DEFAULT_EXECUTOR` when None or empty.

    Raises:
        ValueError: ``choice`` names no executor (the node refuses to start).
    """
    choice = choice or DEFAULT_EXECUTOR
    if choice not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={choice!r}: expected one of {', '.join(EXECUTORS)}")
    return EXECUTORS[choice]


def _spin(node: Node, executor: Executor, context: Context) -> None:
    while running(context):
        try:
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        except KeyboardInterrupt:
            return
        except Exception as exc:  # noqa: BLE001 - a failing callback must not stop the node
            if not running(context):
                return
            node.get_logger().error(f"callback failed: {exc!r}", throttle_duration_sec=ERROR_THROTTLE_S)


def _destroy(node: Node) -> None:
    with quiet_shutdown(node.context):
        node.destroy_node()  # the node's own threads stop here


def node_main(make_node: Callable[..., Node], name: str,
              executor: str | None = None) -> Callable[[list[str] | None], int]:
    """A ``main(args=None) -> exit code`` for ``make_node``, for the package's console script.

    Args:
        make_node: builds the node (called by `run_node`).
        name: the executable's name (for messages and the entry point's docstring).
        executor: the executor the node needs (`run_node`); None: the default.

    Returns:
        The entry point: runs the node until it is stopped and returns the exit code.
    """

    def main(args: list[str] | None = None) -> int:
        return run_node(make_node, args, name=name, executor=executor)

    main.__doc__ = f"Entry point of the ``{name}`` executable: run the node until it is stopped."
    return main

