"""The simulator's logic around :class:`sim.world.World`: commands queued by the tick they
are stamped for, the lockstep condition, and the messages each tick produces. No bus and no
wall clock here.

Ticks and stamps. The state published at sim time ``t`` is the world after the step that
ended at ``t``. A joint command stamped ``s`` is applied at tick ``s``: its targets are set
just before the step that starts at ``s``, so it first shows in the state stamped
``s + period``. An executor that answers the state stamped ``t`` stamps its command
``t + period`` (one control period of latency, as on a real robot).

Lockstep. Before stepping from ``t`` the lockstep simulator waits for the answer to the
state it has just published: a command stamped ``t + period`` that arrived after that state
was published (the executor sends an empty ``hold`` command when it has nothing to move).
Every command the step from ``t`` uses is stamped ``<= t``: it answered an earlier state the
simulator already waited for, or it was queued before its tick (a scripted stream; one that
arrives after its tick is applied late and counted in ``late_commands``). So the
state stream is a function of the task configuration and the command stream, not of process
speed. A command queued ahead never counts as an answer, so it cannot let the simulator run
ahead of the executor. :meth:`SimulatorCore.lockstep_ready` is that condition; the service
re-announces the clock while it waits (see ``services.simulator.__main__``).

Sim time is monotonic across resets: a reset restarts the world's own clock at 0, and the
core adds the time already elapsed (plus one period) so stamps never go backwards or repeat
on the bus. Commands stamped at or before a reset's first tick answer states of the previous
episode; they are dropped (``stale_commands``), never applied to the new one.
"""

from __future__ import annotations

import heapq
import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from schemas import messages as m
from schemas import topics as T
from schemas.geometry import Vector3
from sim import messages
from sim.errors import SimError
from sim.world import World

log = logging.getLogger(__name__)

Output = tuple[T.Topic, m.Message]
Mode = Literal["realtime", "fast", "lockstep"]


