"""The shared scan state machine: start / stop, timeout, fault, lost, stale hold, contact restoring and keeping,
rate limits."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose
from us_promp_core.navigation import (Confidence, FailReason, Features, MachineConfig, ProbeState, ScanMachine,
                                      ScanState)
from us_promp_core.navigation.scan_machine import Plan

GOOD = (0.4, 0.1)  # mean confidence, moment_normalised


class Ahead(ScanMachine):
    """A method that always wants to be 10 mm further along probe x; centred when told."""

    def __init__(self, config: MachineConfig = MachineConfig()) -> None:
        super().__init__(config)
        self.centred = False

    def _begin(self, now, start):
        self.start_pose = start

    def _plan(self, now, dt, features, probe, new_image):
        goal = Pose(probe.position + probe.rotation[:, 0] * 0.01, probe.rotation)
        return Plan(goal, np.zeros((0, 7)), "ahead", done=self.centred)


def feed(machine: ScanMachine, t: float, pose: Pose, visible: bool = True, confidence=GOOD, stamp=None,
         edges=(0.0, 0.0)):
    stamp = t if stamp is None else stamp
    machine.observe_features(Features(stamp, 1e-4, 0.0, 0.02, visible))
    machine.observe_confidence(Confidence(stamp, confidence[1], confidence[0], *edges))
    machine.observe_probe(ProbeState(t, pose))
    return machine.step(t)


def started(config: MachineConfig = MachineConfig()) -> tuple[Ahead, Pose]:
    machine = Ahead(config)
    pose = Pose(np.zeros(3), np.eye(3))
    assert machine.start(0.0) == "no probe pose yet"
    machine.observe_probe(ProbeState(0.0, pose))
    assert machine.start(0.0) is None
    assert machine.start(0.0) == "already scanning"
    for k in range(6):  # the quality gate learns its reference from the first good images
        feed(machine, 0.01 * k, pose)
    return machine, pose


def test_idle_until_started_and_centred_when_the_method_says_so():
    machine = Ahead()
    out = machine.step(0.0)
    assert out.state is ScanState.IDLE and out.target is None
    machine, pose = started()
    assert machine.step(0.06).state is ScanState.SCANNING
    machine.centred = True
    out = feed(machine, 0.1, pose)
    assert out.state is ScanState.CENTRED and out.reason is FailReason.NONE
    assert ("centred", "true") in out.status_values()


def test_the_target_moves_at_most_the_speed_limit_and_stays_near_the_probe():
    config = MachineConfig(max_speed_mps=0.01, max_lead_m=0.004)
    machine, pose = started(config)
    before = machine.step(0.06).target.position
    after = feed(machine, 0.16, pose).target.position
    assert np.linalg.norm(after - before) <= 0.01 * 0.1 + 1e-12
    for k in range(30):  # the probe never moves: the target stops max_lead ahead
        out = feed(machine, 0.2 + 0.1 * k, pose)
    assert np.linalg.norm(out.target.position[:2]) == pytest.approx(0.004)


@pytest.mark.parametrize("reason, act", [
    (FailReason.FAULT, lambda m, p, t: (m.observe_fault("force_limit"), feed(m, t, p))[1]),
    (FailReason.TIMEOUT, lambda m, p, t: feed(m, t + 61.0, p)),
    (FailReason.LOST, lambda m, p, t: [feed(m, t + 0.1 * k, p, visible=False) for k in range(12)][-1]),
])
def test_failures(reason, act):
    machine, pose = started()
    out = act(machine, pose, 0.1)
    assert out.state is ScanState.FAILED and out.reason is reason


def test_stop_fails_the_scan_and_reset_goes_idle():
    machine, pose = started()
    machine.stop(0.2)
    out = machine.step(0.2)
    assert out.state is ScanState.FAILED and out.reason is FailReason.STOPPED
    machine.reset()
    assert machine.step(0.3).state is ScanState.IDLE


def test_stale_perception_stops_the_target_at_the_probe():
    machine, pose = started()
    moving = feed(machine, 0.1, pose).target.position
    assert np.linalg.norm(moving - pose.position) > 1e-4  # the target leads the probe
    there = Pose(pose.position + [0.001, 0.0, 0.0], pose.rotation)  # where the probe is when perception goes stale
    held = [feed(machine, 0.5 + 0.1 * k, there if k == 0 else pose, stamp=0.1).target.position
            for k in range(5)]  # features 0.4 s old
    for position in held:
        np.testing.assert_array_equal(position, there.position)
    assert "holding" in feed(machine, 1.0, pose, stamp=0.1).detail


@pytest.mark.parametrize("side", [-1, 1])
def test_a_poor_image_holds_and_tilts_the_lost_side_into_the_tissue(side):
    machine, pose = started(MachineConfig(restore_tilt_rate_radps=0.1, max_restore_tilt_rad=0.05))
    feed(machine, 0.1, pose)
    mean, moment = GOOD
    ratio = moment / mean * (1.0 + 0.3 * -side)  # lost on the left: the confidence mass moves right
    poor = (0.5 * mean, 0.5 * mean * ratio)
    for k in range(20):
        out = feed(machine, 0.2 + 0.1 * k, pose, confidence=poor)
    assert out.state is ScanState.SCANNING and out.detail.startswith("restoring contact")
    assert np.linalg.norm(out.target.position[:2]) < 2e-3  # held, not moved on
    tilt = Rotation.from_matrix(out.target.rotation).as_rotvec()
    assert tilt[1] == pytest.approx(-side * 0.05, abs=1e-6)  # about y, the bounded angle
    # the lost side's end of the array goes down (+z, into the tissue)
    end = out.target.rotation @ np.array([side * 0.02, 0.0, 0.0])
    assert end[2] > 0
    out = feed(machine, 2.5, pose)  # good again: goes on
    assert out.detail == "ahead"


class Still(Ahead):
    """A method that wants the probe where it is, with the probe's orientation (as the servo plans)."""

    def _plan(self, now, dt, features, probe, new_image):
        return Plan(probe, np.zeros((0, 7)), "still", done=self.centred)


