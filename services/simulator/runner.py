"""The simulator's run loop on a bus node: pacing, lockstep waits and control handling.

The tick logic is :class:`services.simulator.core.SimulatorCore` (pure); this module feeds it
the node's inbox and publishes what it returns. Wall time is used here only to pace
realtime mode and to time lockstep re-announcements (transport retries), never in logic.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import replace

from schemas import messages as m
from schemas import topics as T
from services.bus.node import Inbox, Node, TypedPublisher
from services.bus.signals import hard_stop_during
from services.simulator.config import SimulatorConfig
from services.simulator.core import Output, SimulatorCore
from sim.camera import CameraConfig
from sim.config import WorldConfig
from sim.errors import SimError
from sim.world import World

log = logging.getLogger("simulator")


class _LockstepWait:
    """Wall-clock bookkeeping of one lockstep wait: when to re-announce, when to warn."""

    def __init__(self, resend_s: float, warn_s: float) -> None:
        self.resend_s = resend_s
        self.warn_s = warn_s
        self.tick_ns: int | None = None
        self._announced = 0.0
        self._warned = 0.0
        self.announcements = 0

    def due_announcement(self, tick_ns: int, now_s: float) -> bool:
        """Whether to re-announce the clock of ``tick_ns`` now (starts a wait on a new tick)."""
        if self.tick_ns != tick_ns:
            self.tick_ns, self._announced, self._warned = tick_ns, now_s, now_s
            return False
        if now_s - self._announced < self.resend_s:
            return False
        self._announced = now_s
        self.announcements += 1
        return True

    def due_warning(self, now_s: float) -> bool:
        if now_s - self._warned < self.warn_s:
            return False
        self._warned = now_s
        return True


class SimulatorRunner:
    """Drives a :class:`SimulatorCore` from a node: drains controls and commands, ticks, paces
    realtime mode to the wall clock, waits (and re-announces) in lockstep."""

    def __init__(self, cfg: SimulatorConfig, node: Node) -> None:
        self.cfg = cfg
        with hard_stop_during("building the world"):
            world_config = WorldConfig()
            if cfg.gripper_squeeze_rad is not None:
                world_config = replace(world_config, robot=replace(world_config.robot, gripper_squeeze_rad=cfg.gripper_squeeze_rad))
            if cfg.arm_stiffness_scale is not None:
                arm_gains = world_config.robot.arm_gains.scaled(cfg.arm_stiffness_scale)
                world_config = replace(world_config, robot=replace(world_config.robot, arm_gains=arm_gains))
            world = World(world_config, camera=CameraConfig() if cfg.camera_rate_hz > 0 else None)
        self.core = SimulatorCore(
            world,
            camera_rate_hz=cfg.camera_rate_hz,
            ground_truth_rate_hz=cfg.ground_truth_rate_hz,
            color_encoding=cfg.color_encoding,
            mode=cfg.mode,
            paused=cfg.paused,
        )
        self.pubs: dict[str, TypedPublisher] = {t.key: node.publisher(t) for t in T.produced_by("simulator")}
        self.inbox: Inbox = node.inbox(T.consumed_by("simulator"))
        self.pending_steps = 0
        self.lockstep_wait = _LockstepWait(cfg.lockstep_resend_s, cfg.lockstep_warn_s)
        self._wall_t0: float | None = None
        self._sim_t0 = 0
        self._rendered = False

    # ------------------------------------------------------------------ outputs
    def publish(self, outputs: list[Output]) -> None:
        for topic, msg in outputs:
            if isinstance(msg, m.Clock):
                msg.real_time_factor = self._rtf()
            self.pubs[topic.key].publish(msg)

    def announce(self) -> None:
        """Publish the current tick's clock again (mode, pause state, sim time)."""
        if self.core.loaded:
            self.publish([(T.CLOCK, self.core.clock_message())])

    def _rtf(self) -> float | None:
        if self._wall_t0 is None:
            return None
        wall = time.monotonic() - self._wall_t0
        return (self.core.now_ns - self._sim_t0) * 1e-9 / wall if wall > 0.5 else None

    def _restart_pacing(self) -> None:
        self._wall_t0 = time.monotonic()
        self._sim_t0 = self.core.now_ns

    # ------------------------------------------------------------------ inputs
    def handle(self, msg: m.Message) -> None:
        if isinstance(msg, m.JointCommand):
            self.core.enqueue(msg)
        elif isinstance(msg, m.SimControl):
            try:
                self._control(msg)
            except SimError as exc:
                log.error("sim control %s refused: %s", msg.command, exc)

    def _control(self, msg: m.SimControl) -> None:
        if msg.command == "reset":
            if not msg.task:
                raise SimError("reset needs a task")
            self.publish(self._reset(msg.task, config=msg.config, seed=msg.seed))
            self.pending_steps = 0
            self._restart_pacing()
            log.info("reset to %s (%s) at t=%.2f s", msg.task, msg.config or f"seed {msg.seed}", self.core.now_ns * 1e-9)
        elif msg.command == "pause":
            self.core.paused = True
            self.announce()
        elif msg.command == "resume":
            self.core.paused = False
            self.pending_steps = 0
            self._restart_pacing()
        elif msg.command == "step":
            if not self.core.paused:
                log.info("step of %d ignored: the simulator is running (pause first)", msg.steps)
                return
            self.pending_steps += msg.steps
        elif msg.command == "assist":
            pose = self.core.assist(str(msg.object), msg.offset_m)  # the message's validator bounds the offset too
            log.info("assist at t=%.2f s: %s moved by (%.3f, %.3f, %.3f) m to (%.3f, %.3f, %.3f)", self.core.now_ns * 1e-9,
                     msg.object, *msg.offset_m, *pose[:3, 3])  # fmt: skip
        elif msg.command == "camera_error":
            self.core.set_camera_error(msg.offset_m)  # type: ignore[arg-type]  # the message's validator checked it
            log.info("camera error at t=%.2f s: reported position off by (%.3f, %.3f, %.3f) m", self.core.now_ns * 1e-9, *msg.offset_m)
        elif msg.command == "set_mode":
            if not msg.mode:
                raise SimError("set_mode needs a mode (realtime, fast or lockstep)")
            self.core.mode = msg.mode
            self._restart_pacing()
            self.announce()

    def drain(self, timeout_s: float | None) -> None:
        """Handle every queued input, waiting up to ``timeout_s`` for the first one."""
        item = self.inbox.get(timeout_s)
        while item is not None:
            self.handle(item[1])
            self.inbox.done()
            item = self.inbox.get(0)

    # ------------------------------------------------------------------ loop
    def _may_step(self) -> bool:
        return self.core.loaded and (not self.core.paused or self.pending_steps > 0)

    def _wait_for_answer(self) -> None:
        """One slice of a lockstep wait: re-announce or warn when due, then take inputs."""
        now_s = time.monotonic()
        if self.lockstep_wait.due_announcement(self.core.now_ns, now_s):
            self.announce()
        if self.lockstep_wait.due_warning(now_s):
            log.warning("lockstep: waiting for the executor's command for t=%.2f s (is the executor running?)", (self.core.now_ns + self.core.period_ns) * 1e-9)
        self.drain(0.01)

    def _reset(self, task: str, *, config: str | None, seed: int | None) -> list[Output]:
        """A reset builds a new scene and renders its first frame: seconds of C code holding
        the GIL (the first render compiles the shaders, 10-90 s), with nothing to lose."""
        first = "; first render: compiling shaders" if not self._rendered else ""
        with hard_stop_during(f"loading {task}{first}"):
            out = self.core.reset(task, config=config, seed=seed)
        self._rendered = self._rendered or any(t is T.HEAD_IMAGE for t, _ in out)
        return out

    def start(self, stop: threading.Event | None = None) -> None:
        if self.cfg.task:
            # Zenoh drops puts sent before a subscriber matches: give early consumers tick 0.
            self.pubs[T.ROBOT_STATE.key].wait_for_subscribers(self.cfg.first_tick_wait_s)
            if stop is not None and stop.is_set():
                return
            self.publish(self._reset(self.cfg.task, config=self.cfg.config, seed=self.cfg.seed))
        self._restart_pacing()

    def run(self, stop: threading.Event) -> None:
        self.start(stop)
        while not stop.is_set():
            if not self._may_step():
                self.drain(0.05)
                continue
            self.drain(0)
            if not self._may_step():
                continue
            if self.core.mode == "lockstep" and not self.core.lockstep_ready():
                self._wait_for_answer()
                continue
            if self.core.paused:
                self.pending_steps -= 1
            self.publish(self.core.tick())
            if self.core.mode == "realtime" and not self.core.paused:
                assert self._wall_t0 is not None
                due = self._wall_t0 + (self.core.now_ns - self._sim_t0) * 1e-9
                delay = due - time.monotonic()
                if delay > 0:
                    self.drain(delay)
