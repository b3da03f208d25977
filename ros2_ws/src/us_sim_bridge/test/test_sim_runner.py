"""SimRunner without DDS: the clock across resets, command and hand-wrench timeouts, output schedule, pacing.

A scripted stand-in for SimWorld records what the runner asks of it, so every rule is checked
step by step (the real world is covered by test_world and the sim_node tests).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from us_common.geometry import Pose
from us_sim_bridge.scenario import generate_scenarios
from us_sim_bridge.sim_runner import RunnerConfig, SimRunner

STEP_NS = 2_000_000  # 500 Hz


@dataclass
class _Config:
    physics_rate_hz: float = 500.0


class FakeWorld:
    """The part of SimWorld the runner uses; records commands, hand wrenches and renders."""

    def __init__(self, unreachable: bool = False) -> None:
        self.config = _Config()
        self.dt = 1.0 / self.config.physics_rate_hz
        self.step_count = 0
        self.commands: list[np.ndarray] = []
        self.hands: list[np.ndarray] = []
        self.renders = 0
        self.unreachable = unreachable

    def reset(self, scenario) -> None:
        if self.unreachable:
            raise ValueError("outside the robot's workspace")
        self.step_count = 0

    def step(self, qdot) -> None:
        self.commands.append(np.array(qdot, dtype=float))
        self.step_count += 1

    def apply_hand_wrench(self, force, torque) -> None:
        self.hands.append(np.concatenate([force, torque]))

    def joint_state(self):
        return np.zeros(7), np.zeros(7), np.zeros(7)

    def wrench_probe(self) -> np.ndarray:
        return np.zeros(6)

    def probe_pose_world(self) -> Pose:
        return Pose(np.zeros(3), np.eye(3))

    def render(self) -> str:
        self.renders += 1
        return f"frame {self.renders}"


SCENARIO = generate_scenarios(1, 0)[0]


def runner(world: FakeWorld, **config) -> SimRunner:
    r = SimRunner(world, RunnerConfig(**{"steps_per_state": 2, "image_rate_hz": 100.0, **config}))
    r.reset(SCENARIO)
    return r


def test_nothing_steps_before_the_first_reset():
    world = FakeWorld()
    r = SimRunner(world)
    assert r.step().state is None and world.commands == []
    assert r.set_command([0.1] * 7) is None  # kept, but no world to apply it to


def test_the_clock_goes_on_across_resets():
    world = FakeWorld()
    r = runner(world)
    assert r.now_ns() == 0
    for _ in range(10):
        r.step()
    assert r.now_ns() == 10 * STEP_NS
    first = r.reset(SCENARIO)
    assert first.ns == 11 * STEP_NS == r.now_ns()  # one step after the end, world back at t = 0
    r.step()
    assert r.now_ns() == 12 * STEP_NS
    with pytest.raises(ValueError):
        SimRunner(FakeWorld(unreachable=True)).reset(SCENARIO)


def test_a_clock_grid_starts_each_placement_at_its_next_multiple():
    world = FakeWorld()
    r = runner(world, reset_clock_grid_s=0.1)
    assert r.now_ns() == 0  # the first placement starts at 0
    for steps in (10, 3):  # however long the placement before ran
        for _ in range(steps):
            r.step()
        assert r.reset(SCENARIO).ns == 100_000_000
        r = runner(FakeWorld(), reset_clock_grid_s=0.1)
    for _ in range(50):  # ends exactly on a multiple: the next one (the clock never stands still)
        r.step()
    assert r.reset(SCENARIO).ns == 200_000_000
    with pytest.raises(ValueError):
        RunnerConfig(reset_clock_grid_s=-1.0)


def test_a_clock_base_starts_every_placement_at_or_after_it():
    r = runner(FakeWorld(), reset_clock_grid_s=0.1, reset_clock_base_s=4.0)
    assert r.now_ns() == 0  # the start-up placement
    for expected in (4_000_000_000, 4_100_000_000, 4_200_000_000):  # then the base and the grid after it
        r.step()
        assert r.reset(SCENARIO).ns == expected
    with pytest.raises(ValueError):
        RunnerConfig(reset_clock_base_s=-1.0)


def test_outputs_follow_the_state_and_image_schedules():
    world = FakeWorld()
    r = runner(world)  # state every 2 steps, images every 10 ms = 5 steps
    outputs = [r.step() for _ in range(10)]
    assert [o.state is not None for o in outputs] == [False, True] * 5
    assert [o.state.ns for o in outputs if o.state] == [2 * STEP_NS, 4 * STEP_NS, 6 * STEP_NS, 8 * STEP_NS,
                                                        10 * STEP_NS]
    images = [(k, o.image, o.image_ns) for k, o in enumerate(outputs, start=1) if o.image is not None]
    # the first image at the first step, then on the 10 ms grid of sim time from the reset
    assert images == [(1, "frame 1", STEP_NS), (5, "frame 2", 5 * STEP_NS), (10, "frame 3", 10 * STEP_NS)]
    no_images = runner(FakeWorld(), image_rate_hz=0.0)
    assert all(no_images.step().image is None for _ in range(20))


def test_images_start_at_the_image_start_after_each_later_reset():
    r = runner(FakeWorld())  # images every 10 ms = 5 steps
    r.set_image_start(0.03)  # 15 steps; applies from the next reset
    assert r.step().image is not None  # the start-up placement keeps its images from its reset
    start = r.reset(SCENARIO).ns
    outputs = [r.step() for _ in range(25)]
    images = [o.image_ns - start for o in outputs if o.image is not None]
    assert images == [15 * STEP_NS, 20 * STEP_NS, 25 * STEP_NS]  # then on the image grid from the start
    r.set_image_start(0.0)
    r.reset(SCENARIO)
    assert r.step().image is not None
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            r.set_image_start(bad)


def test_a_command_holds_until_its_timeout_and_bad_ones_stop_the_arm():
    world = FakeWorld()
    r = runner(world, command_timeout_s=0.01)  # 5 steps
    command = np.arange(7) * 0.1
    assert r.set_command(command) is None
    for _ in range(8):
        r.step()
    moving = [bool(np.any(c)) for c in world.commands]
    assert moving == [True] * 6 + [False] * 2  # fresh for 10 ms of sim time (5 steps after it came, inclusive)
    assert "7 finite" in r.set_command([0.1] * 6)
    assert "7 finite" in r.set_command([0.1, float("nan"), 0, 0, 0, 0, 0])
    r.step()
    assert not np.any(world.commands[-1])
    r.set_command(command)
    r.reset(SCENARIO)  # a reset clears the command
    r.step()
    assert not np.any(world.commands[-1])


def test_the_hand_lets_go_after_its_timeout():
    world = FakeWorld()
    r = runner(world, hand_wrench_timeout_s=0.01)
    assert r.set_hand_wrench([1.0, 0, 0], [0, 0, 0]) is None
    assert "finite" in r.set_hand_wrench([np.inf, 0, 0], [0, 0, 0])
    np.testing.assert_array_equal(world.hands, [[1.0, 0, 0, 0, 0, 0]])
    for _ in range(6):  # checked before each step: held while at most 10 ms old
        r.step()
    assert len(world.hands) == 1
    r.step()
    np.testing.assert_array_equal(world.hands[-1], np.zeros(6))  # released once


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


def test_pacing_follows_the_real_time_factor_and_never_bursts_to_catch_up():
    world, clock = FakeWorld(), FakeClock()
    r = SimRunner(world, RunnerConfig(real_time_factor=0.5), clock=clock, sleep=clock.sleep)
    r.reset(SCENARIO)
    r.pace()  # anchors
    for _ in range(10):
        r.step()
    r.pace()
    assert clock.sleeps == [pytest.approx(10 * 0.002 / 0.5)]  # 20 ms of sim time at half speed
    clock.now += 5.0  # starved for 5 s: the anchor moves instead of running 5 s of sim time flat out
    r.step()
    r.pace()
    r.step()
    r.pace()
    assert clock.sleeps[1:] == [pytest.approx(0.002 / 0.5)]
    r.set_real_time_factor(0.0)
    for _ in range(10):
        r.step()
    r.pace()
    assert len(clock.sleeps) == 2  # as fast as possible: no sleeping
    with pytest.raises(ValueError):
        r.set_real_time_factor(-1.0)


def test_run_publishes_every_step_until_stopped():
    world, clock = FakeWorld(), FakeClock()
    r = SimRunner(world, RunnerConfig(real_time_factor=0.0), clock=clock, sleep=clock.sleep)
    outputs = []
    r.reset(SCENARIO)
    r.run(lambda: len(outputs) >= 7, outputs.append)
    assert len(outputs) == 7 == world.step_count


def test_run_holds_still_at_the_pause_time_and_goes_on_when_it_moves():
    world, clock = FakeWorld(), FakeClock()
    r = SimRunner(world, RunnerConfig(real_time_factor=0.0), clock=clock, sleep=clock.sleep)
    r.reset(SCENARIO)
    r.set_pause_at(0.010)  # 5 steps: it holds at the first state sample at or after it (2 steps per state)
    outputs = []
    r.run(lambda: len(clock.sleeps) >= 3, outputs.append)
    assert world.step_count == 6 and len(outputs) == 6 and r.paused and outputs[-1].state is not None
    assert r.scenario_time_s() == pytest.approx(0.012)
    r.set_pause_at(0.004)  # already passed: still paused
    assert r.paused
    r.set_pause_at(-1.0)  # never: it goes on
    assert not r.paused
    r.run(lambda: len(outputs) >= 9, outputs.append)
    assert world.step_count == 9
    r.set_pause_at(0.0)  # passed, between two state samples: it holds at the next one
    r.run(lambda: r.paused, outputs.append)
    assert world.step_count == 10
    r.set_pause_at(0.0)
    r.reset(SCENARIO)  # a reset with pause_at 0 holds at the placement's t = 0
    assert r.paused and world.step_count == 0
    held = []  # while it holds still, `run` says so every loop
    r.run(lambda: len(held) >= 2, outputs.append, lambda: held.append(r.now_ns()))
    assert world.step_count == 0 and held == [r.now_ns()] * 2


def test_a_clock_jump_moves_the_stamps_but_not_the_timeouts_or_the_image_schedule():
    world = FakeWorld()
    r = runner(world, command_timeout_s=0.01)  # 5 steps; images every 5 steps
    r.step()
    r.set_command(np.ones(7))
    for jump_s, sign in ((5.0, 1), (-7.0, -1)):
        before = r.now_ns()
        r.jump_clock(jump_s)
        assert r.now_ns() - before == round(jump_s * 1e9)
    outputs = [r.step() for _ in range(10)]
    moving = [bool(np.any(c)) for c in world.commands[1:]]
    assert moving == [True] * 6 + [False] * 4  # fresh for 10 ms of steps after it came, jumps or not
    images = [o.image_ns for o in outputs if o.image is not None]
    assert len(images) == 2 and images[1] - images[0] == 5 * STEP_NS  # no burst of images after a jump
    assert images[0] < 0  # the clock went back 2 s past zero
    with pytest.raises(ValueError):
        r.jump_clock(float("nan"))