def tilt_about_y(pose: Pose) -> float:
    return float(Rotation.from_matrix(pose.rotation).as_rotvec()[1])


@pytest.mark.parametrize("side", [-1, 1])
def test_an_uncoupled_edge_in_a_good_image_rolls_the_face_back_and_delays_centred(side):
    config = MachineConfig(max_angular_speed_radps=10.0)
    machine = Still(config)
    pose = Pose(np.zeros(3), np.eye(3))
    machine.observe_probe(ProbeState(0.0, pose))
    machine.start(0.0)
    for k in range(6):
        feed(machine, 0.01 * k, pose)
    machine.centred = True
    edges = (0.3, 0.0) if side < 0 else (0.0, 0.3)  # the left (-x) or the right edge off the skin
    probe = pose
    tilts = []
    for k in range(10):  # the probe follows the target exactly
        out = feed(machine, 0.1 + 0.1 * k, probe, edges=edges)
        assert out.state is ScanState.SCANNING and "keeping contact" in out.detail
        probe = out.target
        tilts.append(tilt_about_y(probe))
    # the lost side's end goes down (+z): a steady tilt rate (capped), not compounded by the method
    # planning from the tilted probe
    rate = min(config.align_gain_radps * 0.3, config.restore_tilt_rate_radps)
    np.testing.assert_allclose(np.diff(tilts), -side * rate * 0.1, rtol=1e-6)
    assert (probe.rotation @ np.array([side * 0.02, 0.0, 0.0]))[2] > 0
    assert out.diagnostics["edge_imbalance"] == pytest.approx(-side * 0.3)
    out = feed(machine, 1.2, probe, edges=(0.015, 0.0))  # within the deadband: may end now
    assert out.state is ScanState.CENTRED
    assert tilt_about_y(out.target) == pytest.approx(tilts[-1], abs=1e-9)  # within the deadband: kept