@dataclass
class SimulatorCore:
    """One world, its command queue and its outputs. Feed inputs in bus order."""

    world: World
    camera_rate_hz: float = 5.0
    ground_truth_rate_hz: float = 5.0
    color_encoding: str = "png"
    mode: Mode = "realtime"
    paused: bool = False
    #: commands applied after the tick they were stamped for (they arrived too late)
    late_commands: int = 0
    #: commands with a bad shape or refused by the world
    rejected_commands: int = 0
    #: commands stamped for a tick of an episode that a reset has ended
    stale_commands: int = 0
    _offset_ns: int = 0
    _episode_start_ns: int = 0
    #: (stamp_ns, arrival index, command), a heap: by tick, then in arrival order
    _queue: list[tuple[int, int, m.JointCommand]] = field(default_factory=list)
    _arrivals: int = 0
    #: arrival index of the first command that came after the latest state was published
    _answers_from: int = 0
    _task: str | None = None
    #: what the head camera's reported position is off by (torso frame, m): a calibration error
    #: an experiment puts in (``camera_error``); a reset clears it
    camera_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ time
    @property
    def period_ns(self) -> int:
        return self.world.config.control_period_ns

    @property
    def now_ns(self) -> int:
        """Sim time of the state last published (monotonic across resets)."""
        return self._offset_ns + self.world.time_ns

    @property
    def loaded(self) -> bool:
        return self._task is not None

    @property
    def queued_commands(self) -> int:
        return len(self._queue)

    # ------------------------------------------------------------------ inputs
    def reset(self, task: str, *, config: str | None = None, seed: int | None = None) -> list[Output]:
        """Load a task configuration; returns the first tick's messages (stamped one period
        after the last state of the previous episode, or 0 for the first load).

        Raises :class:`sim.errors.SimError` (and leaves the current episode running) for an
        unknown task or configuration."""
        elapsed_ns = self.now_ns + (self.period_ns if self.loaded else 0)
        self.world.reset(task, config=config, seed=seed)
        self._offset_ns = elapsed_ns
        self._episode_start_ns = elapsed_ns
        self._queue.clear()
        self._task = task
        self.camera_error_m = (0.0, 0.0, 0.0)
        return self._outputs(first=True)

    def assist(self, name: str, offset_m: tuple[float, float, float]) -> np.ndarray:
        """A person moves object ``name`` by hand, by ``offset_m`` (torso frame, at most
        :data:`schemas.messages.MAX_ASSIST_M`), and lets go of it at rest: the assembly
        experiment's scripted assistant (docs/algorithms.md section 8.10). Returns the new
        torso_from_object. Raises :class:`sim.errors.SimError` for a larger move or an object
        that is not there."""
        problem = m.assist_offset_problem(offset_m)
        if problem:
            raise SimError(problem)
        if not self.loaded:
            raise SimError("no task is loaded")
        pose = self.world.object_pose(name)  # a WorldError (a SimError) names the objects there are
        pose[:3, 3] += np.asarray(offset_m, dtype=float)
        self.world.set_object_pose(name, pose)
        return pose

    def set_camera_error(self, offset_m: tuple[float, float, float]) -> None:
        """From now on the head camera's images report its position ``offset_m`` (torso frame)
        away from the true one, as a miscalibrated camera would: the scene is rendered from the
        true pose, so perception places everything it sees ``offset_m`` off, while the robot's
        own state stays true (the peg-in-hole experiment's first insertion, docs/algorithms.md section 8.11).
        Zero clears it. Raises :class:`sim.errors.SimError` beyond
        :data:`schemas.messages.MAX_CAMERA_ERROR_M`."""
        problem = m.camera_error_problem(offset_m)
        if problem:
            raise SimError(problem)
        self.camera_error_m = tuple(float(v) for v in offset_m)  # type: ignore[assignment]

    def enqueue(self, command: m.JointCommand) -> None:
        """Queue ``command`` for the tick it is stamped for."""
        if len(command.joint_names) != len(command.joint_positions_rad):
            self.rejected_commands += 1
            log.warning("joint command with %d names and %d positions dropped", len(command.joint_names), len(command.joint_positions_rad))
            return
        if self.loaded and command.stamp_ns <= self._episode_start_ns:
            self.stale_commands += 1
            log.debug("joint command stamped %d dropped: the episode it was meant for was reset", command.stamp_ns)
            return
        heapq.heappush(self._queue, (command.stamp_ns, self._arrivals, command))
        self._arrivals += 1

    def has_command_for(self, stamp_ns: int) -> bool:
        return any(stamp == stamp_ns for stamp, _, _ in self._queue)

    def lockstep_ready(self) -> bool:
        """Whether the answer to the state published now has arrived (a command stamped for
        the next tick, received after that state), so the step from now may run."""
        due = self.now_ns + self.period_ns
        return any(stamp == due and arrival >= self._answers_from for stamp, arrival, _ in self._queue)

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

    def clock_message(self) -> m.Clock:
        """The clock at the current tick (also what the service re-announces)."""
        return m.Clock(stamp_ns=self.now_ns, paused=self.paused, mode=self.mode, control_period_ns=self.period_ns)

    def _every(self, rate_hz: float, first: bool) -> bool:
        if rate_hz <= 0:
            return False
        if first:
            return True
        period_ticks = max(1, round(1e9 / rate_hz / self.period_ns))
        return self.world.tick % period_ticks == 0

    def _outputs(self, *, first: bool) -> list[Output]:
        self._answers_from = self._arrivals  # the state of now is about to be published
        out: list[Output] = [(T.CLOCK, self.clock_message()), (T.ROBOT_STATE, self.robot_state_message())]
        if self._every(self.camera_rate_hz, first) and self._has_camera:
            out.append((T.HEAD_IMAGE, self.camera_message()))
        if self._every(self.ground_truth_rate_hz, first):
            out.append((T.GROUND_TRUTH, self.ground_truth_message()))
        return out

    @property
    def _has_camera(self) -> bool:
        try:
            self.world.camera_config
        except SimError:
            return False
        return True

    # ------------------------------------------------------------------ messages
    # sim.messages converts; the core only puts its monotonic stamp on the result.
    def robot_state_message(self) -> m.RobotState:
        msg = messages.robot_state_message(self.world.robot_state())
        msg.stamp_ns = self.now_ns
        return msg

    def camera_message(self) -> m.CameraImage:
        msg = messages.camera_image_message(self.world, self.world.render(), stamp_ns=self.now_ns, color_encoding=self.color_encoding)
        if any(self.camera_error_m):
            p = msg.torso_from_camera.position
            dx, dy, dz = self.camera_error_m
            msg.torso_from_camera.position = Vector3(x=p.x + dx, y=p.y + dy, z=p.z + dz)
        return msg

    def ground_truth_message(self) -> m.GroundTruthPoses:
        msg = messages.ground_truth_message(self.world)
        msg.stamp_ns = self.now_ns
        return msg
