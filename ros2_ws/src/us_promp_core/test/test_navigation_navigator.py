"""The iProMP navigator's targets while following: the beam axis stays the probe's (no commanded tilt)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from us_common.geometry import Pose
from us_promp_core import IProMP
from us_promp_core.navigation import Confidence, Features, NavigatorConfig, ProbeState, PrompNavigator

NAMES = ("area_m2", "centroid_lateral_m", "centroid_depth_m", "confidence_moment_normalised",
         "dx_m", "dy_m", "dz_m", "rx_rad", "ry_rad", "rz_rad")


def tilting_demos(rng: np.random.Generator, n: int = 10):
    """Demonstrations that move 20 mm along x while turning 0.3 rad about y (a tilt) and 0.1 rad about z."""
    arrays, durations = [], []
    for _ in range(n):
        duration = rng.uniform(4.0, 6.0)
        z = np.linspace(0.0, 1.0, int(duration * 30) + 1)
        size = rng.uniform(0.9, 1.1)
        s = size * (3 * z**2 - 2 * z**3)
        zero = np.zeros_like(z)
        arrays.append(np.column_stack([1e-4 * (1 + s), 0.01 * (1 - s), 0.02 + zero, 0.1 + 0.01 * s,
                                       0.02 * s, zero, zero, zero, 0.3 * s, 0.1 * s]))
        durations.append(duration)
    return arrays, np.array(durations)


@pytest.fixture(scope="module")
def model():
    arrays, durations = tilting_demos(np.random.default_rng(5))
    return IProMP(n_basis=8).fit(arrays, [0, 1, 2, 3], dim_names=NAMES, durations=durations)


def follow(model, config: NavigatorConfig, steps: int = 90) -> tuple[Pose, Pose]:
    """Step the navigator with a probe that follows the target's position, not its rotation; (probe, last target)."""
    navigator = PrompNavigator(model, config)
    probe = Pose(np.zeros(3), Rotation.from_rotvec([0.05, 0.02, 0.0]).as_matrix())
    navigator.observe_probe(ProbeState(0.0, probe))
    assert navigator.start(0.0) is None
    out = None
    for k in range(steps):
        t = k / 30.0
        z = min(t / 5.0, 1.0)  # the features of a mean demonstration of 5 s
        progress = 3 * z**2 - 2 * z**3
        navigator.observe_features(Features(t, 1e-4 * (1 + progress), 0.01 * (1 - progress), 0.02, True))
        navigator.observe_confidence(Confidence(t, (0.1 + 0.01 * progress) * 0.4, 0.4))
        navigator.observe_probe(ProbeState(t, probe))
        out = navigator.step(t)
        assert out.stage == "following"
        probe = Pose(out.target.position, probe.rotation)
    return probe, out.target


def tilt_between(a: Pose, b: Pose) -> float:
    """The angle between two poses' beam axes (rad)."""
    return float(np.arccos(np.clip(a.rotation[:, 2] @ b.rotation[:, 2], -1.0, 1.0)))


def test_the_target_keeps_the_probes_beam_and_takes_the_predicted_roll(model):
    probe, target = follow(model, NavigatorConfig(explore_elevation=False))
    assert tilt_between(probe, target) < 1e-6
    roll = Rotation.from_matrix(probe.rotation.T @ target.rotation).as_rotvec()[2]
    assert abs(roll) > 0.01  # the predicted turn about the beam is followed


def test_the_predicted_rotation_as_is_commands_a_tilt(model):
    probe, target = follow(model, NavigatorConfig(explore_elevation=False, beam_from_probe=False))
    assert tilt_between(probe, target) > 0.03


def test_a_seroma_seen_only_at_the_excursion_is_closed_on_from_there(model):
    """Far out of the start plane (+y), the seroma shows only at the +y excursion; following sees nothing."""
    navigator = PrompNavigator(model, NavigatorConfig())
    probe = Pose(np.zeros(3), np.eye(3))
    navigator.observe_probe(ProbeState(0.0, probe))
    assert navigator.start(0.0) is None
    stages = []
    for k in range(600):
        t = k / 30.0
        offset = probe.position[1] - 0.012  # the seroma centre 12 mm along +y, radius 11.5 mm
        area = np.pi * max(0.0115**2 - offset**2, 0.0)
        navigator.observe_features(Features(t, area, 0.0, 0.02, area > 0.0))
        navigator.observe_confidence(Confidence(t, 0.04, 0.4))
        navigator.observe_probe(ProbeState(t, probe))
        out = navigator.step(t)
        stages.append(out.stage)
        if out.state.final:
            break
        probe = Pose(out.target.position, probe.rotation)  # the probe goes where it is told
    assert out.state.value == "centred", (t, out.detail)
    assert "exploring" in stages and "following" in stages and "closing" in stages
    assert abs(probe.position[1] - 0.012) < 1e-3  # from the excursion's side on to the seroma centre


def test_the_batched_path_rows_are_the_poses_of_each_motion():
    from us_promp_core.navigation.dims import motion_path_rows, motion_to_pose, pose_array

    rng = np.random.default_rng(3)
    start = Pose(np.array([0.5, 0.02, 0.2]), Rotation.from_rotvec([3.0, 0.2, -0.1]).as_matrix())
    motions = np.hstack([rng.normal(0.0, 0.01, (50, 3)), rng.normal(0.0, 0.2, (50, 3))])
    expected = np.array([pose_array(motion_to_pose(start, m)) for m in motions])
    np.testing.assert_allclose(motion_path_rows(start, motions), expected, atol=1e-12)
    assert motion_path_rows(start, np.zeros((0, 6))).shape == (0, 7)
