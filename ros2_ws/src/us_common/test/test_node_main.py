"""run_node: a context shutdown while a callback runs ends it cleanly; failing callbacks are logged."""
import os
import signal
import threading

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from us_common.parameters import ParameterError  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from us_common.ros.node_main import (EXECUTOR_ENV, EXECUTORS, EXIT_REFUSED, EXIT_STOPPED, guarded,  # noqa: E402
                                     run_node)

pytestmark = pytest.mark.ros
WAIT_S = 30.0


@pytest.fixture(autouse=True, params=sorted(EXECUTORS))
def executor(request, monkeypatch):
    """Every test runs on each executor `run_node` can spin (``$US_SCAN_EXECUTOR``)."""
    monkeypatch.setenv(EXECUTOR_ENV, request.param)
    return request.param


class BusyNode(Node):
    """A timer callback that blocks until released, then publishes (after the shutdown: RCLError)."""

    def __init__(self, started: threading.Event, release: threading.Event, **kwargs) -> None:
        super().__init__("busy_test_node", **kwargs)
        self.started, self.release = started, release
        self.published_late = False
        self.pub = self.create_publisher(String, "/busy_test", 10)
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        self.started.set()
        assert self.release.wait(WAIT_S)
        self.published_late = not self.context.ok()
        self.pub.publish(String(data="late"))


def test_a_context_shutdown_while_a_callback_runs_stops_cleanly(capfd):
    context, started, release = rclpy.Context(), threading.Event(), threading.Event()
    nodes = []

    def make(context):
        nodes.append(BusyNode(started, release, context=context))
        return nodes[0]

    def stop() -> None:
        assert started.wait(WAIT_S)
        context.shutdown()  # what rclpy's SIGINT / SIGTERM handler does
        release.set()

    stopper = threading.Thread(target=stop)
    stopper.start()
    assert run_node(make, [], context=context, name="busy") == EXIT_STOPPED
    stopper.join()
    assert nodes[0].published_late  # the callback did publish on the dead context
    out = capfd.readouterr()
    assert "Traceback" not in out.err + out.out and "Error" not in out.err + out.out


class FailingNode(Node):
    """The first tick raises; the second shuts the context down."""

    def __init__(self, **kwargs) -> None:
        super().__init__("failing_test_node", **kwargs)
        self.ticks = 0
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        self.ticks += 1
        if self.ticks == 1:
            raise ValueError("a broken callback")
        self.context.shutdown()


def test_a_failing_callback_is_logged_and_the_node_keeps_spinning(capfd):
    context = rclpy.Context()
    nodes = []
    assert run_node(lambda context: nodes.append(FailingNode(context=context)) or nodes[0], [], context=context,
                    name="failing") == EXIT_STOPPED
    assert nodes[0].ticks == 2
    assert "callback failed: ValueError('a broken callback')" in capfd.readouterr().err


def test_a_node_that_refuses_to_start_exits_2(capfd):
    def refuse(context):
        raise ParameterError("gain", "must be positive")

    assert run_node(refuse, [], context=rclpy.Context(), name="refusing") == EXIT_REFUSED
    assert "refusing: refusing to start: parameter 'gain': must be positive" in capfd.readouterr().err


class SignallingNode(Node):
    """A callback that receives SIGINT / SIGTERM half way, then keeps using rclpy."""

    def __init__(self, signum: int, **kwargs) -> None:
        super().__init__("signalling_test_node", **kwargs)
        self.signum, self.ticks = signum, 0
        self.pub = self.create_publisher(String, "/signal_test", 10)
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        self.ticks += 1
        os.kill(os.getpid(), self.signum)  # the handler runs in this thread, inside this callback
        for _ in range(20):
            self.pub.publish(String(data="after the signal"))
        raise RuntimeError("a late error of the stopping context")  # swallowed: the stop has begun


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_callback_stops_quietly_and_restores_the_handlers(signum, capfd):
    before = signal.getsignal(signum)
    context = rclpy.Context()
    nodes = []
    code = run_node(lambda context: nodes.append(SignallingNode(signum, context=context)) or nodes[0], [],
                    context=context, name="signalling")
    assert code == EXIT_STOPPED and nodes[0].ticks == 1
    assert not context.ok()
    assert signal.getsignal(signum) is before  # the process's own handlers are back
    out = capfd.readouterr()
    assert "Traceback" not in out.err + out.out and "Error" not in out.err + out.out


