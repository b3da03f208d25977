"""Benchmark of the simulator (us_sim_bridge): image synthesis time, physics cost, real-time factors,
and the measured physical behaviour (force-indentation curve, F/T payload error, image IoU).

- render: ms per 256 x 256 frame (budget 5 ms), wall clock and process CPU, over varied poses;
- physics: us per world step (step + joint / F/T / pose reads), physics-only real-time factor;
- world loop: physics at 500 Hz + images at 30 Hz of sim time, no ROS -> real-time factor;
- sim_node: the installed executable, as fast as possible (real_time_factor 0), with a subscriber
  to every topic in this process -> real-time factor from the /clock it publishes (budget >= 1);
- force vs indentation (model and F/T reading), F/T static payload error, dark-region IoU.

Run with ``scripts/bench sim`` (inside the private network namespace). Wall-clock numbers depend on
what else runs on the machine; the CPU column is this process only.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from us_sim_bridge.contact_model import static_normal_force
from us_sim_bridge.ft_sensor import tool_gravity_reading
from us_sim_bridge.image_plane import ImagePlane
from us_common.robot_description import DEFAULT_PROBE
from us_sim_bridge.scenario import generate_scenarios
from us_sim_bridge.ultrasound_renderer import RenderParams, UltrasoundRenderer
from us_sim_bridge.world import SimConfig, SimWorld

FRAMES = int(os.environ.get("BENCH_SIM_FRAMES", "300"))
SIM_SECONDS = float(os.environ.get("BENCH_SIM_SECONDS", "5"))
ROOT = Path(__file__).resolve().parents[1]
EXECUTABLE = ROOT / "ros2_ws" / "install" / "us_sim_bridge" / "lib" / "us_sim_bridge" / "sim_node"
CONFIG = ROOT / "ros2_ws" / "install" / "us_sim_bridge" / "share" / "us_sim_bridge" / "config" / "sim.yaml"


def row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def bench_render() -> None:
    scenarios = generate_scenarios(10, 7)
    renderer = UltrasoundRenderer(RenderParams(), ImagePlane(), tissue_seed=1)
    rng = np.random.default_rng(0)
    poses = []
    for s in scenarios:
        ph = s.phantom()
        polar, azimuth = ph.centred_probe_angles()
        poses.append((ph, ph.probe_pose(polar, azimuth, 0.3, 2e-3)))
        st = s.probe_start
        poses.append((ph, ph.probe_pose(st.polar_rad, st.azimuth_rad, st.roll_rad, 1e-3)))
    for ph, pose in poses[:5]:
        renderer.render(ph, pose, rng)  # warm-up
    wall, cpu = [], []
    for i in range(FRAMES):
        ph, pose = poses[i % len(poses)]
        w0, c0 = time.perf_counter(), time.process_time()
        renderer.render(ph, pose, rng)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    wall_ms, cpu_ms = 1e3 * np.array(wall), 1e3 * np.array(cpu)
    print("\n### Ultrasound frame (256 x 256), budget 5 ms\n")
    print(row("", "mean", "median", "p95"))
    print(row("---", "---", "---", "---"))
    print(row("wall ms", f"{wall_ms.mean():.2f}", f"{np.median(wall_ms):.2f}", f"{np.percentile(wall_ms, 95):.2f}"))
    print(row("CPU ms", f"{cpu_ms.mean():.2f}", f"{np.median(cpu_ms):.2f}", f"{np.percentile(cpu_ms, 95):.2f}"))


def bench_world() -> None:
    world = SimWorld(SimConfig())
    world.reset(seed=1)
    steps = int(SIM_SECONDS * 500)
    command = np.zeros(7)
    w0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        command[3] = 0.05 * np.sin(2 * np.pi * 0.5 * k * world.dt)
        world.step(command)
        world.joint_state()
        world.wrench_probe()
        world.probe_pose_world()
    physics_wall, physics_cpu = time.perf_counter() - w0, time.process_time() - c0
    world.reset(seed=1)
    every = round(500 / 30)
    w0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        world.step(command)
        if k % 2 == 0:
            world.joint_state()
            world.wrench_probe()
            world.probe_pose_world()
        if k % every == 0:
            world.render()
    loop_wall, loop_cpu = time.perf_counter() - w0, time.process_time() - c0
    sim = steps * world.dt
    world.close()
    print("\n### Physics (500 Hz) and the world loop, no ROS\n")
    print(row("", "per step wall us", "per step CPU us", "real-time factor (wall)", "real-time factor (CPU)"))
    print(row("---", "---", "---", "---", "---"))
    print(row("physics + reads every step", f"{1e6 * physics_wall / steps:.0f}", f"{1e6 * physics_cpu / steps:.0f}",
              f"{sim / physics_wall:.1f}", f"{sim / physics_cpu:.1f}"))
    print(row("physics + state at 250 Hz + images at 30 Hz", f"{1e6 * loop_wall / steps:.0f}",
              f"{1e6 * loop_cpu / steps:.0f}", f"{sim / loop_wall:.1f}", f"{sim / loop_cpu:.1f}"))


def bench_node() -> None:
    if not EXECUTABLE.exists():
        print(f"\n(sim_node not installed at {EXECUTABLE}: run scripts/setup)")
        return
    import rclpy
    from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, JointState

    proc = subprocess.Popen([str(EXECUTABLE), "--ros-args", "--params-file", str(CONFIG), "-p", "seed:=1",
                             "-p", "real_time_factor:=0.0"], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_sim_client", context=context)
    counts = {"clock": 0, "joints": 0, "wrench": 0, "pose": 0, "image": 0, "mask": 0, "seroma": 0}
    clock = []
    lock = threading.Lock()

    def count(key):
        def cb(msg):
            with lock:
                counts[key] += 1
                if key == "clock":
                    clock.append((time.monotonic(), msg.clock.sec + 1e-9 * msg.clock.nanosec))
        return cb

    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Clock, "/clock", count("clock"), QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(JointState, "/joint_states", count("joints"), reliable)
    node.create_subscription(WrenchStamped, "/ft/wrench", count("wrench"), qos_profile_sensor_data)
    node.create_subscription(PoseStamped, "/probe/pose", count("pose"), reliable)
    node.create_subscription(Image, "/us/image", count("image"), qos_profile_sensor_data)
    node.create_subscription(Image, "/sim/ground_truth/mask", count("mask"), reliable)
    node.create_subscription(PointStamped, "/sim/ground_truth/seroma", count("seroma"), reliable)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(clock) < 50:
            time.sleep(0.05)
        with lock:
            start = clock[-1] if clock else None
            counts0 = dict(counts)
        time.sleep(SIM_SECONDS)
        with lock:
            end = clock[-1] if clock else None
            counts1 = dict(counts)
    finally:
        proc.send_signal(2)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
        executor.shutdown(timeout_sec=2)
        node.destroy_node()
        context.try_shutdown()
    print("\n### sim_node as fast as possible (real_time_factor 0), subscriber to every topic\n")
    if start is None or end is None or end[0] <= start[0]:
        print("no /clock received")
        return
    wall, sim = end[0] - start[0], end[1] - start[1]
    rates = {k: (counts1[k] - counts0[k]) / sim for k in counts}
    print(row("real-time factor", "/clock Hz (sim)", "/joint_states Hz", "/ft/wrench Hz", "/us/image Hz", "ground truth Hz"))
    print(row("---", "---", "---", "---", "---", "---"))
    print(row(f"{sim / wall:.2f}", f"{rates['clock']:.0f}", f"{rates['joints']:.0f}", f"{rates['wrench']:.0f}",
              f"{rates['image']:.1f}", f"{rates['mask']:.1f}"))
    print(f"\n({sim:.1f} s of sim time in {wall:.1f} s wall; best-effort topics may drop messages under load)")


def bench_physics_truth() -> None:
    world = SimWorld(SimConfig())
    scenario = generate_scenarios(1, 3)[0]
    world.reset(scenario)
    st = scenario.probe_start
    mass, com = DEFAULT_PROBE.tool_mass_kg, np.array(DEFAULT_PROBE.tool_com_in_probe_m)
    print("\n### Force vs indentation (flat face on the breast, at rest)\n")
    print(row("indentation mm", "model F N", "F/T reading - tool weight, N", "slope N/mm"))
    print(row("---", "---", "---", "---"))
    for depth_mm in (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        d = depth_mm * 1e-3
        pose = world.phantom.probe_pose_world(st.polar_rad, st.azimuth_rad, st.roll_rad, d)
        world.teleport(world.solve_ik(pose).q)
        for _ in range(25):
            world.step(np.zeros(7))
        push = (world.wrench_probe() - tool_gravity_reading(mass, com, world.probe_pose_world().rotation))[2]
        slope = 1.5 * world.config.contact.stiffness_n_per_m_1_5 * np.sqrt(d) * 1e-3
        print(row(f"{depth_mm:.1f}", f"{static_normal_force(d):.2f}", f"{push:.2f}", f"{slope:.2f}"))
    errors = []
    for tilt in np.linspace(0.0, 0.8, 5):
        pose = world.phantom.probe_pose_world(st.polar_rad + tilt, st.azimuth_rad, st.roll_rad, -0.03)
        world.teleport(world.solve_ik(pose).q)
        for _ in range(100):
            world.step(np.zeros(7))
        expected = tool_gravity_reading(mass, com, world.probe_pose_world().rotation)
        errors.append(np.linalg.norm(world.wrench_probe()[:3] - expected[:3]) / (mass * 9.81))
    world.close()
    print(f"\nF/T static payload ({mass:.3f} kg tool, 5 orientations): max force error {100 * max(errors):.3f} % of m g")

    renderer = UltrasoundRenderer(RenderParams(), ImagePlane(), tissue_seed=5)
    plane = ImagePlane()
    ious = []
    for s in generate_scenarios(30, 21):
        ph = s.phantom()
        polar, azimuth = ph.centred_probe_angles()
        frame = renderer.render(ph, ph.probe_pose(polar, azimuth, 0.3, 3e-3), np.random.default_rng(1))
        region = (frame.coupling > 0.99)[None, :] & (plane.depth_centres_m()[:, None] < frame.tissue_depth_m[None, :])
        smooth = cv2.medianBlur(frame.image, 5).astype(float)
        dark = (smooth < 0.5 * np.median(smooth[region])) & region
        truth = frame.mask & region
        ious.append((dark & truth).sum() / (dark | truth).sum())
    print(f"dark region vs ground-truth mask (30 scenarios, centred pose, median 5 + half tissue level): "
          f"IoU min {min(ious):.3f}, mean {np.mean(ious):.3f}")


def main() -> int:
    print("## bench_sim: the simulator (us_sim_bridge)")
    bench_render()
    bench_world()
    bench_node()
    bench_physics_truth()
    return 0


if __name__ == "__main__":
    sys.exit(main())
