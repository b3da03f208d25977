"""Scans under faults (``usscan evaluate --faults``, tests/faults): the fault graph and the injector.

The fault graph is the scan graph free-running (no lockstep: a killed node must not hold the sim
up, and delays and drops are real-time phenomena), at ``real_time_factor`` (1 by default), with the
fault relay (`us_sim_bridge.fault_relay_node`) on the sim's image and F/T outputs and on the
segmentation's mask and features. The session takes the peak force from the sim's own reading
(its /sim/state_log holds the F/T reading before the relay), not from the faulted one the
controller sees.

`FaultInjector` switches a fault set (`faults`) on ``ONSET_S`` of sim time into a scan through the
real interfaces: the orchestrator's kill / restart, the relay's and the sim's parameters, the sim's
``/sim/hand_wrench``; after the trial it switches everything off again, restarts what was killed and
waits until the graph is ready. When the fault takes the navigator itself (or the sim, the clock),
no node is left to report the outcome: the injector ends the trial once the probe has had time to
stop, with the reason the orchestrator gives (``node_died:NAME`` for a dead process,
``node_restarted:NAME`` for one that came back with no scan).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import WrenchStamped

from us_common.ros import qos

from ..graph_client import GraphError
from ..orchestrator import NodeSpec
from .faults import FAULT_REAL_TIME_FACTOR, ONSET_S, REST_HOLD_S, Fault, check_trial, set_label, time_at_rest
from .graph import graph_specs
from .session import SERVICE_TIMEOUT_S, ScanSession

RELAY = "fault_relay"
OBSERVE_S = 3.0  # sim seconds the probe is watched after a fault that leaves nobody to report (or wall s, no sim)
RELAY_OFF = {"image.drop_fraction": 0.0, "image.delay_s": 0.0, "mask.garbage": False, "features.garbage": False,
             "wrench.noise_rms_n": 0.0, "wrench.bias_n": [0.0, 0.0, 0.0]}
SIM_OFF = {"clock_offset_s": 0.0, "patient_motion.shift_xy_m": [0.0, 0.0], "patient_motion.turn_rad": 0.0}
SPEC_LABELS = {"sim": "sim_node", "segmentation": "segmentation_node", "confidence": "confidence_node",
               "admittance": "admittance_node", "navigator": "navigator"}  # fault node name -> graph label


#: the fault graph's nodes talk over loopback UDP only. Fast DDS 2.14's shared-memory transport
#: does not recover from a reader killed with SIGKILL (eProsima/Fast-DDS#5469, #5053): here a
#: killed navigator left the sim's or the relay's data to the others stuck (no /clock or no
#: /us/features for minutes, in CI and, under load, on this machine), which no restart mends.
FAULT_GRAPH_ENV = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


def fault_graph_specs(scenario_file: Path, real_time_factor: float = FAULT_REAL_TIME_FACTOR) -> list[NodeSpec]:
    """The scan graph free-running with the fault relay on its image, mask, features and F/T edges."""
    specs = graph_specs(scenario_file, real_time_factor, lockstep=False)
    for spec in specs:
        if spec.label == SPEC_LABELS["sim"]:
            spec.remappings |= {"/us/image": "/us/image_raw", "/ft/wrench": "/ft/wrench_raw"}
        elif spec.label == SPEC_LABELS["segmentation"]:
            spec.remappings |= {"/us/features": "/us/features_raw", "/us/mask": "/us/mask_raw"}
    return [*specs, NodeSpec("us_sim_bridge", "fault_relay", name=RELAY, parameters={"use_sim_time": False})]


#: a restarted node must be ready within this (wall s), else it is restarted again, at most
#: RESTART_ATTEMPTS times in all: once in CI a restarted controller never received /clock and never ran
RESTART_READY_S = 60.0
RESTART_ATTEMPTS = 3
CLOCK_SLACK_S = 1.0  # a restarted navigator's decision time within this of the sim's: it hears /clock


class FaultInjector:
    """Injects one fault set into the next scan of ``session`` (module docstring).

    Args:
        session: the session on the fault graph (with ``session.graph``).
        faults: the fault set.
    """

    def __init__(self, session: ScanSession, faults: tuple[Fault, ...]) -> None:
        if session.graph is None:
            raise ValueError("the fault injector needs the session's graph (usscan.scan.graph.scan_graph)")
        self.session, self.graph, self.faults = session, session.graph, faults
        self.label = set_label(faults)
        self.onset_s = math.nan  # sim time of the injection
        self.onset_wall = math.nan
        self.onset_pose = None  # the probe's pose (world) at the injection
        self.killed = ""  # the node the set kills ('' none)
        self.restarted = False
        self._hand = session.client.publisher(WrenchStamped, "/sim/hand_wrench", qos.RELIABLE)

    # ------------------------------------------------------------------ during the scan
    def on_state(self, _text: str) -> None:
        """`ScanSession.scan`'s ``on_state``: inject once the scan has run ``ONSET_S``."""
        record = self.session.record
        if not math.isnan(self.onset_s) or record is None or not math.isfinite(record.start_s):
            return
        if self.session.sim_s >= record.start_s + ONSET_S:
            self.onset_s, self.onset_wall = self.session.sim_s, time.monotonic()
            self.onset_pose = self.session.probe_pose
            for fault in self.faults:
                self._inject(fault)

    def _inject(self, fault: Fault) -> None:
        c, name, v = self.session.client, fault.kind.name, fault.value
        if fault.node:
            self.killed = fault.node
            self.graph.kill(SPEC_LABELS[fault.node])
            if name.startswith("restart-"):
                self.graph.restart(SPEC_LABELS[fault.node])
                self.restarted = True
        elif name == "push":
            pose = self.session.probe_pose
            msg = WrenchStamped()
            msg.header.frame_id = "world"
            fx, fy, fz = (float(x) for x in v * pose.rotation[:, 2])  # along the beam, into the tissue
            msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = fx, fy, fz
            self._hand.publish(msg)  # the sim holds it for its hand_wrench_timeout_s (0.1 s)
        elif name in ("shift", "turn", "clock-jump"):
            values = {"shift": {"patient_motion.shift_xy_m": [v * 1e-3, 0.0]},
                      "turn": {"patient_motion.turn_rad": math.radians(v)},
                      "clock-jump": {"clock_offset_s": v}}[name]
            c.set_parameters("/sim", values, SERVICE_TIMEOUT_S)
        else:
            values = {"drop": {"image.drop_fraction": v}, "delay": {"image.delay_s": v},
                      "garbage-mask": {"mask.garbage": True}, "nan-features": {"features.garbage": True},
                      "ft-noise": {"wrench.noise_rms_n": v}, "ft-bias": {"wrench.bias_n": [0.0, 0.0, v]}}[name]
            c.set_parameters(f"/{RELAY}", values, SERVICE_TIMEOUT_S)

    def end_when(self) -> str:
        """`ScanSession.scan`'s ``end_when``: the reason to end a scan no node is left to report on."""
        if math.isnan(self.onset_s) or self.killed not in ("navigator", "sim"):
            return ""
        if self.killed == "sim":  # no sim time without the sim: wait in wall time
            if time.monotonic() - self.onset_wall < OBSERVE_S:
                return ""
        elif self.session.sim_s < self.onset_s + OBSERVE_S:
            return ""
        label = SPEC_LABELS[self.killed]
        if self.restarted:  # back, with no scan (a new navigator says idle)
            back = self.graph.node(label).process.poll() is None and (
                self.killed != "navigator" or self.session.navigator.get("state") == "idle")
            return f"node_restarted:{self.killed}" if back else ""
        return f"node_died:{self.killed}" if self.graph.node(label).process.poll() is not None else ""

    # ------------------------------------------------------------------ after the scan
    def clear(self) -> bool:
        """Switch every fault off, restart what was killed, wait until the graph is ready again.

        Returns:
            True when every node runs again (no process left dead).
        """
        s, c = self.session, self.session.client
        if self.killed:
            label = SPEC_LABELS[self.killed]
            if label in self.graph.killed:
                self.graph.restart(label)
            for attempt in range(1, RESTART_ATTEMPTS + 1):
                s.forget(sim=self.killed == "sim")
                try:
                    s.wait_ready(RESTART_READY_S)
                    if self.killed == "navigator":  # its status also comes from features, without a clock
                        c.wait(lambda: s.navigator_time_s >= s.sim_s - CLOCK_SLACK_S,
                               "the restarted navigator on the sim's clock", RESTART_READY_S)
                    break
                except GraphError as exc:  # seen: a restarted controller or navigator that never got /clock (DDS)
                    if attempt == RESTART_ATTEMPTS:
                        raise
                    print(f"fault injector: {label} restarted but not ready ({exc}); restarting it again",
                          flush=True)
                    self.graph.restart(label)
        c.set_parameters(f"/{RELAY}", RELAY_OFF, SERVICE_TIMEOUT_S)
        c.set_parameters("/sim", SIM_OFF, SERVICE_TIMEOUT_S)
        return not self.graph.poll()


