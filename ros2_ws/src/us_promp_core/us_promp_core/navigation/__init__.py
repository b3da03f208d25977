"""Navigation cores (ROS-free): the scan state machine, the iProMP navigator, the visual-servo baseline.

    from us_promp_core.navigation import PrompNavigator, VisualServo, Features, Confidence, ProbeState

    nav = PrompNavigator(load_model("interval.npz"))          # or VisualServo()
    nav.observe_probe(ProbeState(t, pose)); nav.start(t)
    # per new image / at >= 10 Hz:
    nav.observe_features(Features(t, area, lateral, depth, visible))
    nav.observe_confidence(Confidence(t, moment_normalised, mean_confidence))
    nav.observe_probe(ProbeState(t, pose)); nav.observe_fault(fault)
    out = nav.step(t)   # NavigatorOutput: state, reason, stage, target (world), path (n, 7), alpha

Modules: ``dims`` (the model's columns by name, motion <-> pose), ``quality`` (the image-quality
gate), ``phase`` (online duration and conditioning), ``elevation`` (the mirror ambiguity: side-
canonical demonstrations and the exploratory motion), ``closing`` (the image finishes the last
millimetres), ``scan_machine`` (states and shared rules),
``navigator``, ``servo``. docs/navigation.md describes them.
"""
from .closing import ClosingConfig, ImageClosing, parabola_peak
from .dims import FEATURE_NAMES, MIRROR_ODD_NAMES, MOTION_NAMES, ModelLayout, motion_to_pose, pose_to_motion
from .elevation import ElevationProbe, ElevationProbeConfig, canonical_side, mirror
from .navigator import NavigatorConfig, PrompNavigator
from .phase import PhaseConfig, PhaseTracker
from .quality import Quality, QualityConfig, QualityGate, Verdict
from .scan_machine import (Confidence, FailReason, Features, MachineConfig, NavigatorOutput, ProbeState, ScanMachine,
                           ScanState)
from .servo import ServoConfig, VisualServo

__all__ = [
    "FEATURE_NAMES", "MIRROR_ODD_NAMES", "MOTION_NAMES", "ClosingConfig", "Confidence", "ElevationProbe", "ElevationProbeConfig",
    "FailReason", "Features", "ImageClosing", "MachineConfig", "ModelLayout", "NavigatorConfig", "NavigatorOutput", "PhaseConfig",
    "PhaseTracker", "ProbeState", "PrompNavigator", "Quality", "QualityConfig", "QualityGate", "ScanMachine",
    "ScanState", "ServoConfig", "Verdict", "VisualServo", "canonical_side", "mirror", "motion_to_pose",
    "parabola_peak", "pose_to_motion",
]
