"""The simulator's logic around :class:`sim.world.World`: commands queued by the tick they
are stamped for, and the messages each tick produces. No bus and no wall clock here.

Sim time is monotonic across resets: a reset restarts the world's own clock at 0, and the
core adds the time already elapsed so stamps never go backwards on the bus.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from dataclasses import dataclass, field

from schemas import messages as m
from schemas import topics as T
from sim import messages
from sim.errors import SimError
from sim.world import World

log = logging.getLogger(__name__)

Output = tuple[T.Topic, m.Message]


@dataclass
class SimulatorCore:
    world: World
    camera_rate_hz: float = 5.0
    ground_truth_rate_hz: float = 5.0
    color_encoding: str = "png"
    mode: str = "realtime"
    paused: bool = False
    late_commands: int = 0
    rejected_commands: int = 0
    _offset_ns: int = 0
    _queue: list[tuple[int, int, m.JointCommand]] = field(default_factory=list)
    _arrivals: itertools.count = field(default_factory=itertools.count)
    _task: str | None = None
    _config_name: str | None = None

    # ------------------------------------------------------------------ time
    @property
    def period_ns(self) -> int:
        return self.world.config.control_period_ns

    @property
    def now_ns(self) -> int:
        return self._offset_ns + self.world.time_ns

    @property
    def loaded(self) -> bool:
        return self._task is not None

    # ------------------------------------------------------------------ inputs
    def reset(self, task: str, *, config: str | None = None, seed: int | None = None) -> list[Output]:
        """Load a task configuration; returns the first tick's messages."""
        elapsed = self.now_ns + (self.period_ns if self.loaded else 0)
        cfg = self.world.reset(task, config=config, seed=seed)
        self._offset_ns = elapsed
        self._queue.clear()
        self._task, self._config_name = task, cfg.name
        return self._outputs(first=True)

    def enqueue(self, command: m.JointCommand) -> None:
        if len(command.joint_names) != len(command.joint_positions_rad):
            self.rejected_commands += 1
            log.warning("joint command with %d names and %d positions dropped", len(command.joint_names), len(command.joint_positions_rad))
            return
        heapq.heappush(self._queue, (command.stamp_ns, next(self._arrivals), command))

    def has_command_for_now(self) -> bool:
        return any(stamp == self.now_ns for stamp, _, _ in self._queue)

    def _apply_due(self) -> None:
        while self._queue and self._queue[0][0] <= self.now_ns:
            stamp, _, cmd = heapq.heappop(self._queue)
            if stamp < self.now_ns:
                self.late_commands += 1
            try:
                self.world.apply(messages.joint_targets_from_command(cmd))
            except SimError as exc:
                self.rejected_commands += 1
                log.warning("joint command stamped %d rejected: %s", stamp, exc)

    # ------------------------------------------------------------------ stepping
    def tick(self) -> list[Output]:
        """Apply the commands due now, advance one control period, return its messages."""
        self._apply_due()
        self.world.step()
        return self._outputs(first=False)

    def _every(self, rate_hz: float, first: bool) -> bool:
        if rate_hz <= 0:
            return False
        if first:
            return True
        period_ticks = max(1, round(1e9 / rate_hz / self.period_ns))
        return self.world.tick % period_ticks == 0

    def _outputs(self, *, first: bool) -> list[Output]:
        stamp = self.now_ns
        out: list[Output] = [
            (T.CLOCK, m.Clock(stamp_ns=stamp, paused=self.paused, mode=self.mode, control_period_ns=self.period_ns)),
            (T.ROBOT_STATE, self.robot_state_message()),
        ]
        if self._every(self.camera_rate_hz, first) and self.world._camera_config is not None:
            out.append((T.HEAD_IMAGE, self.camera_message()))
        if self._every(self.ground_truth_rate_hz, first):
            out.append((T.GROUND_TRUTH, self.ground_truth_message()))
        return out

    # ------------------------------------------------------------------ messages
    # sim.messages converts; the core only puts its monotonic stamp on the result.
    def robot_state_message(self) -> m.RobotState:
        msg = messages.robot_state_message(self.world.robot_state())
        msg.stamp_ns = self.now_ns
        return msg

    def camera_message(self) -> m.CameraImage:
        return messages.camera_image_message(self.world, self.world.render(), stamp_ns=self.now_ns, color_encoding=self.color_encoding)

    def ground_truth_message(self) -> m.GroundTruthPoses:
        msg = messages.ground_truth_message(self.world)
        msg.stamp_ns = self.now_ns
        return msg