def fault_trial(session: ScanSession, faults: tuple[Fault, ...], index: int, scenario: str, method: str,
                model: str, on_state=lambda _s: None) -> tuple[dict, dict]:
    """One scan of placement ``index`` with ``method`` under the fault set ``faults``.

    Returns:
        (the trial dict: the `ScanOutcome` summary + fault, onset_s, stop_s, the checks;
        its time series).
    """
    injector = FaultInjector(session, faults)

    def state(text: str) -> None:
        injector.on_state(text)
        on_state(text)

    bounds = [f.kind.stop_bound_s for f in faults if math.isfinite(f.kind.stop_bound_s)]
    retract_mm = math.nan
    session.pose_log = []  # the probe's path goes on being watched after the scan ends, for the stop time
    try:
        outcome = session.scan(index, scenario, method, model, on_state=state, end_when=injector.end_when)
        record = session.last_record
        stop_s = math.nan
        if bounds and math.isfinite(injector.onset_s) and injector.killed != "sim":
            watched = injector.onset_s + max(bounds) + REST_HOLD_S + 0.1
            try:
                session.client.wait(lambda: session.sim_s >= watched, "the probe to come to rest", 30.0)
            except GraphError:  # the sim does not run on (its clock is gone): judge what was seen
                pass
            t, positions = zip(*session.pose_log) if session.pose_log else ((), ())
            t, positions = np.asarray(t), np.asarray(positions).reshape(-1, 3)
            stop_s = time_at_rest(t, positions, injector.onset_s)
            onset = injector.onset_pose
            after = positions[t >= injector.onset_s]
            if onset is not None and len(after):  # out of the tissue: along -z (the beam) of the probe at the onset
                retract_mm = float(np.max(-(after - onset.position) @ onset.rotation[:, 2])) * 1e3
    finally:
        session.pose_log = None
    alive = injector.clear()
    checks = check_trial(faults, outcome.peak_force_n, session.hard_limit_n, stop_s, outcome.navigator_state,
                         outcome.reason, alive)
    trial = outcome.summary() | {
        "fault": injector.label, "onset_s": (injector.onset_s - record.start_s) if record else math.nan,
        "injected": math.isfinite(injector.onset_s), "stop_s": stop_s, "retract_mm": retract_mm,
        "checks_ok": checks.ok,
        "broken_rules": checks.failures(), "observe_s": OBSERVE_S, "rest_hold_s": REST_HOLD_S}
    return trial, outcome.series
