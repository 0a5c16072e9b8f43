"""The simulator service: the SAPIEN PR2 world on the bus.

Publishes the clock and robot state every control tick, head-camera frames and ground truth
(evaluation topic) at their rates; applies joint commands at the tick they are stamped for
(see :mod:`services.simulator.core`); obeys sim control.

Modes:

- ``realtime`` paces ticks to the wall clock (the only use of wall time here is pacing and
  transport retries, never logic);
- ``fast`` runs flat out;
- ``lockstep`` steps from sim time ``t`` only once it holds the executor's answer to the
  state of ``t``: a command stamped ``t + period`` received after that state was published
  (commands queued ahead of their tick are applied at it, but never count as an answer). The executor learns the mode from the clock
  (every clock message carries it) and, in lockstep, answers every state, with an empty
  ``hold`` command when it has nothing to move. A run is then reproducible: same
  task/config/seed plus the same command stream gives the same state stream, whatever the
  process speeds.

Lockstep start-up. A pub/sub bus gives no handshake: an executor that starts after the
simulator's first tick, or an answer lost while subscriptions were still propagating, would
leave the simulator waiting forever. So while it waits, the simulator re-announces the
current tick's clock every ``lockstep_resend_s`` (wall time; a transport retry, not logic).
An executor that sees a clock again answers again (its cached command for that tick, or a
hold when it never saw the tick's state: it cannot have had anything to move). Robot state
is never re-sent, so other consumers never see a state twice; a repeated clock (same stamp,
new seq) is harmless to them. The simulator also waits (``first_tick_wait_s``) for a robot
state subscriber before publishing its first tick, so early subscribers get tick 0.

Sim control (``schemas.messages.SimControl``):

- ``reset`` loads task/config/seed; the first tick is published at once, stamped one period
  after the last state (sim time is monotonic across resets); pending steps are dropped and
  the pause state is kept, so a paused reset stays paused at its first tick;
- ``pause`` stops ticking and announces a clock with ``paused=True`` at the current tick;
- ``step`` (only while paused) advances ``steps`` ticks, in lockstep still waiting for each
  answer; a step while running is ignored with a log line;
- ``resume`` restarts ticking (and realtime pacing from now); steps not yet taken are dropped;
- ``set_mode`` switches realtime/fast/lockstep and announces a clock with the new mode.

A refused control (unknown task, reset without a task, set_mode without a mode) is logged
and changes nothing.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time

from pydantic import ValidationError

from schemas import messages as m
from schemas import topics as T
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.node import Inbox, Node, TypedPublisher
from services.bus.signals import stop_on_signals
from services.simulator.config import SimulatorConfig
from services.simulator.core import Output, SimulatorCore
from sim.camera import CameraConfig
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


class _Runner:
    def __init__(self, cfg: SimulatorConfig, node: Node) -> None:
        self.cfg = cfg
        self.core = SimulatorCore(
            World(camera=CameraConfig() if cfg.camera_rate_hz > 0 else None),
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
            self.publish(self.core.reset(msg.task, config=msg.config, seed=msg.seed))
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

    def start(self) -> None:
        if self.cfg.task:
            # Zenoh drops puts sent before a subscriber matches: give early consumers tick 0.
            self.pubs[T.ROBOT_STATE.key].wait_for_subscribers(self.cfg.first_tick_wait_s)
            self.publish(self.core.reset(self.cfg.task, config=self.cfg.config, seed=self.cfg.seed))
        self._restart_pacing()

    def run(self, stop: threading.Event) -> None:
        self.start()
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


def main(cfg: SimulatorConfig) -> None:
    stop = stop_on_signals()
    with Node("simulator", cfg.bus) as node:
        runner = _Runner(cfg, node)
        log.info("simulator ready (%s mode, task %s)", cfg.mode, cfg.task or "none")
        runner.run(stop)
        core = runner.core
        log.info(
            "simulator stopped at t=%.2f s (%d late, %d stale and %d rejected commands; %d lockstep clock re-announcements)",
            core.now_ns * 1e-9,
            core.late_commands,
            core.stale_commands,
            core.rejected_commands,
            runner.lockstep_wait.announcements,
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.simulator", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    parser.add_argument("--task", default="pick-place", help="task at start ('none' to wait for a reset)")
    parser.add_argument("--config", help="named configuration of the task")
    parser.add_argument("--seed", type=int, help="configuration sampler seed")
    parser.add_argument("--mode", choices=["realtime", "fast", "lockstep"], default="realtime")
    parser.add_argument("--paused", action="store_true", help="start paused at the first tick (then `step` or `resume`)")
    parser.add_argument("--camera-rate", type=float, default=5.0, help="Hz of sim time; 0 turns the camera off")
    parser.add_argument("--ground-truth-rate", type=float, help="Hz of sim time on the evaluation topic; 0 turns it off (default: the camera rate, or 5 Hz when the camera is off)")
    parser.add_argument("--lockstep-resend", type=float, default=0.5, help="lockstep: re-announce the clock after this many wall seconds without an answer")
    args = parser.parse_args()
    setup_logging(args)
    ground_truth_rate = args.ground_truth_rate
    if ground_truth_rate is None:
        ground_truth_rate = args.camera_rate if args.camera_rate > 0 else 5.0
    try:
        cfg = SimulatorConfig(
            bus=bus_config_from_args(args),
            task=None if args.task == "none" else args.task,
            config=args.config,
            seed=args.seed,
            mode=args.mode,
            paused=args.paused,
            camera_rate_hz=args.camera_rate,
            ground_truth_rate_hz=ground_truth_rate,
            lockstep_resend_s=args.lockstep_resend,
        )
    except ValidationError as exc:
        raise SystemExit(f"simulator: bad settings: {exc.errors()[0]['loc'][0]}: {exc.errors()[0]['msg']}") from None
    try:
        main(cfg)
    except (BusError, SimError) as exc:
        raise SystemExit(f"simulator: {exc}") from None
