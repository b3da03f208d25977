"""``promp_navigator``: the thin rclpy wrapper around the navigation cores (`us_promp_core.navigation`).

Runs one `PrompNavigator` (iProMP / interval iProMP, from a model file of either class) or the
`VisualServo` baseline, by the ``method`` parameter; every decision is the core's
(docs/navigation.md). The node converts messages, owns the parameters, switches the admittance
controller's mode and republishes the target often enough for the controller's watchdog.

Subscribes: ``/us/features`` (std_msgs/Float32MultiArray, labelled area_m2, centroid_lateral_m,
centroid_depth_m, visible), ``/us/confidence_moment`` (labelled moment, moment_normalised,
mean_confidence and, when present, uncoupled_left, uncoupled_right), ``/probe/pose`` (geometry_msgs/PoseStamped, ``world``, newest only),
``/scan/status`` (the controller's fault and mode, by ``controller_status_name``), ``/us/mask`` (only its
header: the stamp of the image the next features come from: their age for the staleness rule, and the latency;
not with the lockstep, where the features carry their image's stamp).
Publishes: ``/scan/target_pose`` (geometry_msgs/PoseStamped, ``world``) at each new image and every
``1 / publish_rate_hz`` s of the node clock (sim time in simulation) while the core has a target;
``/scan/predicted_path`` (nav_msgs/Path, ``world``) and ``/scan/alpha`` (Float32MultiArray labelled
with the model's dim names; empty for the iProMP and the servo) at each new image;
``/scan/status`` (diagnostic_msgs/DiagnosticStatus: name = the node name, message = the state,
values = the core's `NavigatorOutput.status_values` (state, reason, stage, centred, detail,
latency_s, compute_s, phase, side, ...) plus method, image_latency_s (the stamp of the image to the
publication of the target conditioned on it: its age on the node clock when its features came plus
the wall time the node took to publish the target, since the node clock stands still while this
node computes; with the lockstep, to the target's stamp, when it takes effect: ``lockstep_latency_s``),
image_stamp_s) with every target.
Services: ``/scan/start``, ``/scan/stop`` (std_srvs/Trigger): start a scan from the current probe pose
(the controller is switched to tracking), stop it (failed: stopped); the controller goes to hold
when a scan ends; ``~/reset`` (std_srvs/Trigger): back to idle, no target. ``method`` and
``model_path`` (set them together: ``set_parameters_atomically``) and ``timeout_s`` may change while
no scan runs (the core is rebuilt).
Lockstep (``lockstep: true``, the sim's lockstep, `us_common.ros.frame_done`): the node also
subscribes ``/sim/frame_done`` and decides once per image, when every node of ``lockstep_inputs``
(segmentation, confidence) is done with it, on the newest features and moment (stamped with the
image's time) and the probe pose of the image's time (the newest at or before it); the target is
stamped ``lockstep_latency_s`` after the image (the controller applies it then; the sim does not
send the next image before this node is done), then ``/sim/frame_done`` for that image.
Between images it only republishes the target when no image has come for ``STALLED_S`` (a broken
perception: the core's staleness rules then apply), every ``1 / publish_rate_hz`` s, so the run
depends on sim time alone. Its clock is then the /probe/pose stamps (the state samples' time, as
the controller's): it needs no /clock (run it with ``use_sim_time: false``, 250 callbacks a second
fewer), and the republishing is driven by the poses, not by a timer.
Bad messages (labels that do not match, NaN, a zero quaternion) are logged (throttled) and
ignored; the node never dies of an input.
"""
from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray, Header
from std_srvs.srv import Trigger

from us_common.parameters import ParameterError, ParameterSpec
from us_common.ros import frame_done, qos
from us_common.ros.conversions import fill_pose, image_stamp_ns, labelled_array, ns_to_s, pose_from_msg, set_stamp
from us_common.ros.node_main import guarded, node_main, quiet_shutdown
from us_common.ros.parameters import NodeParameters
from us_promp_core import IntervalIProMP, IProMP, load_model
from us_promp_core.navigation import (Confidence, Features, MachineConfig, NavigatorConfig, NavigatorOutput,
                                      ProbeState, PrompNavigator, ScanMachine, ScanState, ServoConfig, VisualServo)

