"""Benchmark: admittance controller update time per cycle (admittance law + Pinocchio FK/Jacobian + IK).

Runs the ROS-free `AdmittanceController` in closed loop against the PyBullet simulator
(`us_sim_bridge.world.SimWorld`, physics at 500 Hz, two steps per 250 Hz control cycle) and times
only `controller.step` (inputs are set before the timer starts). Cases: hand guiding under a
lateral hand force, tracking a moving target on the phantom, hold, and the post-fault retraction.
Also times the pieces alone. Prints a markdown table; the budget is 4 ms per cycle (250 Hz).
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from us_admittance.controller import AdmittanceController
from us_admittance.kinematics import PandaProbeKinematics, matrix_to_quaternion
from us_admittance.params import AdmittanceParams
from us_common.robot_description import panda_probe_urdf_path
from us_sim_bridge.world import SimConfig, SimWorld

CYCLES = int(os.environ.get("BENCH_ADMITTANCE_CYCLES", "1500"))
BUDGET_MS = 4.0


def run_case(world: SimWorld, kin: PandaProbeKinematics, mode: str, cycles: int, setup=None, each=None) -> np.ndarray:
    """(cycles, 2) wall-clock and thread-CPU milliseconds of `controller.step` in closed loop."""
    world.reset(seed=3)
    params = AdmittanceParams(mode=mode)
    controller = AdmittanceController(params, kin)
    names = list(world.joint_names)
    steps_per_cycle = int(round(params.dt / world.dt))
    if setup is not None:
        setup(world, controller)
    times = []
    for i in range(cycles):
        t = world.time_s
        controller.set_joint_state(names, world.joint_positions(), t)
        controller.set_wrench(world.wrench_probe(), "probe", t)
        if each is not None:
            each(world, controller, i, t)
        t0, c0 = time.perf_counter(), time.thread_time()
        out = controller.step(t)
        times.append((time.perf_counter() - t0, time.thread_time() - c0))
        for _ in range(steps_per_cycle):
            world.step(out.qdot)
    return np.array(times[50:]) * 1e3  # (wall, CPU) ms; skip activation and tare


def piece_times(kin: PandaProbeKinematics, world: SimWorld) -> dict[str, np.ndarray]:
    controller = AdmittanceController(AdmittanceParams(mode="hand_guiding"), kin)
    q = world.joint_positions()
    state = kin.evaluate(q)
    twist = np.array([0.01, 0.0, -0.005, 0.0, 0.05, 0.0])
    out: dict[str, list[float]] = {"FK + Jacobian (Pinocchio)": [], "IK solve (DLS + limits + null space)": [],
                                   "admittance law step": []}
    law = controller.law
    p = controller.params
    law.set_gains(np.array(p.mass), np.array(p.free_damping), np.zeros(6))
    clocks = (time.perf_counter, time.thread_time)
    for _ in range(CYCLES):
        t0 = [c() for c in clocks]
        state = kin.evaluate(q)
        t1 = [c() for c in clocks]
        controller.ik.solve(q, state.jacobian_world, twist)
        t2 = [c() for c in clocks]
        law.step(np.array([0.5, 0.0, -1.0, 0.0, 0.0, 0.0]), np.zeros(6))
        t3 = [c() for c in clocks]
        out["FK + Jacobian (Pinocchio)"].append(np.subtract(t1, t0))
        out["IK solve (DLS + limits + null space)"].append(np.subtract(t2, t1))
        out["admittance law step"].append(np.subtract(t3, t2))
    return {k: np.array(v) * 1e3 for k, v in out.items()}


def main() -> int:
    kin = PandaProbeKinematics(panda_probe_urdf_path())
    world = SimWorld(SimConfig())
    try:
        def hand(world, controller):
            world.apply_hand_wrench([3.0, 1.0, 0.0])

        def tracking_target(world, controller, i, t):
            if i == 0:
                tracking_target.start = world.probe_pose_world()
            start = tracking_target.start
            offset = 0.01 * np.array([np.sin(0.5 * t), 1 - np.cos(0.5 * t), 0.0])
            controller.set_target(start.position + offset, matrix_to_quaternion(start.rotation), "world", t)

        def spike(world, controller, i, t):
            if i == 100:  # the hand shoves the probe into the tissue: above the 20 N limit
                world.apply_hand_wrench([0.0, 0.0, -25.0])
            if i == 110:
                world.apply_hand_wrench([0.0, 0.0, 0.0])

        cases = {
            "hand_guiding (3 N hand force)": run_case(world, kin, "hand_guiding", CYCLES, setup=hand),
            "tracking (moving target)": run_case(world, kin, "tracking", CYCLES, each=tracking_target),
            "hold": run_case(world, kin, "hold", CYCLES),
            "force fault (retract, then stopped)": run_case(world, kin, "hand_guiding", CYCLES, each=spike),
        }
        pieces = piece_times(kin, world)
    finally:
        world.close()

    print(f"Admittance controller update time per cycle ({CYCLES} cycles per case, closed loop on the "
          f"simulator, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}). Wall = elapsed time "
          "(includes preemption by other processes); CPU = this thread's CPU time (the controller's own cost).\n")
    print("| case | wall median (ms) | wall p99 (ms) | CPU median (ms) | CPU p99 (ms) | cycles > 4 ms | "
          "rate at CPU p99 (Hz) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    worst_cpu_p99 = 0.0
    for name, ms in {**cases, **pieces}.items():
        wall, cpu = ms[:, 0], ms[:, 1]
        cpu_p99 = float(np.percentile(cpu, 99))
        if name in cases:
            worst_cpu_p99 = max(worst_cpu_p99, cpu_p99)
        over = 100.0 * float(np.mean(wall > BUDGET_MS))
        print(f"| {name} | {np.median(wall):.3f} | {np.percentile(wall, 99):.3f} | {np.median(cpu):.3f} | "
              f"{cpu_p99:.3f} | {over:.1f} % | {1000.0 / max(cpu_p99, 1e-3):.0f} |")
    verdict = "meets" if worst_cpu_p99 <= BUDGET_MS else "MISSES"
    print(f"\nWorst full-cycle CPU p99 {worst_cpu_p99:.3f} ms: {verdict} the {BUDGET_MS:g} ms budget of 250 Hz.")
    return 0 if worst_cpu_p99 <= BUDGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
