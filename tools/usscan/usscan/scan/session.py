"""Runs scans on a started scan graph (`graph.graph_specs`): reset to a placement, settle, scan, judge.

The services and topics it uses are the nodes' own: ``/navigator/reset``, ``/navigator/set_parameters``
(method, model_path), ``/scan/start``, ``/scan/stop``; ``/admittance/set_mode/hold``,
``/admittance/reset``; ``/sim/set_parameters`` (scenario_index) + ``/sim/reset``. It watches
``/scan/status`` (navigator and controller), ``/us/features``, ``/us/confidence_moment``,
``/scan/alpha`` and the sim's ground truth: ``/sim/state_log`` (every state sample's probe pose
and true F/T reading, in batches: `us_common.ros.state_log`; two 250 Hz subscriptions would cost
this process more CPU than all the rest), ``/sim/ground_truth/seroma`` + ``/sim/ground_truth/mask``.

The graph runs in the sim's lockstep (`graph`), and every step of a trial that could race the
sim happens while the sim holds still (its ``pause_at_s``), so a trial's course is a function of
sim time alone. One trial (`ScanSession.scan`):

1. the navigator idles (``~/reset``) with the trial's method and model; the controller holds; the
   sim pauses, loads the placement (paused at its t = 0) and the controller re-activates;
2. the sim runs ``SETTLE_S`` of sim time (the controller presses to the set force) and pauses;
   the force is noted (`ScanRecord.settled_force_n`), not waited for. Its images start only
   ``IMAGE_LEAD_S`` before the pause (the sim's ``image_start_s``): the navigator idles until the start
   and needs only fresh perception then, so the graph does not segment and map the rest (at 1.5 s of
   settling with images all along, about a twelfth of an evaluation's sim time);
3. ``/scan/start`` while paused; once the controller is tracking the sim runs on; the scan runs
   until the navigator's status is centred or failed, or 60 s of sim time (plus a margin) pass
   (``/scan/stop``);
4. the ground truth of the image the navigator's last decision was made on (its status'
   ``time_s``) is taken; `outcome.judge` decides. With ``hold_after`` the sim then holds still until the
   next trial's reset (nothing of the graph runs between trials, so its CPU goes to a graph beside it:
   about 0.25 s of sim time per trial ran on unused before).
"""
from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.parameter import Parameter
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray, Float64MultiArray, Header
from std_srvs.srv import Trigger

from us_common.geometry import Pose
from us_common.ros import qos, state_log
from us_common.ros.conversions import image_stamp_ns, ns_to_s

from ..graph_client import RESEND_S, GraphClient, GraphError
from ..orchestrator import Graph
from .graph import NAVIGATOR
from .outcome import TIME_LIMIT_S, ScanOutcome, ScanRecord, judge

