"""The simulation runtime (ROS-free): stepping loop, input timeouts, real-time pacing, the sim clock.

`SimRunner` drives a `SimWorld`: each `step` applies the latest joint velocity command (zero once
it is older than ``command_timeout_s`` of sim time), releases the hand wrench once it is older
than ``hand_wrench_timeout_s``, advances the physics one step and returns what is due for
publishing (the state every ``steps_per_state`` steps, an image every ``image_period_ns``).
`run` repeats that, paced to ``real_time_factor`` x wall time (0: as fast as possible), until told
to stop; it holds still while paused (`set_pause_at`: at a given scenario time); a placement's images
may start some time after its reset (`set_image_start`). The sim clock (`now_ns`) restarts with the world at each `reset` but never goes back: it
continues one physics step after the end of the previous scenario (or at the next multiple of
``reset_clock_grid_s``). The sim node only converts
messages and calls this; the inputs may come from other threads (one lock guards the world).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from us_common.geometry import Pose

from .scenario import Scenario
from .ultrasound_renderer import RenderResult
from .world import SimWorld

_NEVER = -(1 << 62)  # the time of an input that never came (ns)
LAGGING_S = 0.25  # this far behind real time (CPU starved), pacing restarts instead of catching up


@dataclass(frozen=True)
class StateSample:
    """The rig at one instant of sim time (ns): joints (rad, rad/s, N m), F/T reading, probe pose."""

    ns: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    wrench: np.ndarray  # (6,) probe frame, see us_sim_bridge.ft_sensor
    probe_pose: Pose  # the probe frame in world


@dataclass(frozen=True)
class StepOutput:
    """What one step made due: a state sample, an image (with its sim time, ns), or neither."""

    state: StateSample | None = None
    image: RenderResult | None = None
    image_ns: int = 0


@dataclass(frozen=True)
class RunnerConfig:
    """Timing of the run (sim time unless said otherwise)."""

    steps_per_state: int = 2
    image_rate_hz: float = 30.0  # 0: no images
    command_timeout_s: float = 0.1
    hand_wrench_timeout_s: float = 0.1
    real_time_factor: float = 1.0  # 0: as fast as possible
    reset_clock_grid_s: float = 0.0  # > 0: each reset starts the clock at the next multiple of this
    reset_clock_base_s: float = 0.0  # no reset starts the clock before this

    def __post_init__(self) -> None:
        if self.steps_per_state < 1:
            raise ValueError(f"steps_per_state must be >= 1, got {self.steps_per_state}")
        if not (self.image_rate_hz >= 0 and self.command_timeout_s > 0 and self.hand_wrench_timeout_s > 0
                and self.real_time_factor >= 0 and self.reset_clock_grid_s >= 0 and self.reset_clock_base_s >= 0):
            raise ValueError(f"invalid runner timing {self}")


class SimRunner:
    """Steps a world with the latest inputs, paces it to real time and keeps its sim clock.

    Each `step` applies the latest joint velocity command (zero once older than
    ``command_timeout_s``), releases the hand wrench once older than ``hand_wrench_timeout_s`` and
    returns what is due for publishing; `run` repeats that paced to ``real_time_factor``. The sim
    clock restarts with each `reset` but never goes back. Inputs may come from other threads (one
    lock guards the world).

    Args:
        world: the world to drive (not yet reset: nothing steps before the first `reset`).
        config: timing.
        clock: wall clock (s) for pacing.
        sleep: how to wait (s) for pacing.
    """

    def __init__(self, world: SimWorld, config: RunnerConfig = RunnerConfig(),
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        self.world = world
        self.config = config
        self._clock, self._sleep = clock, sleep
        self._lock = threading.Lock()
        self._step_ns = 1e9 / world.config.physics_rate_hz
        self._image_period_ns = round(1e9 / config.image_rate_hz) if config.image_rate_hz > 0 else 0
        self._loaded = False
        self._offset_ns = 0  # sim clock at the world's t = 0
        self._command = np.zeros(7)
        self._command_ns = _NEVER
        self._hand_ns = _NEVER
        self._hand_on = False
        self._next_image_ns = 0
        self._rtf = config.real_time_factor
        self._pace_anchor: tuple[float, int] | None = None
        self._pause_at_steps = -1  # world steps at which stepping pauses (< 0: never)
        self._image_start_ns = 0  # the first image of a placement this long after its reset

    @property
    def loaded(self) -> bool:
        """True once a scenario is loaded."""
        return self._loaded

    def now_ns(self) -> int:
        """The sim clock (ns): what /clock publishes."""
        return self._offset_ns + round(self.world.step_count * self._step_ns)

    def scenario_time_s(self) -> float:
        """Sim time since the last reset (s)."""
        return self.world.step_count * self._step_ns * 1e-9

    @property
    def paused(self) -> bool:
        """True while stepping holds at the pause time (`set_pause_at`): at the first state sample at or
        after it, so the last state published is the instant it holds still at."""
        steps = self.world.step_count
        return self._loaded and 0 <= self._pause_at_steps <= steps and steps % self.config.steps_per_state == 0

    def set_pause_at(self, scenario_time_s: float) -> None:
        """Hold still once the scenario time (since the last reset) reaches ``scenario_time_s`` (at the first
        state sample at or after it); < 0: never.

        A pause time already passed pauses at the next state sample; a later one (or < 0) lets the
        stepping go on.
        """
        with self._lock:
            self._pause_at_steps = -1 if scenario_time_s < 0 else round(scenario_time_s * 1e9 / self._step_ns)
            self._pace_anchor = None

    def set_image_start(self, scenario_time_s: float) -> None:
        """From the next `reset` on, the first image comes at ``scenario_time_s`` after it (then every image
        period), none before: a client that does not need the first images of a placement (the scan's
        settling) spares the graph their work.

        Raises:
            ValueError: a negative or non-finite time.
        """
        if not (math.isfinite(scenario_time_s) and scenario_time_s >= 0):
            raise ValueError(f"the image start must be a finite time >= 0 s, got {scenario_time_s}")
        with self._lock:
            self._image_start_ns = round(scenario_time_s * 1e9)

    # ------------------------------------------------------------------ inputs
    def set_command(self, joint_velocities) -> str | None:
        """Take a joint velocity command (7, rad/s); returns why it was refused, or None.

        A refused command (wrong length, NaN / inf) counts as a zero command: the arm holds still.
        """
        values = np.asarray(joint_velocities, dtype=float)
        ok = values.shape == (7,) and bool(np.all(np.isfinite(values)))
        with self._lock:
            self._command = values if ok else np.zeros(7)
            self._command_ns = self.now_ns()
        return None if ok else f"need 7 finite joint velocities (rad/s), got {values.tolist()}; holding still"

    def set_hand_wrench(self, force_world, torque_world) -> str | None:
        """Take the hand's wrench on the probe, held until ``hand_wrench_timeout_s`` passes without a new one.

        Args:
            force_world: the force (3,) (N, world frame, at the probe origin).
            torque_world: the torque (3,) (N m, world frame, about the probe origin).

        Returns:
            Why it was refused (not six finite numbers), or None.
        """
        values = np.concatenate([np.asarray(force_world, dtype=float), np.asarray(torque_world, dtype=float)])
        if values.shape != (6,) or not np.all(np.isfinite(values)):
            return f"need a finite force and torque, got {values.tolist()}"
        with self._lock:
            if self._loaded:
                self.world.apply_hand_wrench(values[:3], values[3:])
                self._hand_on = True
            self._hand_ns = self.now_ns()
        return None

    def jump_clock(self, delta_s: float) -> None:
        """Make the sim clock jump by ``delta_s`` (s, either way) at once (fault injection: a clock step).

        Everything the runner times (the command and hand timeouts, the next image, the pacing)
        moves with it, so only what /clock and the stamps say changes.
        """
        if not math.isfinite(delta_s):
            raise ValueError(f"a clock jump must be finite, got {delta_s!r}")
        delta_ns = round(delta_s * 1e9)
        with self._lock:
            self._offset_ns += delta_ns
            self._command_ns += delta_ns
            self._hand_ns += delta_ns
            self._next_image_ns += delta_ns
            self._pace_anchor = None

    def move_patient(self, shift_xy_m, turn_rad: float, speed_mps: float, angular_speed_radps: float) -> None:
        """`SimWorld.move_patient` between two steps."""
        with self._lock:
            self.world.move_patient(shift_xy_m, turn_rad, speed_mps, angular_speed_radps)

    def set_real_time_factor(self, factor: float) -> None:
        """Pace at ``factor`` x real time from now on (0: as fast as possible)."""
        if not factor >= 0:
            raise ValueError(f"real_time_factor must be >= 0, got {factor}")
        with self._lock:
            self._rtf = float(factor)
            self._pace_anchor = None

    # ------------------------------------------------------------------ reset
    def reset(self, scenario: Scenario) -> StateSample:
        """Load a scenario (the world at its start pose, inputs cleared); returns the first state.

        The clock goes on from one step after the previous scenario's end, or from the next whole
        multiple of ``reset_clock_grid_s`` after that (so that a placement's sim times do not depend
        on how long the sim ran before it), and never from before ``reset_clock_base_s``. A power-of-
        two base that the grid divides keeps every placement's times in one binade of float64
        (for fewer than base / grid resets): a time in seconds then rounds the same way in each, so
        the k-th placement computes what the first would, to the bit, in every node that turns its
        stamps into seconds translation-exactly (`us_common.ros.conversions.ns_to_s`).

        Raises:
            ValueError: the scenario is invalid or out of reach; the world stays as it was.
        """
        with self._lock:
            end_ns = self.now_ns()
            self.world.reset(scenario)
            if self._loaded:
                self._offset_ns = end_ns + round(self._step_ns)
                grid_ns = round(self.config.reset_clock_grid_s * 1e9)
                if grid_ns > 0:  # the next whole multiple: a placement's times do not depend on the past
                    self._offset_ns = -(-self._offset_ns // grid_ns) * grid_ns
                self._offset_ns = max(self._offset_ns, round(self.config.reset_clock_base_s * 1e9))
            self._loaded = True
            self._command = np.zeros(7)
            self._command_ns = _NEVER
            self._hand_on = False
            self._next_image_ns = self.now_ns() + self._image_start_ns
            self._pace_anchor = None
            return self._state()

    # ------------------------------------------------------------------ stepping
    def _state(self) -> StateSample:
        position, velocity, effort = self.world.joint_state()
        return StateSample(self.now_ns(), position, velocity, effort, self.world.wrench_probe(),
                           self.world.probe_pose_world())

    def step(self) -> StepOutput:
        """One physics step with the current inputs; returns what is due (nothing before a reset)."""
        with self._lock:
            if not self._loaded:
                return StepOutput()
            now = self.now_ns()
            fresh = now - self._command_ns <= self.config.command_timeout_s * 1e9
            if self._hand_on and now - self._hand_ns > self.config.hand_wrench_timeout_s * 1e9:
                self.world.apply_hand_wrench(np.zeros(3), np.zeros(3))
                self._hand_on = False
            self.world.step(self._command if fresh else np.zeros(7))
            now = self.now_ns()
            state = self._state() if self.world.step_count % self.config.steps_per_state == 0 else None
            if self._image_period_ns and now >= self._next_image_ns:
                self._next_image_ns += self._image_period_ns
                return StepOutput(state, self.world.render(), now)
            return StepOutput(state)

    def pace(self) -> None:
        """Sleep so that sim time runs at ``real_time_factor`` x wall time (no catch-up bursts)."""
        with self._lock:
            rtf, now_ns, wall = self._rtf, self.now_ns(), self._clock()
            if rtf <= 0:
                return
            if self._pace_anchor is None:
                self._pace_anchor = (wall, now_ns)
                return
            wall0, sim0 = self._pace_anchor
            ahead = wall0 + (now_ns - sim0) * 1e-9 / rtf - wall
            if ahead < -LAGGING_S:
                self._pace_anchor = (wall, now_ns)
        if ahead > 0.001:
            self._sleep(ahead)

    def run(self, stopped: Callable[[], bool], publish: Callable[[StepOutput], None],
            holding: Callable[[], None] = lambda: None) -> None:
        """Step, hand each output to ``publish`` and pace, until ``stopped()`` (waits for a reset).

        Args:
            stopped: returns True to end the loop.
            publish: called with each step's output.
            holding: called every 5 ms (wall) while a loaded world holds still at its pause time.
        """
        while not stopped():
            if not self._loaded or self.paused:
                if self._loaded:
                    holding()
                self._sleep(0.005)
                self._pace_anchor = None
                continue
            publish(self.step())
            self.pace()
