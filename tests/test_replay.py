"""usscan replay: a recorded bag's images through the segmentation node reproduce the recorded /us/features
for every frame (within float32 rounding), with /clock from the bag; bad bags and options are clear errors."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402
from us_common.ros import qos  # noqa: E402
from us_common.ros.testing import TopicProbe  # noqa: E402
from usscan.graph_client import GraphClient  # noqa: E402
from usscan.orchestrator import Graph, NodeSpec  # noqa: E402

from us_perception.features import mask_features  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
FRAMES = 25  # recorded feature messages
SPACING_M = (0.055 / 256, 0.040 / 256)  # segmentation.yaml: row (depth), column (lateral)
REPLAY_TIMEOUT_S = 180.0


def _usscan(*args: str, timeout: float = REPLAY_TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "usscan", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def domain():
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(30 + os.getpid() % 60)
    yield
    if old is None:
        os.environ.pop("ROS_DOMAIN_ID")
    else:
        os.environ["ROS_DOMAIN_ID"] = old


@pytest.fixture(scope="module")
def image_bag(tmp_path_factory, domain) -> Path:
    """A bag of the sim's images and the segmentation node's masks and features, from the recorder."""
    tmp = tmp_path_factory.mktemp("replay")
    specs = [NodeSpec("us_sim_bridge", "sim_node", params_files=["config/sim.yaml"], parameters={"seed": 5}),
             NodeSpec("us_perception", "segmentation_node", params_files=["config/segmentation.yaml"]),
             NodeSpec("us_demonstrations", "recorder_node", params_files=["config/recorder.yaml"],
                      parameters={"out_dir": str(tmp / "bags"), "bag_name": "images"})]
    with Graph(specs, tmp / "logs") as graph, GraphClient("replay_test_recording", graph.check) as client:
        features = []
        client.watch(Float32MultiArray, "/us/features", qos.RELIABLE, features.append)
        client.wait(lambda: features, "/us/features from the segmentation node", 120.0)
        status: dict[str, str] = {}
        client.watch(DiagnosticStatus, "/recorder/status", qos.RELIABLE,
                     lambda m: status.update({kv.key: kv.value for kv in m.values}))
        client.wait(lambda: client.trigger("/recorder/start", 60.0)[0], "the recorder to start", 60.0)
        client.wait(lambda: json.loads(status.get("messages", "{}")).get("/us/features", 0) >= FRAMES,
                    f"{FRAMES} frames recorded", 120.0)
        ok, message = client.trigger("/recorder/stop", 60.0)
    assert ok, message
    summary = json.loads(message)
    assert summary["lost"] == {}, summary
    return Path(summary["bag"])


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _bag_streams(bag: Path) -> dict[str, list]:
    streams: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn, stamp, raw in reader.messages():
            streams.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return streams


def _recorded_features_by_image(images: list, masks: list, features: list) -> dict[int, np.ndarray]:
    """Image index -> the recorded /us/features of that image. A features message belongs to the mask
    (stamped as its image) whose own features it is: the node publishes both from one segmentation."""
    image_index = {(m.header.stamp.sec, m.header.stamp.nanosec): i for i, (_, m) in enumerate(images)}
    from_masks = []
    for _, m in masks:
        f = mask_features(np.frombuffer(bytes(m.data), np.uint8).reshape(m.height, m.width) > 0, SPACING_M)
        from_masks.append((image_index.get((m.header.stamp.sec, m.header.stamp.nanosec)),
                           np.array([f.area_m2, f.centroid_lateral_m, f.centroid_depth_m, float(f.visible)])))
    out: dict[int, np.ndarray] = {}
    j = 0
    for _, f in features:
        values = np.asarray(f.data, np.float32)
        for k in range(j, min(j + 3, len(from_masks))):
            index, expected = from_masks[k]
            if np.allclose(values, expected, rtol=1e-5, atol=1e-12):
                if index is not None:
                    out[index] = values
                j = k + 1
                break
    return out


def test_replayed_images_reproduce_the_recorded_features(image_bag, tmp_path):
    streams = _bag_streams(image_bag)
    images, masks, features = streams["/us/image"], streams["/us/mask"], streams["/us/features"]
    assert len(features) >= FRAMES
    recorded = _recorded_features_by_image(images, masks, features)
    assert len(recorded) >= len(features) - 2  # at the edges a frame's mask or image may be outside the bag

    spec = NodeSpec("us_perception", "segmentation_node", params_files=["config/segmentation.yaml"])
    with Graph([spec], tmp_path / "logs") as graph, TopicProbe("replay_test_probe", background=True) as probe:
        probe.record(Float32MultiArray, "/us/features", QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
                     key="features")
        probe.record(Clock, "/clock", QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT), key="clock")
        probe.wait_for(lambda: probe.node.count_publishers("/us/features") > 0, "the segmentation node", 120.0)
        done = _usscan("replay", str(image_bag), "--fast", "--topics", "/us/image",
                       "--lockstep", "/us/image:/us/features", "--wait", "60")
        assert done.returncode == 0, done.stderr
        probe.wait_for(lambda: len(probe.messages("features")) >= len(images), "a reply to every image", 60.0)
        # the probe's thread may take the last features before the last /clock (seen in CI, under load)
        probe.wait_for(lambda: any(_ns(m.clock) == images[-1][0] for m in probe.messages("clock")),
                       "the /clock of the last image", 30.0)
        graph.check()
        replayed = [np.asarray(m.data, np.float32) for m in probe.messages("features")]
        clock = probe.messages("clock")
    assert len(replayed) == len(images)  # lockstep: one features message per image, in order
    for i, values in recorded.items():
        np.testing.assert_allclose(replayed[i], values, rtol=4 * np.finfo(np.float32).eps, atol=1e-12,
                                   err_msg=f"frame {i}")
    assert _ns(clock[-1].clock) == images[-1][0]  # /clock carries the bag's log time, the last one last


def test_a_missing_or_broken_bag_and_bad_options_are_clear_errors(tmp_path):
    missing = _usscan("replay", str(tmp_path / "nothing"), timeout=60)
    assert missing.returncode == 2 and "no such bag" in missing.stderr
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"not an mcap file at all")
    bad = _usscan("replay", str(broken), timeout=60)
    assert bad.returncode == 2 and "cannot read the bag" in bad.stderr
    lockstep = _usscan("replay", str(broken), "--lockstep", "/us/image", timeout=60)
    assert lockstep.returncode == 2 and "--lockstep" in lockstep.stderr