NODE_NAME = "navigator"
THROTTLE_S = 1.0
WORLD_FRAMES = ("world", "panda_link0")
METHODS = ("iprompt", "interval", "servo")
MODEL_CLASS = {"iprompt": IProMP, "interval": IntervalIProMP}
FEATURE_LABELS = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "visible")
MOMENT_LABELS = ("moment", "moment_normalised", "mean_confidence")
CONTACT_LABELS = ("uncoupled_left", "uncoupled_right")  # optional: older publishers (and bags) lack them
#: parameters whose change rebuilds the core
REBUILD = ("method", "model_path", "timeout_s", "stale_timeout_s", "controller_timeout_s")
NEWEST_RELIABLE = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
STALLED_S = 0.1  # lockstep: no image for this long (node clock) -> the core steps again without one
FUTURE_FRAME_S = 1.0  # lockstep: a /sim/frame_done stamped this far after the node's clock is refused

SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("method", "servo", "navigation method: iprompt or interval (the model file model_path) or "
                  "servo (no model)", choices=METHODS, dynamic=True),
    ParameterSpec("model_path", "", "model file (us_promp_core.load_model) of the iprompt / interval method",
                  dynamic=True),
    ParameterSpec("publish_rate_hz", 20.0, "rate of /scan/target_pose and /scan/status between images (node "
                  "clock); at least 10: the admittance watchdog stops the arm after 0.2 s", "Hz", 10.0, 200.0),
    ParameterSpec("timeout_s", 60.0, "a scan that has not centred after this long fails (timeout)", "s",
                  1.0, 3600.0, dynamic=True),
    ParameterSpec("stale_timeout_s", 10.0, "perception stale (no valid features, confidence or pose within 0.2 s) "
                  "this long without a break fails the scan (stale)", "s", 0.5, 3600.0, dynamic=True),
    ParameterSpec("controller_timeout_s", 2.0, "no controller /scan/status this long fails the scan (fault)", "s",
                  0.2, 60.0, dynamic=True),
    ParameterSpec("controller_status_name", "admittance", "name of the controller's /scan/status messages"),
    ParameterSpec("set_controller_mode", True, "switch the controller: tracking_service at the start of a scan, "
                  "hold_service at its end"),
    ParameterSpec("tracking_service", "/admittance/set_mode/tracking",
                  "std_srvs/Trigger that makes the controller follow /scan/target_pose"),
    ParameterSpec("hold_service", "/admittance/set_mode/hold", "std_srvs/Trigger that makes the controller hold"),
    ParameterSpec("lockstep", False, "decide once per image when every lockstep_inputs node is done with it, then "
                  "publish /sim/frame_done (the sim's lockstep)"),
    ParameterSpec("lockstep_inputs", "segmentation,confidence", "comma-separated nodes whose /sim/frame_done "
                  "completes an image (lockstep)"),
    ParameterSpec("lockstep_lagged_inputs", "", "comma-separated lockstep_inputs whose answer only a later image "
                  "uses (confidence: an image takes an earlier image's moment): an image waits for their done with the "
                  "image before it, so they have two image periods to answer, and takes the moment of the image two "
                  "before (lockstep; '' = none)"),
    ParameterSpec("lockstep_latency_s", 1.0 / 30.0, "lockstep: a target takes effect this long after its image "
                  "(its stamp); at least the sim's image period", "s", 0.0, 1.0),
)
MOMENT_HISTORY = 8  # lockstep: /us/confidence_moment messages kept to pick the one an image decides on
IMAGE_HISTORY = 8  # lockstep: image stamps kept to tell which image comes after a lagged input's done
POSE_HISTORY = 64  # lockstep: /probe/pose samples kept to find the one of an image's time (0.25 s at 250 Hz)
POSE_HISTORY_QOS = QoSProfile(depth=POSE_HISTORY, reliability=ReliabilityPolicy.RELIABLE)  # none dropped


