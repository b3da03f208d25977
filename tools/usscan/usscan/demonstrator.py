"""Runs demonstrations on a started demonstration graph (``usscan record``): reset, record, guide, stop.

The services and topics it uses are those of the nodes (docs/demonstrations.md, "Recording"):
``/sim/set_parameters`` + ``/sim/reset``, ``/admittance/set_mode/hold`` + ``/admittance/reset``,
``/recorder/set_parameters`` + ``/recorder/start`` + ``/recorder/stop``, ``/clinician/start``;
it watches ``/clock`` (sim time) and the clinician's ``/scan/status``.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float32MultiArray
from std_srvs.srv import Trigger

from us_common.ros import qos

from .graph_client import GraphClient, GraphError
from .record import CLINICIAN, SERVICE_TIMEOUT_S, DemoResult

FINAL_STATES = ("centred", "failed")
RETRY_S = 0.1


class Demonstrator:
    """A `GraphClient` that knows the demonstration graph.

    Args:
        check: raises when a node of the graph died (`orchestrator.Graph.check`).
        timeout_s: wall-clock seconds a demonstration may take.
        tail_s: sim seconds recorded after the clinician's end.
    """

    def __init__(self, check: Callable[[], None], timeout_s: float, tail_s: float) -> None:
        self.client = GraphClient("usscan_record", check)
        self.timeout_s = timeout_s
        self.tail_ns = int(tail_s * 1e9)
        self.sim_ns = 0
        self.clinician: dict[str, str] = {}
        self.recorder: dict[str, str] = {}
        self.seen: set[str] = set()
        self.client.watch(Clock, "/clock", qos.CLOCK, self._on_clock)
        self.client.watch(DiagnosticStatus, "/scan/status", qos.RELIABLE, self._on_status)
        self.client.watch(DiagnosticStatus, "/recorder/status", qos.RELIABLE,
                          lambda m: setattr(self, "recorder", {kv.key: kv.value for kv in m.values}))
        for topic in ("/us/features", "/us/confidence_moment"):
            self.client.watch(Float32MultiArray, topic, qos.RELIABLE, lambda _m, t=topic: self.seen.add(t))

    def _on_clock(self, msg: Clock) -> None:
        self.sim_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def _on_status(self, msg: DiagnosticStatus) -> None:
        if msg.name == CLINICIAN:
            self.clinician = {kv.key: kv.value for kv in msg.values}

    def wait_ready(self, timeout_s: float) -> None:
        """Wait until the sim steps, perception publishes, the clinician reports and the services are up."""
        c = self.client
        c.wait(lambda: self.sim_ns > 0, "/clock from the sim", timeout_s)
        for topic in ("/us/features", "/us/confidence_moment"):
            c.wait(lambda t=topic: t in self.seen, f"{topic} from the perception nodes", timeout_s)
        c.wait(lambda: bool(self.clinician), "/scan/status from the clinician", timeout_s)
        for service in ("/sim/reset", "/admittance/reset", "/recorder/start", "/clinician/start"):
            c.wait(c.client(Trigger, service).service_is_ready, f"the service {service}", timeout_s)

    def _wait_sim(self, until_ns: int) -> None:
        self.client.wait(lambda: self.sim_ns >= until_ns, "sim time to pass", SERVICE_TIMEOUT_S)

    def record(self, index: int, scenario: str, bag: str, images: bool,
               on_state: Callable[[str], None] = lambda _s: None) -> DemoResult:
        """One demonstration of scenario ``index`` (module docstring of `usscan.record`) into ``bag``.

        Args:
            index: the scenario's index in the sim's scenario file.
            scenario: its name (the clinician must load it).
            bag: the bag's name.
            images: record /us/image and /us/mask.
            on_state: called with a short state text as the demonstration goes on.

        Returns:
            The outcome (``centred``, ``failed``, ``not_recorded``), its reason, sim and wall time and the
            recorder's message counts.

        Raises:
            GraphError: a service never answered or the recorder could not stop.
        """
        c, t = self.client, SERVICE_TIMEOUT_S
        result = DemoResult(index=index, scenario=scenario, bag=bag, outcome="not_recorded")
        on_state("reset")
        c.trigger("/admittance/set_mode/hold", t)
        c.set_parameters("/sim", {"scenario_index": index}, t)
        ok, message = c.trigger("/sim/reset", t)
        if not ok:
            result.reason = message
            return result
        c.trigger("/admittance/reset", t)
        c.wait(lambda: self.clinician.get("scenario") == scenario and self.clinician.get("state") == "idle",
               f"the clinician to load '{scenario}'", t)
        c.set_parameters("/recorder", {"bag_name": bag, "scenario_index": index, "scenario_name": scenario,
                                       "images": images}, t)
        self._start_recorder(scenario)
        wall0, sim0 = time.monotonic(), self.sim_ns
        ok, message = c.trigger("/clinician/start", t)
        if ok:
            outcome, reason = self._guide(scenario, wall0, on_state)
        else:
            outcome, reason = "failed", f"the clinician did not start: {message}"
        end_ns = self.sim_ns + self.tail_ns
        self._wait_sim(end_ns)
        on_state("saving")
        self.client.wait(lambda: int(self.recorder.get("written_until_ns", 0)) >= end_ns,
                         "the recorder to take everything up to the end", SERVICE_TIMEOUT_S)
        ok, message = c.trigger("/recorder/stop", t)
        if not ok:
            raise GraphError(f"/recorder/stop failed: {message}")
        summary = json.loads(message)
        result.outcome, result.reason = outcome, reason
        result.sim_s, result.wall_s = (self.sim_ns - sim0) * 1e-9, time.monotonic() - wall0
        result.recorded, result.published, result.lost = summary["recorded"], summary["published"], summary["lost"]
        result.sequence_ranges = summary["sequence_ranges"]
        return result

    def _start_recorder(self, scenario: str) -> None:
        """``/recorder/start``, again while it waits for the new /sim/scenario."""
        deadline = time.monotonic() + SERVICE_TIMEOUT_S
        while True:
            ok, message = self.client.trigger("/recorder/start", SERVICE_TIMEOUT_S)
            if ok:
                return
            if not message.startswith("waiting for") or time.monotonic() > deadline:
                raise GraphError(f"/recorder/start refused for '{scenario}': {message}")
            time.sleep(RETRY_S)

    def _guide(self, scenario: str, wall0: float, on_state: Callable[[str], None]) -> tuple[str, str]:
        """Wait for the clinician's end: (outcome, reason)."""
        def final() -> Any:
            s = self.clinician
            if s.get("scenario") != scenario:
                return None
            on_state(f"{s.get('state', '?')} {float(s.get('progress', 0) or 0) * 100:.0f} %")
            return s.get("state") in FINAL_STATES and s

        try:
            status = self.client.wait(final, "the clinician", self.timeout_s - (time.monotonic() - wall0))
        except GraphError:
            return "timeout", f"not centred within {self.timeout_s:g} s"
        return status["state"], status.get("reason", "")

    def close(self) -> None:
        """Shut the client down."""
        self.client.close()

    def __enter__(self) -> Demonstrator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