class FloodNode(Node):
    """A subscription whose callback fails on every message, and a service that always fails; a
    timer publishes to the subscription, calls the service, and stops the context after 0.5 s."""

    def __init__(self, **kwargs) -> None:
        super().__init__("flood_test_node", **kwargs)
        self.received, self.responses, self.started = 0, [], None
        self.create_subscription(String, "/flood_test", self._fail, 10)
        self.create_service(Trigger, "/flood_test/fail", self._fail_service)
        self.pub = self.create_publisher(String, "/flood_test", 10)
        self.client = self.create_client(Trigger, "/flood_test/fail")
        self.create_timer(0.005, self._tick)

    def _fail(self, _msg: String) -> None:
        self.received += 1
        raise RuntimeError("a message callback bug")

    def _fail_service(self, _request, _response):
        raise RuntimeError("a service bug")

    def _tick(self) -> None:
        now = self.get_clock().now().nanoseconds * 1e-9
        self.started = self.started or now
        self.pub.publish(String(data="x"))
        if self.client.service_is_ready() and len(self.responses) < 3:
            self.client.call_async(Trigger.Request()).add_done_callback(
                lambda future: self.responses.append(future.result()))
        if now - self.started > 0.5 and self.received > 20:
            self.context.shutdown()


def test_a_callback_that_fails_on_every_message_logs_one_line_per_second_and_a_failing_service_answers(capfd):
    context = rclpy.Context()
    nodes = []
    assert run_node(lambda context: nodes.append(FloodNode(context=context)) or nodes[0], [], context=context,
                    name="flood") == EXIT_STOPPED
    err = capfd.readouterr().err
    assert nodes[0].received > 20
    assert 1 <= err.count("callback failed: RuntimeError('a message callback bug')") <= 2, err
    assert "Traceback" not in err and "Error occurred at" not in err
    assert nodes[0].responses and all(r.success is False for r in nodes[0].responses)


def test_an_unknown_executor_refuses_to_start(monkeypatch, capfd):
    monkeypatch.setenv(EXECUTOR_ENV, "turbo")
    assert run_node(lambda context: FailingNode(context=context), [], context=rclpy.Context(),
                    name="unknown") == EXIT_REFUSED
    assert "unknown: refusing to start: US_SCAN_EXECUTOR='turbo': expected one of" in capfd.readouterr().err


class CallingNode(Node):
    """Calls its own service; the call's done callback (an executor task) raises, wrapped in `guarded`."""

    def __init__(self, **kwargs) -> None:
        super().__init__("calling_test_node", **kwargs)
        self.create_service(Trigger, "/calling_test/ok", lambda _request, response: response)
        self.client = self.create_client(Trigger, "/calling_test/ok")
        self.calls, self.done = 0, 0
        self.create_timer(0.01, self._tick)

    def _on_done(self, _future) -> None:
        self.done += 1
        raise RuntimeError("a done-callback bug")

    def _tick(self) -> None:
        if self.done >= 2:
            self.context.shutdown()
        elif self.client.service_is_ready() and self.calls < 2:
            self.calls += 1
            self.client.call_async(Trigger.Request()).add_done_callback(guarded(self, self._on_done))


def test_a_guarded_done_callback_that_raises_is_logged_and_the_node_lives(capfd):
    # unguarded, rclpy 7.1.6's EventsExecutor dies of it (SIGSEGV, ros2/rclpy#1641)
    context = rclpy.Context()
    nodes = []
    assert run_node(lambda context: nodes.append(CallingNode(context=context)) or nodes[0], [], context=context,
                    name="calling") == EXIT_STOPPED
    assert nodes[0].done == 2
    assert "callback failed: RuntimeError('a done-callback bug')" in capfd.readouterr().err