SERVICE_TIMEOUT_S = 60.0
STARTUP_TIMEOUT_S = 180.0  # torch and the U-Net load, the confidence kernel builds on first use
SETTLE_S = 1.0  # sim time between the reset and the start (the force ramps from 2 N to 5 N in 0.6 s; 4.95 N at 1 s)
IMAGE_LEAD_S = 0.3  # the placement's images start this long before the start: 9 images, 3 confidence maps
STOP_MARGIN_S = 2.0  # sim seconds past the navigator's own 60 s timeout before the session stops the scan
CLOCK_BACK_S = 0.5  # a /probe/pose this much older than the newest: the sim's clock went back
CONTROLLER = "admittance"


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class ScanSession:
    """A `GraphClient` that knows the scan graph (module docstring).

    Args:
        check: raises when a node of the graph died (`orchestrator.Graph.check`).
        wall_timeout_s: wall-clock seconds one trial may take before the session gives up on it
            (a graph far slower than its real-time factor).
    """

    def __init__(self, check: Callable[[], None], wall_timeout_s: float = 600.0) -> None:
        self.client = GraphClient("usscan_scan", check, executor="events")  # ~150 messages a second
        self.graph: Graph | None = None  # the running graph (its processes), when `graph.scan_graph` started it
        self.wall_timeout_s = wall_timeout_s
        self.lock = threading.Lock()
        self.navigator: dict[str, str] = {}
        self.controller: dict[str, str] = {}
        self.features_seen = 0
        self.moments_seen = 0  # /us/confidence_moment messages so far
        self.method_loaded: tuple[str, str] | None = None
        self._record: ScanRecord | None = None
        self.last_record: ScanRecord | None = None  # the record of the last trial (its raw series)
        self._ground_truth: list[tuple[float, np.ndarray]] = []  # (image stamp, seroma in probe)
        self._masks: list[tuple[float, bool]] = []  # (image stamp, visible)
        self._pose: tuple[float, Pose] | None = None
        self.pose_s = -1.0  # stamp of the newest /probe/pose (s)
        self.pose_log: list[tuple[float, np.ndarray]] | None = None  # a list: every /probe/pose (t, position)
        self.paused_s = -1.0  # stamp of the newest /sim/paused (s): the sim holds still there, the loop done
        self.pauses = 0  # /sim/paused messages so far
        self._last_stamp: float | None = None  # image stamp of the last latency taken
        self.desired_force_n = 5.0  # the controller's F_d and hard limit (N), `read_controller_limits`
        self.hard_limit_n = 20.0
        c = self.client
        c.watch(DiagnosticStatus, "/scan/status", qos.RELIABLE, self._on_status)
        c.watch(Float64MultiArray, state_log.TOPIC, state_log.QOS, self._on_state_log)
        c.watch(Float32MultiArray, "/us/features", qos.RELIABLE, self._on_features)
        c.watch(Float32MultiArray, "/scan/alpha", qos.RELIABLE, self._on_alpha)
        c.watch(Float32MultiArray, "/us/confidence_moment", qos.RELIABLE, self._on_moment)
        c.watch(PointStamped, "/sim/ground_truth/seroma", qos.RELIABLE, self._on_seroma)
        c.watch(Image, "/sim/ground_truth/mask", qos.RELIABLE, self._on_mask)
        c.watch(Header, "/sim/paused", qos.RELIABLE, self._on_paused)

    # ------------------------------------------------------------------ topics
    @property
    def sim_s(self) -> float:
        """The sim time (s) of the newest state sample (/sim/state_log; /clock is not watched)."""
        return max(0.0, self.pose_s)

    @property
    def probe_pose(self) -> Pose | None:
        """The newest state sample's probe pose (world), None before the first."""
        return None if self._pose is None else self._pose[1]

    @property
    def record(self) -> ScanRecord | None:
        """The running scan's record (None between scans)."""
        return self._record

    def _on_status(self, msg: DiagnosticStatus) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        if msg.name == CONTROLLER:
            self.controller = values
            record = self._record
            if record is not None and values.get("fault") == "force_limit":
                record.force_limit_fault = True
        elif msg.name == NAVIGATOR:
            self.navigator = values
            record = self._record
            if record is not None:
                record.note_navigator(values, self.sim_s)
            if record is not None and values.get("state") == "scanning":
                stamp, latency = float(values.get("image_stamp_s", "nan")), float(values.get("image_latency_s", "nan"))
                if np.isfinite(stamp) and stamp != self._last_stamp:
                    self._last_stamp = stamp
                    record.latencies_s.append(latency)
                    record.compute_s.append(float(values.get("compute_s", "nan") or "nan"))

    def _on_paused(self, msg: Header) -> None:
        self.paused_s = _seconds(msg.stamp)
        self.pauses += 1

    def _on_state_log(self, msg: Float64MultiArray) -> None:
        try:
            rows = state_log.state_log_rows(msg)
        except ValueError as exc:
            print(f"usscan: ignored a /sim/state_log message: {exc}", file=sys.stderr)
            return
        if not len(rows):
            return
        t, positions, wrenches = rows[:, 0], rows[:, 1:4], rows[:, 8:14]
        rotations = Rotation.from_quat(rows[:, 4:8]).as_matrix()
        self._pose = (float(t[-1]), Pose(positions[-1], rotations[-1]))
        for stamp in t:  # the newest sample's time, monotone, unless the sim's clock went back (a restarted sim, a clock step)
            self.pose_s = stamp if stamp < self.pose_s - CLOCK_BACK_S else max(self.pose_s, stamp)
        if self.pose_log is not None:
            self.pose_log.extend(zip(t.tolist(), positions))
        record = self._record
        if record is not None:
            record.pose_t.extend(t.tolist())
            record.positions.extend(positions)
            record.wrench_t.extend(t.tolist())
            record.wrenches.extend(wrenches)
            record.wrench_rotations.extend(rotations)

    def _on_features(self, msg: Float32MultiArray) -> None:
        self.features_seen += 1
        record = self._record
        if record is None:
            return
        stamp = image_stamp_ns(msg)  # at the time of its image, when the features name it (else as they come)
        t = self.sim_s if stamp is None else ns_to_s(stamp)
        if stamp is None or t > record.start_s + 1e-6:  # the image at the start may come before or after it
            record.features_t.append(t)
            record.features.append(np.array(msg.data, float))

    def _on_moment(self, _msg: Float32MultiArray) -> None:
        self.moments_seen += 1

    def _on_alpha(self, msg: Float32MultiArray) -> None:
        record = self._record
        if record is not None and len(msg.data):
            record.alpha_t.append(self.sim_s)
            record.alpha.append(float(np.mean(msg.data)))

    def _on_seroma(self, msg: PointStamped) -> None:
        with self.lock:
            self._ground_truth.append((_seconds(msg.header.stamp), np.array([msg.point.x, msg.point.y, msg.point.z])))
            del self._ground_truth[:-100]

    def _on_mask(self, msg: Image) -> None:
        visible = bool(np.asarray(msg.data, dtype=np.uint8).any())  # (a Python any() over the bytes: ~1 ms)
        with self.lock:
            self._masks.append((_seconds(msg.header.stamp), bool(visible)))
            del self._masks[:-100]

    # ------------------------------------------------------------------ waits
    def wait_ready(self, timeout_s: float = STARTUP_TIMEOUT_S) -> None:
        """Wait until the sim steps, both perception nodes and both statuses publish and the services are up;
        then read the controller's set force and limit."""
        c = self.client
        c.wait(lambda: self.sim_s > 0, "/probe/pose from the sim", timeout_s)
        c.wait(lambda: self.features_seen > 0, "/us/features from the segmentation node", timeout_s)
        c.wait(lambda: self.moments_seen > 0, "/us/confidence_moment from the confidence node", timeout_s)
        c.wait(lambda: bool(self.controller), "/scan/status from the admittance controller", timeout_s)
        c.wait(lambda: bool(self.navigator), "/scan/status from the navigator", timeout_s)
        # a restarted navigator must see the controller's mode services before a start (else it
        # cannot switch the controller to tracking; seen in CI over UDP discovery)
        c.wait(lambda: self.navigator.get("controller_ready", "true") == "true",
               "the navigator to see the controller's mode services", timeout_s)
        for service in ("/sim/reset", "/admittance/reset", "/scan/start", "/scan/stop", f"/{NAVIGATOR}/reset"):
            c.wait(c.client(Trigger, service).service_is_ready, f"the service {service}", timeout_s)
        self.read_controller_limits()

    def forget(self, sim: bool = False) -> None:
        """Forget what the nodes said, so `wait_ready` waits for them again (nodes were restarted).

        Args:
            sim: the sim was restarted too: its clock starts again, so forget its time as well.
        """
        self.features_seen = self.moments_seen = 0
        self.controller, self.navigator = {}, {}
        self.method_loaded = None
        if sim:
            self.pose_s = self.paused_s = -1.0
            self._pose = None
            with self.lock:
                self._ground_truth.clear()
                self._masks.clear()

    def _wait_sim(self, until_s: float, what: str) -> None:
        self.client.wait(lambda: self.sim_s >= until_s, what, self.wall_timeout_s)

    # ------------------------------------------------------------------ one trial
    def prepare(self, index: int, method: str, model: str) -> tuple[str, float]:
        """Navigator idle with ``method`` / ``model``, the sim at placement ``index`` after ``SETTLE_S``, paused.

        Args:
            index: the placement's index in the sim's scenario file.
            method: the navigation method.
            model: its model file ('' for the servo).

        Returns:
            The sim's reset message and the contact force (N) at the end of the settling.

        Raises:
            GraphError: a service refused or never answered, or the sim did not run.
        """
        c, t = self.client, SERVICE_TIMEOUT_S
        c.trigger(f"/{NAVIGATOR}/reset", t, RESEND_S)
        if self.method_loaded != (method, model):
            self._set_atomically(f"/{NAVIGATOR}", {"method": method, "model_path": model})
            self.method_loaded = (method, model)
        c.trigger("/admittance/set_mode/hold", t, RESEND_S)
        # the sim holds still and the controller has answered its last state: nothing is in flight,
        # so the reset controller's first state sample is the placement's first
        held = self._pause(lambda: c.set_parameters("/sim", {"scenario_index": index, "pause_at_s": 0.0,
                                                              "image_start_s": SETTLE_S - IMAGE_LEAD_S}, t),
                           self.pose_s, "the sim to hold still")
        c.trigger("/admittance/reset", t, RESEND_S)
        outcome: list[tuple[bool, str]] = []
        # the reset publishes the start state once (the sim holds still at t = 0): its stamp is t = 0
        reset_at = self._pause(lambda: outcome.append(c.trigger("/sim/reset", t)), held + 1e-6,
                               "the start state of the placement")
        ok, message = outcome[0]
        if not ok:
            raise GraphError(f"/sim/reset refused placement {index}: {message}")
        self._pause(lambda: c.set_parameters("/sim", {"pause_at_s": SETTLE_S}, t), reset_at + SETTLE_S - 1e-4,
                    "the contact to settle")
        # the navigator has decided on the last image before the pause (a start then uses its pose)
        c.wait(lambda: self._navigator_time() >= reset_at + SETTLE_S - 1e-4, "the navigator at the pause",
               self.wall_timeout_s)
        return message, self._contact_force()

    def _pause(self, request: Callable[[], object], at_least_s: float, what: str) -> float:
        """Make ``request`` (after it the sim holds still) and wait for the /sim/paused it brings, at
        ``at_least_s`` or later (s); returns its time (s): the sim and the control loop are there."""
        before = self.pauses
        request()
        # the sim sends its state log up to the pause before /sim/paused, on another connection
        self.client.wait(lambda: self.pauses > before and self.paused_s >= at_least_s and self.pose_s >= self.paused_s,
                         what, self.wall_timeout_s)
        return self.paused_s

    @property
    def navigator_time_s(self) -> float:
        """The sim time (s) of the navigator's newest status (its ``time_s``; NaN before one)."""
        return self._navigator_time()

    def _navigator_time(self) -> float:
        try:
            return float(self.navigator.get("time_s", "nan"))
        except ValueError:
            return float("nan")

    def start(self) -> tuple[bool, str]:
        """``/scan/start`` while the sim holds still; once the controller tracks, the sim runs on.

        Returns:
            The navigator's (success, message).
        """
        c, t = self.client, SERVICE_TIMEOUT_S
        ok, message = c.trigger("/scan/start", t)
        if ok:
            c.wait(lambda: self._controller_mode() == "tracking", "the controller to track", t)
        c.set_parameters("/sim", {"pause_at_s": -1.0}, t)
        return ok, message

    def _set_atomically(self, node: str, values: dict) -> None:
        """Set parameters of ``node`` together (the navigator checks the method with its model file)."""
        request = SetParametersAtomically.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                              for k, v in values.items()])
        result = self.client.call(SetParametersAtomically, f"{node}/set_parameters_atomically", request,
                                  SERVICE_TIMEOUT_S, RESEND_S).result
        if not result.successful:
            raise GraphError(f"{node} refused {values}: {result.reason}")

    def _contact_force(self) -> float:
        try:
            return float(self.controller.get("contact_force_n", "nan"))
        except ValueError:
            return float("nan")

    def _controller_parameters(self, names: list[str]) -> list:
        """The controller's parameter values (rcl_interfaces ParameterValue) of ``names``."""
        return list(self.client.call(GetParameters, "/admittance/get_parameters", GetParameters.Request(names=names),
                                     SERVICE_TIMEOUT_S, RESEND_S).values)

    def _controller_mode(self) -> str:
        values = self._controller_parameters(["mode"])
        return values[0].string_value if values else ""

    def scan(self, index: int, scenario: str, method: str, model: str,
             on_state: Callable[[str], None] = lambda _s: None,
             end_when: Callable[[], str] = lambda: "", hold_after: bool = False) -> ScanOutcome:
        """One trial of placement ``index`` with ``method`` (module docstring).

        Args:
            index: the placement's index in the sim's scenario file.
            scenario: its name.
            method: the navigation method.
            model: its model file ('' for the servo).
            on_state: called with a short state text as the scan goes on.
            end_when: polled as the scan goes on; a reason ('' = none) ends the trial as failed with it,
                without asking the navigator (a fault took it away: `fault_trials`).
            hold_after: once the navigator has ended the scan, hold the sim still (step 4 of the module
                docstring); the next `scan` runs it on.

        Returns:
            The trial's outcome.

        Raises:
            GraphError: a service refused or never answered.
        """
        c, t = self.client, SERVICE_TIMEOUT_S
        on_state("reset")
        wall0 = time.monotonic()
        _, settled_force = self.prepare(index, method, model)
        record = ScanRecord(start_s=self.pose_s, hard_limit_n=self.hard_limit_n, settled_force_n=settled_force)
        self._last_stamp = None
        self._record = record
        ok, message = self.start()
        if not ok:
            self._record = None
            record.end_s, record.state, record.reason = record.start_s, "failed", f"not started: {message}"
            return judge(scenario, method, record, index)
        started_at = record.start_s
        deadline_s = started_at + TIME_LIMIT_S + STOP_MARGIN_S

        ended: list[str] = []

        def finished() -> bool:
            s = self.navigator
            on_state(f"{s.get('stage') or s.get('state', '?')} {self.sim_s - started_at:4.1f} s")
            ended.extend(r for r in (end_when(),) if r)
            return bool(ended) or record.end_status is not None or self.sim_s > deadline_s

        c.wait(finished, "the scan to end", self.wall_timeout_s + TIME_LIMIT_S / 0.05)
        if ended:
            return self._ended(record, ended[0], index, scenario, method, wall0)
        if record.end_status is None:
            c.trigger("/scan/stop", t)
            c.wait(lambda: record.end_status is not None, "the navigator to stop", t)
        if hold_after:
            c.set_parameters("/sim", {"pause_at_s": 0.0}, t)
        status = record.end_status  # the first final status: later ones repeat it at later images
        end_s = float(status.get("time_s", self.sim_s))  # the sim time of the decision that ended the scan
        record.end_s = end_s
        record.state, record.reason = status.get("state", "failed"), status.get("reason", "none")
        record.side = float(status.get("side", 0.0) or 0.0)
        record.force_setpoint_n = float(self.controller.get("force_setpoint_n", "nan"))
        c.wait(lambda: self._truth_after(end_s - 1e-6) is not None, "the ground truth of the final image", t)
        record.seroma_probe_m, record.visible = self._truth_after(end_s - 1e-6)
        return self._finish(record, index, scenario, method, wall0)

    def _ended(self, record: ScanRecord, reason: str, index: int, scenario: str, method: str,
               wall0: float) -> ScanOutcome:
        """The trial ended by ``end_when``: failed with its reason, judged on the ground truth it has."""
        record.end_s = self.sim_s
        record.state, record.reason = "failed", reason
        record.force_setpoint_n = float(self.controller.get("force_setpoint_n", "nan") or "nan")
        truth = self._truth_after(record.end_s - 1.0)
        if truth is not None:
            record.seroma_probe_m, record.visible = truth
        return self._finish(record, index, scenario, method, wall0)

    def _finish(self, record: ScanRecord, index: int, scenario: str, method: str, wall0: float) -> ScanOutcome:
        """Close the trial's record (its wall time; the last record from now on) and judge it."""
        record.wall_s = time.monotonic() - wall0
        self._record = None
        self.last_record = record
        return judge(scenario, method, record, index)

    def read_controller_limits(self) -> None:
        """Read the controller's set force and hard limit (its parameters)."""
        values = self._controller_parameters(["force.desired_n", "force.hard_limit_n"])
        self.desired_force_n, self.hard_limit_n = (float(v.double_value) for v in values)

    def _truth_after(self, end_s: float) -> tuple[np.ndarray, bool] | None:
        with self.lock:
            seroma = next((p for s, p in self._ground_truth if s >= end_s), None)
            visible = next((v for s, v in self._masks if s >= end_s), None)
        return None if seroma is None or visible is None else (seroma, visible)

    def close(self) -> None:
        """Shut the client down."""
        self.client.close()

    def __enter__(self) -> ScanSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