def test_a_balanced_or_small_edge_loss_is_left_alone():
    machine, pose = started()
    for k in range(5):
        out = feed(machine, 0.1 + 0.1 * k, pose, edges=(0.2, 0.19))  # both edges alike: not a roll
        assert tilt_about_y(out.target) == 0.0
    out = feed(machine, 0.7, pose, edges=(0.015, 0.0))
    assert tilt_about_y(out.target) == 0.0


def test_the_uncoupled_edge_names_the_side_to_restore():
    machine, pose = started(MachineConfig(restore_tilt_rate_radps=0.1, max_restore_tilt_rad=0.05))
    mean, moment = GOOD
    poor = (0.5 * mean, 0.5 * moment)  # the moment alone names no side
    for k in range(20):
        out = feed(machine, 0.1 + 0.1 * k, pose, confidence=poor, edges=(0.0, 0.4))
    assert out.detail.startswith("restoring contact")
    assert tilt_about_y(out.target) == pytest.approx(-0.05, abs=1e-6)  # the right side (+x) pressed in


def test_config_is_checked():
    with pytest.raises(ValueError):
        MachineConfig(timeout_s=0.0)
    with pytest.raises(ValueError, match="align_deadband"):
        MachineConfig(align_deadband=0.1, centred_max_imbalance=0.05)
    assert math.isclose(MachineConfig().quality.max_age_s, 0.2)


def test_perception_stale_for_the_stale_timeout_fails_the_scan():
    machine, pose = started(MachineConfig(stale_timeout_s=2.0))
    feed(machine, 0.1, pose)
    t = 0.1
    while t < 2.6:  # the features stop coming (a dead segmentation node); the pose still comes
        t += 0.05
        machine.observe_probe(ProbeState(t, pose))
        out = machine.step(t)
        if t < 0.1 + 0.2 + 2.0:  # stale after 0.2 s, failed 2 s after that
            assert out.state is ScanState.SCANNING, t
    assert out.state is ScanState.FAILED and out.reason is FailReason.STALE
    # a stretch that ends in time does not count towards the next
    machine, pose = started(MachineConfig(stale_timeout_s=2.0))
    for t0 in (0.1, 2.0, 3.9):
        feed(machine, t0, pose)
        machine.observe_probe(ProbeState(t0 + 1.8, pose))
        assert machine.step(t0 + 1.8).state is ScanState.SCANNING


def test_a_silent_controller_fails_the_scan_as_a_fault():
    machine, pose = started(MachineConfig(controller_timeout_s=0.5))
    t = 0.06
    for k in range(20):  # statuses every 0.1 s: fine
        t += 0.1
        machine.observe_fault("none", t)
        assert feed(machine, t, pose).state is ScanState.SCANNING
    while t < t + 0.45 and machine.state is ScanState.SCANNING and t < 3.0:
        t += 0.05
        out = feed(machine, t, pose)
    assert out.state is ScanState.FAILED and out.reason is FailReason.FAULT and "silent" in out.detail
    assert t == pytest.approx(2.06 + 0.55, abs=0.06)


def test_a_controller_that_leaves_tracking_mid_scan_fails_the_scan_as_a_fault():
    machine, pose = started()
    machine.observe_fault("none", 0.07, "hold")  # the switch to tracking has not taken effect yet: fine
    assert feed(machine, 0.08, pose).state is ScanState.SCANNING
    machine.observe_fault("none", 0.09, "tracking")
    assert feed(machine, 0.1, pose).state is ScanState.SCANNING
    machine.observe_fault("none", 0.2, "hold")  # a restarted controller comes back in its start mode
    out = feed(machine, 0.21, pose)
    assert out.state is ScanState.FAILED and out.reason is FailReason.FAULT
    assert "left tracking" in out.detail and "hold" in out.detail


def test_the_tracking_rule_starts_afresh_with_each_scan():
    machine, pose = started()
    machine.observe_fault("none", 0.07, "tracking")
    machine.centred = True
    assert feed(machine, 0.1, pose).state is ScanState.CENTRED
    machine.observe_fault("none", 0.2, "hold")  # the navigator put it in hold at the end
    machine.centred = False
    assert machine.start(0.3) is None
    assert feed(machine, 0.31, pose).state is ScanState.SCANNING  # not yet tracking again: no fault