def labelled_values(msg: Float32MultiArray, names: Sequence[str]) -> list[float]:
    """The values of ``names`` from a labelled Float32MultiArray (an unlabelled one in ``names``' order).

    Raises:
        ValueError: a name is missing, the labels do not match the values, or a value is not finite.
    """
    data = [float(v) for v in msg.data]
    labels = msg.layout.dim[0].label.split(",") if msg.layout.dim and msg.layout.dim[0].label else []
    if not labels:
        if len(data) != len(names):
            raise ValueError(f"unlabelled array of {len(data)} values, expected {len(names)} ({', '.join(names)})")
        labels = list(names)
    if len(labels) != len(data):
        raise ValueError(f"{len(labels)} labels for {len(data)} values")
    missing = [n for n in names if n not in labels]
    if missing:
        raise ValueError(f"no {', '.join(missing)} among the labels {labels}")
    values = [data[labels.index(n)] for n in names]
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"non-finite values {values}")
    return values


def names_list(text: str) -> tuple[str, ...]:
    """The names of a comma-separated parameter value (blanks dropped)."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


def confidence_from_msg(msg: Float32MultiArray, stamp_s: float) -> Confidence:
    """The core's `Confidence` of a /us/confidence_moment message, stamped ``stamp_s``.

    The contact labels are optional (older publishers and bags lack them: no edge lost).

    Raises:
        ValueError: a missing moment label, non-finite values, or an uncoupled share outside [0, 1].
    """
    _, normalised, mean = labelled_values(msg, MOMENT_LABELS)
    label = msg.layout.dim[0].label if msg.layout.dim else ""
    left, right = labelled_values(msg, CONTACT_LABELS) if set(CONTACT_LABELS) <= set(label.split(",")) else (0.0, 0.0)
    if not (0.0 <= left <= 1.0 and 0.0 <= right <= 1.0):
        raise ValueError(f"uncoupled shares {left}, {right} outside [0, 1]")
    return Confidence(stamp_s, normalised, mean, left, right)


def make_core(values: dict[str, Any]) -> ScanMachine:
    """The navigation core the parameter values select.

    Raises:
        ParameterError: no model file for a learned method, a file that does not load, or a model
            of the other class than ``method`` names.
    """
    method = values["method"]
    machine = MachineConfig(timeout_s=values["timeout_s"], stale_timeout_s=values["stale_timeout_s"],
                            controller_timeout_s=values["controller_timeout_s"])
    if method == "servo":
        return VisualServo(ServoConfig(machine=machine))
    path = values["model_path"]
    if not path:
        raise ParameterError("model_path", f"method '{method}' needs a model file")
    try:
        model = load_model(path)
    except (OSError, ValueError) as exc:
        raise ParameterError("model_path", f"cannot load {path}: {exc}") from None
    if type(model) is not MODEL_CLASS[method]:
        raise ParameterError("model_path", f"{path} holds a {type(model).__name__}, method '{method}' needs a "
                             f"{MODEL_CLASS[method].__name__}")
    try:
        return PrompNavigator(model, NavigatorConfig(machine=machine))
    except ValueError as exc:
        raise ParameterError("model_path", f"{path}: {exc}") from None


class NavigatorNode(Node):
    """Owns the core, the parameters, the subscriptions, the publishers and the mode switching."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.parameters = NodeParameters(self, SPECS, validate=self._validate, apply=self._apply)
        values = self.parameters.values
        self.core = make_core(values)
        self.method = values["method"]
        self._alpha_labels: tuple[str, ...] = self._dim_names()
        self._last: NavigatorOutput | None = None
        self._state = ScanState.IDLE
        self._image_stamp: float | None = None  # the newest /us/mask stamp (s)
        self._image_latency = float("nan")
        self._arrived = time.monotonic()  # free-running: wall time the newest features came (s)
        self._used_image_stamp = float("nan")
        self._lockstep = bool(values["lockstep"])
        self._inputs = names_list(values["lockstep_inputs"])
        self._lagged = frozenset(names_list(values["lockstep_lagged_inputs"]))
        self._inputs_done = {name: -1 for name in self._inputs}  # lockstep: newest done stamp (ns) per input
        self._images_ns: deque[int] = deque(maxlen=IMAGE_HISTORY)  # lockstep: image stamps the on-time inputs named
        self._decided_ns: deque[int] = deque(maxlen=2)  # lockstep: the last two images decided on (ns)
        self._frame_ns = -1  # lockstep: the stamp of the last image decided on (ns)
        self._due_ns = -1  # lockstep: the stamp of the image every input is done with (ns), decided once posed
        # lockstep: the newest features and the last moments, each with the stamp (ns) of its image (None:
        # an unstamped publisher, taken as of the next decision)
        self._pending_features: tuple[int | None, Features] | None = None
        self._moments: deque[tuple[int | None, Confidence]] = deque(maxlen=MOMENT_HISTORY)
        self._features_stamped = False  # the newest /us/features named its image (then each image waits for its own)
        self._poses: deque[ProbeState] = deque(maxlen=POSE_HISTORY)  # lockstep: by stamp
        self._latency_ns = round(values["lockstep_latency_s"] * 1e9)
        self._period_s = 1.0 / values["publish_rate_hz"]
        self._stalled_at: float | None = None  # lockstep: when the core last stepped without an image (s)

        self.target_pub = self.create_publisher(PoseStamped, "/scan/target_pose", qos.RELIABLE)
        self.path_pub = self.create_publisher(Path, "/scan/predicted_path", qos.RELIABLE)
        self.alpha_pub = self.create_publisher(Float32MultiArray, "/scan/alpha", qos.RELIABLE)
        self.status_pub = self.create_publisher(DiagnosticStatus, "/scan/status", qos.RELIABLE)
        if not self._lockstep:  # (with the lockstep the features name their image themselves)
            self.create_subscription(Image, "/us/mask", self._on_mask, qos.SENSOR)
        self.create_subscription(Float32MultiArray, "/us/features", self._on_features, qos.RELIABLE)
        self.create_subscription(Float32MultiArray, "/us/confidence_moment", self._on_confidence, qos.RELIABLE)
        self.create_subscription(PoseStamped, "/probe/pose", self._on_pose,
                                 POSE_HISTORY_QOS if self._lockstep else NEWEST_RELIABLE)
        self.create_subscription(DiagnosticStatus, "/scan/status", self._on_status, qos.RELIABLE)
        self._done = frame_done.FrameDone(self, self._lockstep)
        if self._lockstep:
            self.create_subscription(Header, frame_done.TOPIC, self._on_frame_done, frame_done.QOS)
        self.create_service(Trigger, "/scan/start", self._on_start)
        self.create_service(Trigger, "/scan/stop", self._on_stop)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.tracking_client = self.create_client(Trigger, values["tracking_service"])
        self.hold_client = self.create_client(Trigger, values["hold_service"])
        if not self._lockstep:
            self.timer = self.create_timer(self._period_s, self._on_timer)
        self.get_logger().info(f"method {self.method}" + (f", model {values['model_path']}" if self.method != "servo"
                                                          else "") +
                               f"; target at {values['publish_rate_hz']:g} Hz")

    # ------------------------------------------------------------------ parameters
    def _validate(self, values: dict[str, Any]) -> None:
        inputs, lagged = names_list(values["lockstep_inputs"]), names_list(values["lockstep_lagged_inputs"])
        if not set(lagged) <= set(inputs):
            raise ParameterError("lockstep_lagged_inputs", f"{sorted(set(lagged) - set(inputs))} not among "
                                 f"lockstep_inputs {list(inputs)}")
        if inputs and set(inputs) <= set(lagged):
            raise ParameterError("lockstep_lagged_inputs", "at least one of lockstep_inputs must answer each image "
                                 "on time (it names the images)")
        if getattr(self, "core", None) is None:
            return  # start-up: the constructor builds the core (and reports what is wrong)
        changing = [n for n in REBUILD if values[n] != self.parameters.values[n]]
        if changing and self.core.state is ScanState.SCANNING:
            raise ParameterError(changing[0], "cannot change the method, the model or the timeout while a scan runs "
                                 "(/scan/stop first)")
        if changing:
            make_core(values)  # reads the file: refuses one that does not load

    def _apply(self, changes: dict[str, Any]) -> None:
        if set(REBUILD) & set(changes):
            self.core = make_core(self.parameters.values)
            self.method = self.parameters.values["method"]
            self._alpha_labels = self._dim_names()
            self._last, self._state = None, ScanState.IDLE
            self.get_logger().info(f"method -> {self.method} {self.parameters.values['model_path']}".rstrip())

    def _dim_names(self) -> tuple[str, ...]:
        model = getattr(self.core, "model", None)
        return tuple(model.dim_names) if model is not None else ()

    # ------------------------------------------------------------------ inputs
    def _clock_s(self) -> float:
        """The node's time (s): lockstep, the newest /probe/pose stamp (0 before the first); else the ROS clock."""
        if self._lockstep:
            return self._poses[-1].stamp_s if self._poses else 0.0
        return ns_to_s(self.get_clock().now().nanoseconds)

    def _now(self) -> float:
        """The time decisions are made at (s): lockstep, the image last decided on; else the clock."""
        if self._lockstep and self._frame_ns >= 0:
            return ns_to_s(self._frame_ns)
        return self._clock_s()

    def _error(self, text: str) -> None:
        self.get_logger().error(text, throttle_duration_sec=THROTTLE_S)

    def _on_mask(self, msg: Image) -> None:
        self._image_stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def _on_features(self, msg: Float32MultiArray) -> None:
        try:
            area, lateral, depth, visible = labelled_values(msg, FEATURE_LABELS)
        except ValueError as exc:
            self._error(f"ignored /us/features: {exc}")
            return
        if self._lockstep:
            stamp = image_stamp_ns(msg)
            self._features_stamped = stamp is not None
            self._pending_features = (stamp, Features(math.nan, area, lateral, depth, visible > 0.5))
            self._decide_when_posed()  # the image's done may have come first (another connection)
            return
        now = self._now()
        # the features are as old as their image (the newest /us/mask's stamp, sent with them): a late
        # image (a slow or delayed link) is stale by its age, not fresh by its arrival
        stamp = now if self._image_stamp is None else min(now, self._image_stamp)
        self.core.observe_features(Features(stamp, area, lateral, depth, visible > 0.5))
        self._arrived = time.monotonic()
        self._cycle(now, new_image=True, image_stamp=self._image_stamp)

    def _on_confidence(self, msg: Float32MultiArray) -> None:
        try:
            confidence = confidence_from_msg(msg, math.nan if self._lockstep else self._now())
        except ValueError as exc:
            self._error(f"ignored /us/confidence_moment: {exc}")
            return
        if self._lockstep:
            self._moments.append((image_stamp_ns(msg), confidence))
            return
        self.core.observe_confidence(confidence)

    def _on_frame_done(self, msg: Header) -> None:
        """Lockstep: decide on an image once every input node is done with it, then say so."""
        if msg.frame_id not in self._inputs_done:
            return
        stamp_ns = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
        ahead_s = ns_to_s(stamp_ns) - self._clock_s()
        if ahead_s > FUTURE_FRAME_S:  # kept, it would hold back every decision until the clock got there
            self._error(f"ignored /sim/frame_done from '{msg.frame_id}': stamped {ahead_s:.3g} s after the clock")
            return
        self._inputs_done[msg.frame_id] = max(self._inputs_done[msg.frame_id], stamp_ns)
        if msg.frame_id not in self._lagged and (not self._images_ns or stamp_ns > self._images_ns[-1]):
            self._images_ns.append(stamp_ns)
        complete = self._complete_ns()
        if complete > max(self._frame_ns, self._due_ns):
            self._due_ns = complete
            self._decide_when_posed()

    def _complete_ns(self) -> int:
        """Lockstep: the newest image every input is done with (ns); a lagged input counts as done with
        an image once it is done with the image before it."""
        complete = min(done for name, done in self._inputs_done.items() if name not in self._lagged)
        for name in self._lagged:
            done = self._inputs_done[name]
            complete = min(complete, next((ns for ns in self._images_ns if ns > done), done))
        return complete

    def _decide_when_posed(self) -> None:
        """Lockstep: decide on the due image once a /probe/pose of its time or later is in.

        The poses come on a connection of their own at 250 Hz: on a loaded machine this node can take
        the perception's answers before the pose of the image's time, and deciding on an older pose
        would make the run depend on the load.
        """
        due = self._due_ns
        if due <= self._frame_ns or not self._poses or self._poses[-1].stamp_s < ns_to_s(due) - 1e-9:
            return
        pending = self._pending_features
        if (self._features_stamped and (pending is None or pending[0] < due)
                and self._complete_ns() <= due):
            return  # the image's features are on their way (their topic is not the done's); none coming
            # for it (a dropped frame) shows when every input is done with a later image
        self._frame_ns = due
        now = ns_to_s(due)
        probe = next((p for p in reversed(self._poses) if p.stamp_s <= now + 1e-9), None)
        if probe is not None:
            self.core.observe_probe(probe)
        f = pending[1] if pending is not None and (pending[0] is None or pending[0] == due) else None
        if f is not None:
            self._pending_features = None
            self.core.observe_features(replace(f, stamp_s=now))
        else:  # a frame segmentation dropped (or, unstamped, its answer overtaken by its done)
            self._error(f"lockstep: decided on the image at {now:.3f} s without new features")
        c = self._moment_for(due)
        self._decided_ns.append(due)
        if c is not None:
            self.core.observe_confidence(c)
        self._cycle(now, new_image=True, image_stamp=now)
        done = Header()
        set_stamp(done, due)
        with quiet_shutdown(self.context):
            self._done.publish(done.stamp)

    def _settled_ns(self) -> int:
        """Lockstep: the newest image every input had been done with at the last decision (ns; -1: none).

        The last image decided on; with lagged inputs the one decided on before it (a lagged input need
        only be done with the image before the one decided on). Taken from the decisions, not from when
        the dones came, so it does not depend on the machine's speed.
        """
        decided = self._decided_ns
        if len(decided) < (2 if self._lagged else 1):
            return -1
        return decided[0] if self._lagged else decided[-1]

    def _moment_for(self, due_ns: int) -> Confidence | None:
        """Lockstep: the confidence moment an image decides on, stamped with its own image's time.

        The newest stamped moment of an image every input had been done with at the last decision
        (`_settled_ns`, always before ``due_ns``): a moment and the confidence node's done travel on two topics,
        so a moment may come after its done, while one whose done came before the last decision has had
        a whole round through the sim to arrive. That is the image before this one, or with the
        confidence node lagged (``lockstep_lagged_inputs``) the one before that. The confidence node maps every third
        image in the scan graph (`max_rate_hz`), so the moment is at most 0.1 s old (lagged, 0.13 s),
        within the 0.2 s staleness rule. An unstamped publisher's newest moment is taken as of this
        image, as it comes.
        """
        settled_ns = self._settled_ns()
        earlier = [(stamp, c) for stamp, c in self._moments if stamp is not None and stamp <= settled_ns]
        if earlier:
            stamp, c = max(earlier, key=lambda item: item[0])
            return replace(c, stamp_s=ns_to_s(stamp))
        unstamped = [c for stamp, c in self._moments if stamp is None]
        if unstamped:
            self._moments.clear()
            return replace(unstamped[-1], stamp_s=ns_to_s(due_ns))
        return None

    def _on_pose(self, msg: PoseStamped) -> None:
        if msg.header.frame_id not in WORLD_FRAMES:
            self._error(f"ignored /probe/pose in frame '{msg.header.frame_id}', need 'world'")
            return
        try:
            pose = pose_from_msg(msg.pose)
        except ValueError as exc:
            self._error(f"ignored /probe/pose: {exc}")
            return
        if self._lockstep:  # the frame's decision takes the pose of its time
            self._poses.append(ProbeState(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, pose))
            if self._frame_ns < 0:
                self.core.observe_probe(self._poses[-1])
            self._decide_when_posed()
            self._step_if_stalled()
            return
        self.core.observe_probe(ProbeState(self._now(), pose))

    def _on_status(self, msg: DiagnosticStatus) -> None:
        if msg.name != self.parameters.values["controller_status_name"]:
            return
        values = {kv.key: kv.value for kv in msg.values}
        self.core.observe_fault(values.get("fault", "none"), self._now(), values.get("mode"))

    # ------------------------------------------------------------------ services
    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        # lockstep: a scan starts at the image last decided on (decisions happen at image times; the
        # node's /clock may lag the sim by a few samples when the start comes)
        now = ns_to_s(self._frame_ns) if self._lockstep and self._frame_ns >= 0 else self._now()
        why = self.core.start(now)
        if why is not None:
            response.success, response.message = False, f"not started: {why}"
            return response
        self._image_latency = float("nan")
        self._cycle(now, new_image=False)
        self._request_mode(self.tracking_client, "tracking")
        response.success, response.message = True, f"scanning ({self.method})"
        self.get_logger().info(response.message)
        return response

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        scanning = self.core.state is ScanState.SCANNING
        self.core.stop(self._now())
        self._cycle(self._now(), new_image=False)
        response.success = True
        response.message = "stopped" if scanning else f"no scan running ({self.core.state.value})"
        return response

    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.core.state is ScanState.SCANNING:
            self.core.stop(self._now())
            self._request_mode(self.hold_client, "hold")
        self.core.reset()
        self._last, self._state = None, ScanState.IDLE
        self._publish_status(self.core.step(self._now()), self._now())
        response.success, response.message = True, "idle"
        return response

    def _controller_ready(self) -> bool:
        """True when the controller's mode services are discovered (or the node does not switch modes):
        a /scan/start now can put the controller in tracking."""
        return not self.parameters.values["set_controller_mode"] or (
            self.tracking_client.service_is_ready() and self.hold_client.service_is_ready())

    def _request_mode(self, client, mode: str) -> None:
        if not self.parameters.values["set_controller_mode"]:
            return
        if not client.service_is_ready():
            self._error(f"the controller's {client.srv_name} is not available: it stays in its mode")
            return
        future = client.call_async(Trigger.Request())

        def done(f) -> None:
            try:
                result = f.result()
            except Exception as exc:  # noqa: BLE001 - a failed call is a refusal
                result = Trigger.Response(success=False, message=repr(exc))
            if result is None or not result.success:
                self.get_logger().error(f"{client.srv_name} failed: {getattr(result, 'message', 'no answer')}")
                if mode == "tracking":
                    self.core.stop(self._now())

        future.add_done_callback(guarded(self, done))  # an executor task: one that raises kills the process

    # ------------------------------------------------------------------ the cycle
    def _on_timer(self) -> None:
        self._cycle(self._now(), new_image=False)

    def _step_if_stalled(self) -> None:
        """Lockstep, at each pose: step the core without an image when none has come for ``STALLED_S``,
        every ``1 / publish_rate_hz`` s of pose time (the images drive every other decision)."""
        clock = self._clock_s()
        if self._frame_ns >= 0 and clock - ns_to_s(self._frame_ns) < STALLED_S:
            return
        if self._stalled_at is not None and 0.0 <= clock - self._stalled_at < self._period_s - 1e-9:
            return
        self._stalled_at = clock
        self._cycle(clock, new_image=False)

    def _cycle(self, now: float, new_image: bool, image_stamp: float | None = None) -> None:
        """Step the core, publish what it decided, switch the controller to hold when a scan ends.

        ``image_stamp``: the stamp (s) of the image whose features just came; the time from it to the
        publication of the target is the image-to-target latency.
        """
        out = self.core.step(now)
        self._last = out
        with quiet_shutdown(self.context):
            if out.target is not None:
                msg = PoseStamped()
                msg.header.frame_id = "world"
                set_stamp(msg.header, self._target_stamp_ns())
                fill_pose(msg.pose, out.target)
                self.target_pub.publish(msg)
                if image_stamp is not None and out.state is ScanState.SCANNING:
                    self._used_image_stamp = image_stamp
                    # the image's stamp to when its target takes effect: lockstep, the fixed latency the
                    # target is stamped with; else the image's age on the node clock when its features
                    # came plus the wall time to this publication (the node clock, updated by this node's
                    # own executor, stands still while it computes)
                    self._image_latency = (ns_to_s(self._target_stamp_ns()) - image_stamp if self._lockstep
                                           else self._now() - image_stamp + time.monotonic() - self._arrived)
            if new_image and out.state is ScanState.SCANNING:
                self._publish_path(out)
                self.alpha_pub.publish(labelled_array(self._alpha_labels[:len(out.alpha)], out.alpha.tolist()))
            self._publish_status(out, now)
        if self._state is ScanState.SCANNING and out.state.final:
            self.get_logger().info(f"scan ended: {out.state.value} ({out.reason.value}) {out.detail}")
            self._request_mode(self.hold_client, "hold")
        self._state = out.state

    def _target_stamp_ns(self) -> int:
        """When a target published now takes effect: lockstep, its image + the latency; else now."""
        if self._lockstep and self._frame_ns >= 0:
            return self._frame_ns + self._latency_ns
        return round(self._clock_s() * 1e9)

    def _publish_path(self, out: NavigatorOutput) -> None:
        if not self.path_pub.get_subscription_count():  # ~100 poses an image: built only for a listener
            return
        path = Path()
        path.header.frame_id = "world"
        set_stamp(path.header, round(self._now() * 1e9))
        for row in np.asarray(out.path, dtype=float):
            pose = PoseStamped()
            pose.header = path.header
            p, q = pose.pose.position, pose.pose.orientation
            p.x, p.y, p.z = (float(v) for v in row[:3])
            q.x, q.y, q.z, q.w = (float(v) for v in row[3:7])
            path.poses.append(pose)
        self.path_pub.publish(path)

    def _publish_status(self, out: NavigatorOutput, now: float) -> None:
        """/scan/status for a decision made at ``now`` (s, node clock; with the lockstep the image's stamp)."""
        level = DiagnosticStatus.WARN if out.state is ScanState.FAILED else DiagnosticStatus.OK
        values = out.status_values() + [("method", self.method), ("image_latency_s", f"{self._image_latency:.6g}"),
                                        ("image_stamp_s", f"{self._used_image_stamp:.9f}"), ("time_s", f"{now:.9f}"),
                                        ("controller_ready", str(self._controller_ready()).lower())]
        self.status_pub.publish(DiagnosticStatus(level=level, name=self.get_name(), message=out.state.value,
                                                 hardware_id="navigator",
                                                 values=[KeyValue(key=k, value=v) for k, v in values]))


main = node_main(NavigatorNode, "promp_navigator")

if __name__ == "__main__":
    sys.exit(main())
